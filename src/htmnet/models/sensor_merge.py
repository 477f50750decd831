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
3. **Merge.** Where the sensor has a reading and the completion agrees with it within the
   sensor's own tolerance ``tolerance_m + tolerance_rel * raw``, the reading is returned
   unchanged (:meth:`SensorMergeNet.merge_reading`); elsewhere (holes, glass read through to
   the table behind, flying pixels) the completion. ``htmnet.inference`` applies the same merge
   once more at the frame's native resolution, after resizing the completion back, so the
   sensor's good pixels come back sharp and exact.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from htmnet.errors import UserInputError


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
    """Scale-normalised residual completion with the sensor's trustworthy readings merged back.

    Args:
        net: the completion network, ``forward(rgb, depth, mask=None) -> (B, 1, H, W)``, whose
            untrained output is the constant 1 (HTMNet's decoder head with
            ``output_init_depth: 1.0``); it predicts the factor ``g`` above.
        tolerance_m, tolerance_rel: a reading is kept where ``|completion - reading| <=
            tolerance_m + tolerance_rel * reading`` (metres; the D4xx / L515 noise at 1 m is a
            few millimetres, the glass read-through errors are centimetres).

    Forward: rgb (B, 3, H, W) in [0, 1], depth (B, 1, H, W) metres (0 = no reading), ``mask``
    ignored (passed on to ``net``). Returns (B, 1, H, W) metres.
    """

    def __init__(self, net: nn.Module, tolerance_m: float = 0.01, tolerance_rel: float = 0.01) -> None:
        super().__init__()
        if tolerance_m < 0 or tolerance_rel < 0:
            raise UserInputError(
                f"SensorMergeNet: model.tolerance_m ({tolerance_m}) and model.tolerance_rel ({tolerance_rel}) "
                "must be >= 0"
            )
        self.net = net
        self.tolerance_m = float(tolerance_m)
        self.tolerance_rel = float(tolerance_rel)

    def merge_reading(self, completed: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """``depth`` where it is a reading within tolerance of ``completed``, else ``completed``."""
        agrees = (depth > 0) & ((completed - depth).abs() <= self.tolerance_m + self.tolerance_rel * depth)
        return torch.where(agrees, depth, completed)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        if depth.dim() != 4 or depth.shape[1] != 1:
            raise UserInputError(f"SensorMergeNet expects depth (B, 1, H, W), got {tuple(depth.shape)}")
        depth = torch.nan_to_num(depth, nan=0.0, posinf=0.0, neginf=0.0).clamp(min=0)
        scale = median_valid_depth(depth)
        normalised = depth / scale
        factor = self.net(rgb, normalised, mask)
        completed = fill_holes(normalised) * factor * scale
        return self.merge_reading(completed, depth)
