"""The default job's output design: a scale-free residual completion that keeps trustworthy readings.

HTMNet as the paper gives it (``model=htmnet``) maps (rgb, raw depth in metres) straight to a
depth map. On real frames that throws away what the sensor got right: every pixel is
re-predicted, blurred at the working size, and readings beyond the training range are zeroed
first. :class:`SensorMergeNet` wraps any network of that interface (``model=sensor_merge``,
the default of ``train.py``) and changes three things around it:

1. **Scale.** The raw depth is divided by its per-frame median valid reading ``s``, so the
   network sees depth around 1 whatever the scene's range (0.3 m or 3 m); its output is
   multiplied back by ``s``. No reading is dropped for being "out of range".
2. **Residual.** The holes of the normalised reading are filled by a normalised-convolution
   pyramid (:func:`fill_holes`, parameter-free), and the network predicts a multiplicative
   correction of that fill: ``d = s * fill * g(rgb, raw / s)``. The decoder's head starts at
   ``g = 1`` (its constant output), so the untrained model already returns the filled reading.
3. **Trust.** A confidence head on the network's last features predicts, per pixel, how far
   to trust the reading: the output is ``t * raw + (1 - t) * completion`` where there is a
   reading and the completion elsewhere (:meth:`SensorMergeNet.merge_reading`). The depth loss
   trains ``t`` through the blend, and the loss's trust term supervises it directly
   (``loss.trust_weight``, :func:`htmnet.train.losses.trust_target`): ``t*`` = 1 where the
   reading lies within the sensor's noise of the ground truth, 0 where it is wrong (glass read
   through to the table behind, flying pixels), so ``t`` is the probability that the reading is
   right and the blend the expected depth. :meth:`SensorMergeNet.forward` keeps the logits of
   ``t`` for that term (:meth:`SensorMergeNet.take_trust_logit`) and the completion for the
   loss's completion term (:meth:`SensorMergeNet.take_completion`): where the blend returns a
   reading, the depth loss reaches the completion only in proportion to ``1 - t``, so on glass
   that the sensor reads behind the surface the completion was hardly taught to correct it.
   ``htmnet.infer.completer`` resizes the completion and ``t`` back to the frame's native resolution and blends there, so
   the sensor's good pixels come back sharp.
4. **Glass.** With ``glass_layer`` (the default job: HTMNet's ``fusion``, whose multi-scale
   outputs carry the RGB-D encoder's features), a glass head predicts per pixel the probability
   ``p`` that it shows a transparent object, supervised by the object mask (``loss.glass_weight``).
   The trust head then gives two trusts, ``t_scene`` and ``t_glass``, and
   ``t = (1 - p) * t_scene + p * t_glass`` (:func:`mixture_logit`, ``p`` detached): the trust
   term's gradient on glass readings reaches ``t_glass`` alone, so it learns what glass
   readings are worth (a lidar's mostly lie behind the surface) instead of being swamped by the
   readings off the objects, which outnumber them about 30 to 1.
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from htmnet.core.errors import UserInputError


def _readings(depth: torch.Tensor) -> torch.Tensor:
    """Depth with NaN, Inf and negative values as 0 (no reading)."""
    return torch.nan_to_num(depth, nan=0.0, posinf=0.0, neginf=0.0).clamp(min=0)


def median_valid_depth(depth: torch.Tensor) -> torch.Tensor:
    """(B, 1, 1, 1) median of each map's readings > 0 (the lower median); 1 where a map has none.

    Sort-and-gather rather than ``nanmedian``, so the graph exports to ONNX.
    """
    flat = depth.flatten(1)
    valid = flat > 0
    count = valid.sum(dim=1, keepdim=True)
    ordered = torch.sort(torch.where(valid, flat, torch.full_like(flat, float("inf"))), dim=1).values
    middle = ((count - 1).clamp(min=0) // 2).long()
    median = ordered.gather(1, middle)
    median = torch.where(count > 0, median, torch.ones_like(median))
    return median.view(-1, 1, 1, 1)


def mixture_logit(glass_logit: torch.Tensor, scene_logit: torch.Tensor, on_glass_logit: torch.Tensor) -> torch.Tensor:
    """The logit of ``t = (1 - p) * sigmoid(scene_logit) + p * sigmoid(on_glass_logit)``, ``p = sigmoid(glass_logit)``.

    Computed in log space (``log t - log(1 - t)``, each a log-sum-exp of log-sigmoids), so it
    stays finite where ``t`` rounds to 0 or 1 and the trust term can keep its logit form.
    """
    log_glass, log_scene = F.logsigmoid(glass_logit), F.logsigmoid(-glass_logit)
    log_trust = torch.logsumexp(torch.stack((log_scene + F.logsigmoid(scene_logit),
                                             log_glass + F.logsigmoid(on_glass_logit))), dim=0)
    log_distrust = torch.logsumexp(torch.stack((log_scene + F.logsigmoid(-scene_logit),
                                                log_glass + F.logsigmoid(-on_glass_logit))), dim=0)
    return log_trust - log_distrust


DISAGREEMENT_UNIT = 0.01
"""The unit of :func:`disagreement`: 1% of the frame's median reading (the trust tolerance at 1 m)."""
DISAGREEMENT_LIMIT = 10.0
""":func:`disagreement` is clipped to this many units either way."""


