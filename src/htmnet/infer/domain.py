"""Is a frame like the ones the checkpoint was trained on? Warnings, before users blame the model.

A network trained at one size on one depth range, with the holes of its training sensor, sees
anything else as something new: readings beyond the trained range are given to it as "no
reading" (and returned as they are), a frame of another aspect ratio is stretched to the working size, a small frame is
upsampled. :class:`TrainingDomain` says, per frame, how a frame differs; :class:`DomainWatch`
logs each kind of difference once per run (with the first frame that shows it) and counts the
frames, so that ``predict.py`` on files, a camera and a recording all warn the same way.
"""
from __future__ import annotations

import dataclasses
import logging

import numpy as np

from htmnet.data.preprocess import valid_depth
from htmnet.models.sensor_merge import far_readings_of_frame

log = logging.getLogger("htmnet")


def network_readings(depth: np.ndarray, depth_min: float, depth_max: float, far_ratio: float | None) -> np.ndarray:
    """(H, W) bool: the readings of a frame the network sees, those inside the trained range
    (:func:`htmnet.data.preprocess.valid_depth`) less, with a ``far_ratio``, the far ones
    (:func:`htmnet.models.sensor_merge.far_readings_of_frame`, judged among the readings in the range)."""
    usable = valid_depth(depth, depth_min, depth_max)
    if far_ratio is not None:
        usable &= ~far_readings_of_frame(np.where(usable, depth, np.float32(0)), far_ratio)
    return usable


@dataclasses.dataclass(frozen=True)
class TrainingDomain:
    """What a checkpoint was trained on (its ``data.*``) and how far a frame may stray from it.

    Attributes:
        image_size: the working ``(h, w)``.
        depth_min, depth_max: the trained depth range, metres.
        max_out_of_range: largest acceptable share of the sensor's readings outside the range.
        max_missing: largest acceptable share of pixels without a usable reading (0, NaN or out
            of range) — far more holes than a training frame has.
        max_aspect_change: largest acceptable relative difference of W/H to the working size's.
        max_upsampling: largest acceptable factor by which a frame's side is enlarged.
        aspect: how frames reach the working size (:func:`htmnet.data.preprocess.working_size`):
            ``stretch`` to ``image_size`` (another aspect ratio is distorted), or ``keep`` (scaled
            by the short side: any aspect ratio is fine).
        far_ratio: the network's cut of far readings (:class:`htmnet.models.SensorMergeNet`,
            point 6): readings beyond it count as outside the range, which they are to the
            network; ``None``: no cut.
    """

    image_size: tuple[int, int]
    depth_min: float
    depth_max: float
    max_out_of_range: float = 0.2
    max_missing: float = 0.6
    max_aspect_change: float = 0.1
    max_upsampling: float = 1.5
    aspect: str = "stretch"
    far_ratio: float | None = None

    def differences(self, depth: np.ndarray) -> dict[str, str]:
        """Kind (``range``, ``missing``, ``aspect``, ``size``) -> what is different, for one
        ``(H, W)`` depth map in metres (0 / NaN = no reading); empty when the frame fits."""
        found = {}
        readings = np.isfinite(depth) & (depth > 0)
        usable = network_readings(depth, self.depth_min, self.depth_max, self.far_ratio)
        beyond = ("" if self.far_ratio is None
                  else f" or beyond {self.far_ratio:g} times the frame's lower-quartile reading")
        count = np.count_nonzero(readings)
        outside = count - np.count_nonzero(usable)
        if count and outside / count > self.max_out_of_range:
            found["range"] = (
                f"{outside / count:.0%} of the depth readings lie outside the trained range "
                f"[{self.depth_min:g}, {self.depth_max:g}] m{beyond} (median {np.median(depth[readings]):.3g} m) "
                "and reach the network as holes (the output returns them as they are)"
            )
        missing = 1.0 - (count - outside) / usable.size
        if missing > self.max_missing:
            found["missing"] = f"{missing:.0%} of the pixels have no usable depth reading"
        height, width = depth.shape
        trained_h, trained_w = self.image_size
        if self.aspect == "keep":  # the frame keeps its aspect: its short side becomes the trained one's
            upsampling = min(trained_h, trained_w) / min(height, width)
        else:
            aspect, trained_aspect = width / height, trained_w / trained_h
            if abs(aspect / trained_aspect - 1.0) > self.max_aspect_change:
                found["aspect"] = (
                    f"the {width}x{height} frame (W/H {aspect:.3g}) is stretched to the trained "
                    f"{trained_w}x{trained_h} (W/H {trained_aspect:.3g})"
                )
            upsampling = max(trained_h / height, trained_w / width)
        if upsampling > self.max_upsampling:
            found["size"] = (
                f"the {width}x{height} frame is upsampled {upsampling:.3g}x to the trained {trained_w}x{trained_h}"
            )
        return found


class DomainWatch:
    """Warns once per kind of difference (naming the first frame) and counts the frames showing it."""

    def __init__(self, domain: TrainingDomain) -> None:
        self.domain = domain
        self.frames: dict[str, int] = {}
        self.checked = 0

    def check(self, depth: np.ndarray, name: str) -> dict[str, str]:
        """Check one frame (``name`` names it in the warning); returns its differences."""
        self.checked += 1
        found = self.domain.differences(depth)
        for kind, text in found.items():
            if kind not in self.frames:
                log.warning("%s: %s; unlike the checkpoint's training data, expect worse completions", name, text)
            self.frames[kind] = self.frames.get(kind, 0) + 1
        return found

    def summary(self) -> str | None:
        """``"range: 12 of 40 frames, ..."``, or ``None`` when every frame fitted."""
        if not self.frames:
            return None
        return ", ".join(f"{kind}: {count} of {self.checked} frames" for kind, count in self.frames.items())
