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
   right and the blend the expected depth. :meth:`SensorMergeNet.forward` returns a
   :class:`MergedDepth`: the blend, and for the loss the logits of ``t`` (its trust term) and
   the completion before the blend (its completion term: where the blend returns a reading,
   the depth loss reaches the completion only in proportion to ``1 - t``, so on glass that the
   sensor reads behind the surface the completion was hardly taught to correct it). Code that
   wants a network's depth whatever it returns takes :func:`output_depth` of it.
   ``htmnet.infer.completer`` resizes the completion and ``t`` back to the frame's native
   resolution and blends there, so the sensor's good pixels come back sharp; it returns ``t``
   as the frame's trust map.
4. **Object gate** (``object_gate=True``, the default job's). A second head on the same features
   predicts the probability ``p`` that a pixel belongs to a transparent or reflective object,
   trained on the scenes' object masks (``loss.object_weight``), and the trust becomes
   ``t = 1 - p * (1 - t_o)``: off the objects (``p`` near 0) the reading is kept as it is,
   whatever the reading head ``t_o`` says; on them the reading is kept by ``t_o``. A reading is
   right where it is off an object or where it is an object reading ``t_o`` trusts, so ``t`` is
   still the probability that the reading is right (the trust term is the cross-entropy of this
   ``t``). Why: on real frames the reading head, trained on the built-in scenes only, lowers
   its trust on real backgrounds it has not seen as training goes on (a 640-step run returned
   only 46-81% of a real frame's valid readings off the objects within 1 cm), while where the
   objects are is a question of the colour image the scenes' masks answer directly (the mask
   gate of ``shared/spec/sim-to-real.md``).
5. **Merge rule** (``merge``). With ``t`` the probability that the reading is right, the blend
   is the expected depth, the estimate of least expected squared error; ``"select"`` returns
   the more probable of the two instead (the reading where ``t > 0.5``, else the completion),
   the estimate of least expected absolute error, which never moves a reading it trusts by a
   fraction of the completion's error. Training always blends (the depth loss trains ``t``
   through it); the rule applies to validation, testing and inference, and
   :class:`htmnet.infer.completer.DepthCompleter` can override it for any checkpoint
   (docs/real-frames-round3.md, section 8, measures both).