def disagreement(completion: torch.Tensor, reading: torch.Tensor) -> torch.Tensor:
    """``(completion - reading) / DISAGREEMENT_UNIT`` where there is a reading (0 elsewhere),
    clipped to ``+-DISAGREEMENT_LIMIT``; both maps (B, 1, H, W) in units of the frame's median
    reading. Detached: the trust reads the completion, it does not train it."""
    departure = torch.where(reading > 0, (completion - reading) / DISAGREEMENT_UNIT, torch.zeros_like(reading))
    return departure.clamp(-DISAGREEMENT_LIMIT, DISAGREEMENT_LIMIT).detach()


def fill_holes(depth: torch.Tensor) -> torch.Tensor:
    """Fill the zeros of ``depth`` (B, 1, H, W) from the valid pixels around them, coarse to fine.

    A normalised-convolution pyramid: each level halves the resolution with 2x2 means of the
    valid readings (weighted by validity); going back up, a pixel with no valid reading at its
    level takes the coarser level's value. Valid pixels are returned unchanged; a map with no
    reading at all stays 0.
    """
    levels = [(depth, (depth > 0).to(depth.dtype))]
    while min(levels[-1][0].shape[-2:]) > 1:
        value, weight = levels[-1]
        pooled_weight = F.avg_pool2d(weight, 2, ceil_mode=True)
        pooled = F.avg_pool2d(value * weight, 2, ceil_mode=True) / pooled_weight.clamp(min=1e-6)
        levels.append((pooled, (pooled_weight > 0).to(depth.dtype)))
    filled = levels[-1][0]
    for value, weight in reversed(levels[:-1]):
        coarse = F.interpolate(filled, size=value.shape[-2:], mode="nearest")
        filled = torch.where(weight > 0, value, coarse)
    return filled


