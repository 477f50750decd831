"""Parameter-free baselines with HTMNet's interface ``forward(rgb, depth, mask=None) -> (B, 1, H, W)``.

- :class:`RawDepthBaseline`: the raw sensor depth, unchanged (what the metrics give with no
  completion at all).
- :class:`InpaintBaseline`: the holes (depth == 0) and, when given, the object mask filled by
  OpenCV inpainting on the float32 depth, one image at a time.
"""
from __future__ import annotations

import cv2
import numpy as np
import torch
from torch import nn

from htmnet.core.errors import ArgumentError, UserInputError

MILLIMETRES_PER_METRE = 1000.0


def _check_inputs(name: str, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor | None) -> None:
    if depth.dim() != 4 or depth.shape[1] != 1:
        raise UserInputError(f"{name} expects depth (B, 1, H, W), got {tuple(depth.shape)}")
    if rgb.dim() != 4 or rgb.shape[0] != depth.shape[0] or rgb.shape[-2:] != depth.shape[-2:]:
        raise UserInputError(f"{name}: rgb {tuple(rgb.shape)} does not match depth {tuple(depth.shape)}")
    if mask is not None and mask.shape != depth.shape:
        raise UserInputError(f"{name}: mask must have depth's shape {tuple(depth.shape)}, got {tuple(mask.shape)}")


class RawDepthBaseline(nn.Module):
    """Returns the raw depth as the completed depth."""

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        _check_inputs(type(self).__name__, rgb, depth, mask)
        return depth.clone()


class InpaintBaseline(nn.Module):
    """Fills depth == 0 and the mask (nonzero = fill) with ``cv2.inpaint`` per image.

    The depth is inpainted in millimetres: OpenCV's Telea update adds a gradient-direction term of
    up to ~1.4 in the image's own units (made for 8-bit intensities), which in metres would swamp
    the depth; in millimetres it stays within about 1.5 mm.

    Args:
        method: ``"telea"`` (Telea's fast marching) or ``"navier_stokes"``.
        radius: inpainting neighbourhood in pixels.
    """

    methods = {"telea": cv2.INPAINT_TELEA, "navier_stokes": cv2.INPAINT_NS}

    def __init__(self, method: str = "telea", radius: float = 5) -> None:
        super().__init__()
        if method not in self.methods:
            raise ArgumentError(f"InpaintBaseline: {{method}} must be one of {sorted(self.methods)}, got {method!r}",
                                "method")
        if radius <= 0:
            raise ArgumentError(f"InpaintBaseline: {{radius}} must be positive, got {radius}", "radius")
        self.method = method
        self.radius = float(radius)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        _check_inputs(type(self).__name__, rgb, depth, mask)
        depth_m = depth.detach()[:, 0].float().cpu().numpy()
        fill = depth_m == 0
        if mask is not None:
            fill |= mask.detach()[:, 0].cpu().numpy() != 0
        filled = np.stack(
            [
                cv2.inpaint(
                    image * MILLIMETRES_PER_METRE, holes.astype(np.uint8), self.radius, self.methods[self.method]
                )
                for image, holes in zip(depth_m, fill)
            ]
        )
        completed = np.where(fill, filled / MILLIMETRES_PER_METRE, depth_m)  # valid pixels stay bit-exact
        return torch.from_numpy(completed).unsqueeze(1).to(device=depth.device, dtype=depth.dtype)
