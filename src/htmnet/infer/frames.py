"""The frames a camera delivers and the frames the network gives back, as plain numpy data.

:class:`CameraFrame` is what a frame source yields (``htmnet.infer.realsense``, or any iterable a
robot builds itself); :class:`CompletedFrame` is what :meth:`htmnet.infer.completer.DepthCompleter.stream`
yields. Neither knows about torch, Hydra or pyrealsense2.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Iterator

import numpy as np


@dataclasses.dataclass(frozen=True)
class CameraFrame:
    """One RGB-D frame, depth registered to the colour image.

    Attributes:
        rgb: ``(H, W, 3)`` uint8 RGB.
        depth: ``(H, W)`` float32 metres on the colour image's pixel grid, 0 = no reading.
        intrinsics: ``(3, 3)`` camera matrix of the colour image (the grid ``depth`` lies on).
        timestamp_ms: the device's timestamp of the colour frame, milliseconds.
        number: the device's number of the colour frame.
    """

    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: np.ndarray
    timestamp_ms: float
    number: int


@dataclasses.dataclass(frozen=True)
class CompletedFrame:
    """A :class:`CameraFrame` and the network's completed depth for it.

    Attributes:
        rgb, intrinsics, timestamp_ms, number: as in :class:`CameraFrame`.
        raw: the sensor's depth the network was given, float32 metres, 0 = no reading.
        completed: ``(H, W)`` float32 metres at the colour image's resolution.
        trust: ``(H, W)`` float32 in [0, 1], the network's trust in the sensor's reading
            (:class:`htmnet.models.SensorMergeNet`); ``None`` for a network without one.
    """

    rgb: np.ndarray
    raw: np.ndarray
    completed: np.ndarray
    intrinsics: np.ndarray
    timestamp_ms: float
    number: int
    trust: np.ndarray | None = None


def select_frames(
    frames: Iterable[CameraFrame],
    skip_frames: int = 0,
    every: int = 1,
    max_frames: int | None = None,
    duration_s: float | None = None,
) -> Iterator[CameraFrame]:
    """The frames of a stream that a run uses.

    Args:
        frames: the stream, in order.
        skip_frames: frames dropped at the start (a live camera's auto-exposure settling).
        every: keep one frame in ``every`` after those (1 = all).
        max_frames: stop after this many kept frames (``None``: no limit).
        duration_s: stop at the first frame more than this many seconds (device timestamps)
            after the first kept one (``None``: no limit).
    """
    if max_frames is not None and max_frames < 1:
        return
    kept = 0
    first_ms = None
    for index, frame in enumerate(frames):
        if index < skip_frames or (index - skip_frames) % every:
            continue
        first_ms = frame.timestamp_ms if first_ms is None else first_ms
        if duration_s is not None and frame.timestamp_ms - first_ms > duration_s * 1000.0:
            return
        yield frame
        kept += 1
        if max_frames is not None and kept >= max_frames:
            return  # before the next frame is captured