class SensorMergeNet(nn.Module):
    """Scale-normalised residual completion, blended with the sensor's reading by a learned trust.

    Args:
        net: the completion network, ``forward(rgb, depth, mask=None) -> (B, 1, H, W)``, whose
            untrained output is the constant 1 (HTMNet's decoder head with
            ``output_init_depth: 1.0``); it predicts the factor ``g`` above.
        feature_layer: name (``net.get_submodule``) of the layer whose input feeds the
            confidence head; HTMNet: ``decoder.head.3``, the last convolution (64 channels at
            full resolution, cropped to the input size).
        feature_channels: channels of that input.
        glass_layer: name of the layer whose output (one (B, C, h, w) map or a list of them at
            coarser scales) feeds the glass head, or None for no glass head (one trust for all
            readings, as checkpoints before the glass head have); HTMNet: ``fusion``.
        glass_channels: the channels of each of those maps (HTMNet: ``encoder.channels``).
        glass_width: channels each map is projected to (1x1) before it is upsampled to the
            features' size; the glass head is a 3x3 convolution over the sum of the projections
            (after a ReLU) concatenated with the trust head's features.
        disagreement_input: the trust and glass heads also read :func:`disagreement` of the
            completion and the reading (one more input channel each).

    Forward: rgb (B, 3, H, W) in [0, 1], depth (B, 1, H, W) metres (0 = no reading), ``mask``
    ignored (passed on to ``net``). Returns (B, 1, H, W) metres.
    """

    def __init__(
        self, net: nn.Module, feature_layer: str = "decoder.head.3", feature_channels: int = 64,
        glass_layer: str | None = None, glass_channels: Sequence[int] = (), glass_width: int = 16,
        disagreement_input: bool = False,
    ) -> None:
        super().__init__()
        self.net = net
        self.feature_layer = feature_layer
        self.glass_layer = glass_layer
        has_glass = glass_layer is not None
        if has_glass and not glass_channels:
            raise UserInputError(f"SensorMergeNet: model.glass_layer={glass_layer!r} needs model.glass_channels, "
                                 "the channels of each map that layer returns")
        # with a glass head, one trust for the readings off the glass and one for those on it
        self.disagreement_input = bool(disagreement_input)
        head_channels = int(feature_channels) + int(self.disagreement_input)
        self.confidence = nn.Conv2d(head_channels, 2 if has_glass else 1, kernel_size=3, padding=1)
        self.glass_projections = nn.ModuleList(nn.Conv2d(int(c), int(glass_width), 1) for c in glass_channels)
        self.glass = nn.Conv2d(head_channels + int(glass_width), 1, kernel_size=3, padding=1) if has_glass else None
        self._features: torch.Tensor | None = None
        self._glass_features: list[torch.Tensor] | None = None
        self._trust_logit: torch.Tensor | None = None
        self._completion: torch.Tensor | None = None
        self._glass_logit: torch.Tensor | None = None
        self._layer("feature_layer", feature_layer).register_forward_pre_hook(self._keep_features)
        if has_glass:
            self._layer("glass_layer", glass_layer).register_forward_hook(self._keep_glass_features)

    def _layer(self, key: str, name: str) -> nn.Module:
        try:
            return self.net.get_submodule(name)
        except AttributeError as error:
            raise UserInputError(f"SensorMergeNet: model.{key}={name!r} is not a layer of "
                                 f"{type(self.net).__name__} ({error})") from error

    def _keep_features(self, module: nn.Module, inputs: tuple[torch.Tensor, ...]) -> None:
        self._features = inputs[0]

    def _keep_glass_features(self, module: nn.Module, inputs, output) -> None:
        maps = [output] if isinstance(output, torch.Tensor) else list(output)
        if len(maps) != len(self.glass_projections):
            raise UserInputError(f"SensorMergeNet: model.glass_layer={self.glass_layer!r} returns {len(maps)} maps, "
                                 f"model.glass_channels names {len(self.glass_projections)}")
        self._glass_features = maps

    def _glass_logit_of(self, features: torch.Tensor) -> torch.Tensor:
        """The glass head's logits at the features' size, from the kept maps of ``glass_layer``."""
        size = features.shape[-2:]
        projected = sum(
            F.interpolate(projection(glass_map), size=size, mode="bilinear", align_corners=False)
            for projection, glass_map in zip(self.glass_projections, self._glass_features)
        )
        self._glass_features = None
        return self.glass(torch.cat([features, F.relu(projected)], dim=1))

    def completion_trust_glass_logits(self, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor | None = None):
        """The completion (B, 1, H, W) metres, the logit of the trust in the reading and that of
        the glass probability (both (B, 1, H, W); the latter None without a glass head)."""
        if depth.dim() != 4 or depth.shape[1] != 1:
            raise UserInputError(f"SensorMergeNet expects depth (B, 1, H, W), got {tuple(depth.shape)}")
        depth = _readings(depth)
        scale = median_valid_depth(depth)
        normalised = depth / scale
        factor = self.net(rgb, normalised, mask)
        height, width = depth.shape[-2:]
        features, self._features = self._features, None
        completed = fill_holes(normalised) * factor
        if self.disagreement_input:  # padded at the bottom and right to the features' size, as HTMNet pads its input
            departure = disagreement(completed, normalised)
            pad = (0, features.shape[-1] - width, 0, features.shape[-2] - height)
            features = torch.cat([features, F.pad(departure, pad)], dim=1)
        logit = self.confidence(features)[..., :height, :width]
        glass_logit = None
        if self.glass is not None:
            glass_logit = self._glass_logit_of(features)[..., :height, :width]
            logit = mixture_logit(glass_logit.detach(), logit[:, :1], logit[:, 1:])
        return completed * scale, logit, glass_logit

    def completion_and_trust_logit(self, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor | None = None):
        """The completion (B, 1, H, W) metres and the logit of the trust in the reading (B, 1, H, W)."""
        completed, logit, _ = self.completion_trust_glass_logits(rgb, depth, mask)
        return completed, logit

    def completion_and_trust(self, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor | None = None):
        """The completion (B, 1, H, W) metres and the trust in the reading (B, 1, H, W) in [0, 1]."""
        completed, logit = self.completion_and_trust_logit(rgb, depth, mask)
        return completed, torch.sigmoid(logit)

    def take_trust_logit(self) -> torch.Tensor | None:
        """The trust logits of the last :meth:`forward` (for the loss's trust term), then forgotten."""
        logit, self._trust_logit = self._trust_logit, None
        return logit

    def take_completion(self) -> torch.Tensor | None:
        """The completion (before the blend) of the last :meth:`forward`, then forgotten."""
        completion, self._completion = self._completion, None
        return completion

    def take_glass_logit(self) -> torch.Tensor | None:
        """The glass head's logits of the last :meth:`forward` (for the loss's glass term), then
        forgotten; None without a glass head."""
        logit, self._glass_logit = self._glass_logit, None
        return logit

    @staticmethod
    def merge_reading(completed: torch.Tensor, trust: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """``trust * depth + (1 - trust) * completed`` where there is a reading, else ``completed``."""
        return torch.where(depth > 0, trust * depth + (1 - trust) * completed, completed)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        completed, logit, glass_logit = self.completion_trust_glass_logits(rgb, depth, mask)
        if not torch.onnx.is_in_onnx_export():  # kept for the loss; an exported graph has no state
            self._trust_logit, self._completion, self._glass_logit = logit, completed, glass_logit
        return self.merge_reading(completed, torch.sigmoid(logit), _readings(depth))
