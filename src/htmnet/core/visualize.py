"""Pictures of depth maps: colour-mapped depth, relative error maps and side-by-side panels.

Used by the validation image logger and by ``predict.py``. The error map is the paper's
``|d - d*| / d*`` (Sec. IV-C), shown on valid ground-truth pixels only. The change map shows
what the network did to the sensor's depth: the same relative difference, to the raw reading,
where there was one, and the filled holes in one flat colour. The trust map shows the
network's probability that each reading is right, on a fixed 0..1 scale, black where there is
no reading.
"""
from __future__ import annotations

import cv2
import numpy as np


def colorize_depth(depth: np.ndarray, vmin: float, vmax: float, colormap: int = cv2.COLORMAP_TURBO) -> np.ndarray:
    """(H, W) metres -> (H, W, 3) uint8 RGB on the shared scale [vmin, vmax]; 0 (no depth) is black."""
    span = max(vmax - vmin, 1e-6)
    scaled = np.clip((depth - vmin) / span, 0.0, 1.0)
    rgb = cv2.applyColorMap((scaled * 255).astype(np.uint8), colormap)[..., ::-1].copy()
    rgb[~(depth > 0)] = 0
    return rgb


def relative_error_map(pred: np.ndarray, gt: np.ndarray, max_error: float = 0.1) -> np.ndarray:
    """The paper's error picture ``|d - d*| / d*`` in (H, W, 3) uint8, saturating at ``max_error``."""
    valid = gt > 0
    error = np.zeros_like(gt, dtype=np.float32)
    error[valid] = np.abs(pred[valid] - gt[valid]) / gt[valid]
    scaled = np.clip(error / max_error, 0.0, 1.0)
    rgb = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_INFERNO)[..., ::-1].copy()
    rgb[~valid] = 0
    return rgb


FILLED_COLOR = (0, 255, 255)
"""Colour of the change map's pixels where the sensor had no reading and the network filled one (cyan)."""


def change_map(raw: np.ndarray, pred: np.ndarray, max_change: float = 0.1) -> np.ndarray:
    """What completion changed, (H, W, 3) uint8: ``|d - raw| / raw`` where the sensor had a reading
    (saturating at ``max_change``), :data:`FILLED_COLOR` where it had none and ``pred`` > 0."""
    out = relative_error_map(pred, raw, max_error=max_change)
    out[~(raw > 0) & (pred > 0)] = FILLED_COLOR
    return out


def trust_map(trust: np.ndarray, raw: np.ndarray) -> np.ndarray:
    """The trust in each reading, (H, W, 3) uint8: 0 (dark blue) to 1 (yellow), VIRIDIS; black
    where ``raw`` has no reading."""
    rgb = cv2.applyColorMap(trust_to_u8(trust), cv2.COLORMAP_VIRIDIS)[..., ::-1].copy()
    rgb[~(raw > 0)] = 0
    return rgb


def trust_to_u8(trust: np.ndarray) -> np.ndarray:
    """A trust map in [0, 1] as 8 bits: ``round(255 * trust)`` (``predict.py``'s ``<stem>_trust.png``);
    one temporary, scaled and rounded in place."""
    scaled = np.clip(trust, 0.0, 1.0)
    scaled *= 255.0
    np.round(scaled, out=scaled)
    return scaled.astype(np.uint8)


def depth_range(*maps: np.ndarray) -> tuple[float, float]:
    """A shared colour scale for several depth maps: the 1st..99th percentile of their valid pixels."""
    values = np.concatenate([m[m > 0].ravel() for m in maps])
    if values.size == 0:
        return 0.0, 1.0
    low, high = np.percentile(values, [1, 99])
    return float(low), float(max(high, low + 1e-3))


def label(image: np.ndarray, text: str) -> np.ndarray:
    """Write ``text`` in the top-left corner of an RGB uint8 image (returns a copy)."""
    out = image.copy()
    scale = max(image.shape[0] / 400.0, 0.35)
    thickness = max(int(round(scale * 2)), 1)
    org = (4, int(14 * scale) + 4)
    cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), thickness + 2, cv2.LINE_AA)
    cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), thickness, cv2.LINE_AA)
    return out


def depth_panel(
    rgb: np.ndarray,
    raw: np.ndarray,
    pred: np.ndarray,
    gt: np.ndarray | None = None,
    change: bool = False,
    trust: np.ndarray | None = None,
) -> np.ndarray:
    """One row: input RGB | raw depth | completed depth [| ground truth | relative error] [| change]
    [| trust].

    Args:
        rgb: (H, W, 3) uint8 RGB. raw, pred, gt: (H, W) metres, 0 = no depth.
        change: add the :func:`change_map` of ``pred`` against ``raw``.
        trust: (H, W) trust in the readings, [0, 1]: add its :func:`trust_map`.
    """
    maps = [raw, pred] + ([gt] if gt is not None else [])
    vmin, vmax = depth_range(*maps)
    tiles = [
        label(rgb, "rgb"),
        label(colorize_depth(raw, vmin, vmax), "raw depth"),
        label(colorize_depth(pred, vmin, vmax), "completed"),
    ]
    if gt is not None:
        tiles.append(label(colorize_depth(gt, vmin, vmax), "ground truth"))
        tiles.append(label(relative_error_map(pred, gt), "|d-d*|/d*"))
    if change:
        tiles.append(label(change_map(raw, pred), "change"))
    if trust is not None:
        tiles.append(label(trust_map(trust, raw), "trust"))
    return np.concatenate(tiles, axis=1)