6. **Far readings** (``far_ratio``). The built-in scenes hold a table seen from 0.4-1.4 m and a
   room a few metres beyond: 99.9% of their readings lie within 4.1 times the scene's lower
   quartile reading (:func:`valid_depth_quantile`; ``scripts/scene_depth_ratios.py``: 4.08 in the
   default job's scenes, 4.07 in the long recipe's), so a network trained on them has never seen
   a reading at 6 or 10 times the table's depth, and a real frame with a wall or a room at 3-6 m
   behind a table at 0.6 m makes it fail on the whole frame (docs/real-frames-round3.md,
   section 22: object RMSE up to 0.6 m, up to half of the table's readings moved). Outside
   training, the readings farther than ``far_ratio`` times the frame's lower quartile
   (:func:`far_readings`) are taken out of the network's input, before its scale is taken, and
   returned as they are, as a reading outside the trained depth range is
   (:func:`htmnet.data.preprocess.out_of_range_readings`; the completer passes them through at the
   frame's resolution, with trust 1); ``None`` feeds every reading.
   Training sees the scenes as they are (the cut would drop 0.1% of their readings), so the
   setting only chooses how a trained network is used.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from htmnet.core.errors import ArgumentError, UserInputError

MERGE_RULES = ("blend", "select")
"""How :class:`SensorMergeNet` merges the reading and the completion outside training (point 5)."""

INFERENCE_ONLY_MODEL_KEYS = ("merge", "far_ratio")
""":class:`SensorMergeNet` arguments (``model.*`` config keys) that choose how a trained network's
output is used, never its training (training always blends and feeds every reading): a resumed run may
change them."""


def check_merge_rule(merge: str) -> str:
    """``merge`` if it is one of :data:`MERGE_RULES`, else an error naming the ``merge`` key."""
    if merge not in MERGE_RULES:
        raise ArgumentError(f"{{merge}} must be one of {', '.join(MERGE_RULES)}, got {merge!r}", "merge")
    return merge


class MergedDepth(NamedTuple):
    """What :meth:`SensorMergeNet.forward` returns, each (B, 1, H, W).

    Attributes:
        depth: the output, metres: the reading blended with the completion by the trust.
        completion: the completion before the blend, metres (the loss's completion term).
        trust_logit: the trust in the reading before its sigmoid (the loss's trust term); with an
            object gate, the logit of the gated trust (:func:`gated_trust_logit`).
        object_logit: the object probability before its sigmoid (the loss's object term), or
            ``None`` for a network without an object gate.
    """

    depth: torch.Tensor
    completion: torch.Tensor
    trust_logit: torch.Tensor
    object_logit: torch.Tensor | None = None


def output_depth(output: torch.Tensor | MergedDepth) -> torch.Tensor:
    """The depth (B, 1, H, W) of a network's output: a tensor itself, or a :class:`MergedDepth`'s ``depth``."""
    return output.depth if isinstance(output, MergedDepth) else output


def gated_trust_logit(reading_logit: torch.Tensor, object_logit: torch.Tensor) -> torch.Tensor:
    """The logit of ``t = 1 - p * (1 - t_o)``, ``p = sigmoid(object_logit)``, ``t_o = sigmoid(reading_logit)``.

    Computed in log space: ``log(1 - t) = logsigmoid(object_logit) + logsigmoid(-reading_logit)``
    and ``logit(t) = log(-expm1(log(1 - t))) - log(1 - t)``, with ``1 - t`` kept at most
    ``1 - 1e-6`` so that the logit stays finite (at least about -13.8) where both heads are sure.
    """
    log_doubt = (F.logsigmoid(object_logit) + F.logsigmoid(-reading_logit)).clamp(max=-1e-6)
    return torch.log(-torch.expm1(log_doubt)) - log_doubt


def sensor_readings(depth: torch.Tensor) -> torch.Tensor:
    """Depth with NaN, Inf and negative values as 0 (no reading)."""
    return torch.nan_to_num(depth, nan=0.0, posinf=0.0, neginf=0.0).clamp(min=0)


def valid_depth_quantile(depth: torch.Tensor, quantile: float) -> torch.Tensor:
    """(B, 1, 1, 1) lower ``quantile`` of each map's readings > 0: the reading of rank
    ``floor((count - 1) * quantile)`` in ascending order; 1 where a map has none.

    Sort-and-gather rather than ``nanquantile``, so the graph exports to ONNX.
    """
    flat = depth.flatten(1)
    valid = flat > 0
    count = valid.sum(dim=1, keepdim=True)
    ordered = torch.sort(torch.where(valid, flat, torch.full_like(flat, float("inf"))), dim=1).values
    rank = torch.floor((count - 1).clamp(min=0) * quantile).long()
    value = ordered.gather(1, rank)
    value = torch.where(count > 0, value, torch.ones_like(value))
    return value.view(-1, 1, 1, 1)


def median_valid_depth(depth: torch.Tensor) -> torch.Tensor:
    """(B, 1, 1, 1) median of each map's readings > 0 (the lower median); 1 where a map has none."""
    return valid_depth_quantile(depth, 0.5)


FAR_RATIO = 4.0
""":class:`SensorMergeNet`'s default ``far_ratio`` (point 6): the built-in scenes hold 99.9% of their readings
within about 4.1 times their lower quartile reading (``scripts/scene_depth_ratios.py``)."""

FAR_REFERENCE_QUANTILE = 0.25
"""The quantile of a frame's readings that :func:`far_readings` measures "far" against: the lower
quartile, the table's depth while up to three quarters of the frame lie beyond it."""


def far_readings(depth: torch.Tensor, far_ratio: float) -> torch.Tensor:
    """(B, 1, H, W) bool: the readings (> 0) of ``depth`` farther than ``far_ratio`` times their
    map's lower quartile (:data:`FAR_REFERENCE_QUANTILE`, :func:`valid_depth_quantile`)."""
    return depth > far_ratio * valid_depth_quantile(depth, FAR_REFERENCE_QUANTILE)


def lower_quantile(values: np.ndarray, quantile: float) -> float:
    """The lower ``quantile`` of a non-empty 1-D numpy array by a partial sort: the value of rank
    ``floor((n - 1) * quantile)`` in ascending order, :func:`valid_depth_quantile`'s rule."""
    rank = int((values.size - 1) * quantile)
    return float(np.partition(values, rank)[rank])


def far_readings_of_frame(depth: np.ndarray, far_ratio: float) -> np.ndarray:
    """:func:`far_readings` of one ``(H, W)`` numpy map (readings > 0, no NaN), by a partial sort:
    what the completer passes through at a frame's native resolution."""
    readings = depth[depth > 0]
    if readings.size == 0:
        return np.zeros(depth.shape, bool)
    return depth > far_ratio * np.float32(lower_quantile(readings, FAR_REFERENCE_QUANTILE))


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
        object_gate: add the object head and gate the trust by it (point 4 above); ``False``
            (the networks trained before it) keeps the reading head's trust alone.
        merge: ``"blend"`` or ``"select"``, how the output merges reading and completion outside
            training (point 5 above).
        far_ratio: outside training, the readings farther than this many times the frame's lower
            quartile reading are returned as they are and the network does not see them (point
            6 above; :data:`FAR_RATIO`, also for the checkpoints written before the setting);
            ``None``: none is.

    Forward: rgb (B, 3, H, W) in [0, 1], depth (B, 1, H, W) metres (0 = no reading), ``mask``
    ignored (passed on to ``net``). Returns a :class:`MergedDepth` (the output depth, (B, 1, H, W)
    metres, with the completion and the trust logits the loss needs).
    """

    def __init__(
        self, net: nn.Module, feature_layer: str = "decoder.head.3", feature_channels: int = 64,
        object_gate: bool = False, merge: str = "blend", far_ratio: float | None = FAR_RATIO,
    ) -> None:
        super().__init__()
        self.merge = check_merge_rule(merge)
        if far_ratio is not None and not (isinstance(far_ratio, (int, float)) and not isinstance(far_ratio, bool)
                                          and far_ratio > 1):
            raise ArgumentError(f"SensorMergeNet: {{far_ratio}} must be a number > 1 (times the frame's lower "
                                f"quartile reading) or null, got {far_ratio!r}", "far_ratio")
        self.far_ratio = None if far_ratio is None else float(far_ratio)
        self.net = net
        try:
            layer = net.get_submodule(feature_layer)
        except AttributeError as error:
            raise ArgumentError(f"SensorMergeNet: {{feature_layer}}={feature_layer!r} is not a layer of "
                                f"{type(net).__name__} ({error})", "feature_layer") from error
        self.feature_layer = feature_layer
        self.confidence = nn.Conv2d(int(feature_channels), 1, kernel_size=3, padding=1)
        self.object_head = nn.Conv2d(int(feature_channels), 1, kernel_size=3, padding=1) if object_gate else None
        self._features: torch.Tensor | None = None
        layer.register_forward_pre_hook(self._keep_features)

    def _keep_features(self, module: nn.Module, inputs: tuple[torch.Tensor, ...]) -> None:
        self._features = inputs[0]

    def heads(self, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor | None = None) -> MergedDepth:
        """The completion, the trust logit and the object logit, as a :class:`MergedDepth` whose
        ``depth`` is the completion (before the blend: :meth:`forward` blends)."""
        if depth.dim() != 4 or depth.shape[1] != 1:
            raise UserInputError(f"SensorMergeNet expects depth (B, 1, H, W), got {tuple(depth.shape)}")
        depth = sensor_readings(depth)
        far = self.far(depth)
        if far is not None:
            depth = torch.where(far, torch.zeros_like(depth), depth)
        scale = median_valid_depth(depth)
        normalised = depth / scale
        factor = self.net(rgb, normalised, mask)
        height, width = depth.shape[-2:]
        features, self._features = self._features, None
        trust_logit = self.confidence(features)[..., :height, :width]
        object_logit = None
        if self.object_head is not None:
            object_logit = self.object_head(features)[..., :height, :width]
            trust_logit = gated_trust_logit(trust_logit, object_logit)
        completed = fill_holes(normalised) * factor * scale
        return MergedDepth(completed, completed, trust_logit, object_logit)

    def far(self, depth: torch.Tensor) -> torch.Tensor | None:
        """The readings of ``depth`` (no NaN / Inf / < 0) the network does not see and returns as
        they are (point 6 above): :func:`far_readings`, outside training; ``None`` when none is."""
        if self.far_ratio is None or self.training:
            return None
        return far_readings(depth, self.far_ratio)

    def keep_far(self, merged: torch.Tensor, readings: torch.Tensor) -> torch.Tensor:
        """``merged`` with the far ``readings`` (:meth:`far`) in place: what :meth:`forward` returns.
        (:meth:`completion_and_trust` leaves them to its caller, which knows them at its own resolution:
        :class:`htmnet.infer.completer.DepthCompleter` at the frame's.)"""
        far = self.far(readings)
        return merged if far is None else torch.where(far, readings, merged)

    def completion_and_trust(self, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor | None = None):
        """The completion (B, 1, H, W) metres and the trust in the reading (B, 1, H, W) in [0, 1]."""
        output = self.heads(rgb, depth, mask)
        return output.completion, torch.sigmoid(output.trust_logit)

    @staticmethod
    def merge_reading(completed: torch.Tensor, trust: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """``trust * depth + (1 - trust) * completed`` where there is a reading, else ``completed``."""
        return torch.where(depth > 0, trust * depth + (1 - trust) * completed, completed)

    @staticmethod
    def select_reading(completed: torch.Tensor, trust: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """The reading where it is more likely right than not (``trust > 0.5``), else ``completed``."""
        return torch.where((depth > 0) & (trust > 0.5), depth, completed)

    def merged(self, completed: torch.Tensor, trust: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """The output depth by the ``merge`` rule (point 5 above); in training always the blend."""
        if self.merge == "select" and not self.training:
            return self.select_reading(completed, trust, depth)
        return self.merge_reading(completed, trust, depth)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor | None = None) -> MergedDepth:
        output = self.heads(rgb, depth, mask)
        readings = sensor_readings(depth)
        merged = self.merged(output.completion, torch.sigmoid(output.trust_logit), readings)
        return output._replace(depth=self.keep_far(merged, readings))
