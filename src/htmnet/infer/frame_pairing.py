"""Depth and colour frames paired by their timestamps, whatever order they arrive in.

A RealSense recording stores each stream's frames in the order the recorder received them; on a
loaded computer one stream can run several frames ahead of the other (every depth frame of a
burst before its colour frames). Pairing by arrival, as librealsense's pipeline does for a
recording, then gives each colour frame the newest depth frame, a wrong one. Here each colour
frame gets the depth frame nearest to it in time, and none at all when no depth frame lies within
the tolerance (half the slower stream's frame period for a recording).
"""
from __future__ import annotations

from collections import deque
from collections.abc import Iterator
from typing import Generic, TypeVar

from htmnet.core.errors import ArgumentError

Depth = TypeVar("Depth")
Color = TypeVar("Color")


class NearestTimestampPairing(Generic[Depth, Color]):
    """Pairs each colour frame with the depth frame nearest in time, as frames arrive.

    Each stream's frames must arrive in their own time order; how the two streams interleave does
    not matter. A pair is given out as soon as it is certain: once a depth frame at or after the
    colour frame's time has arrived, or the depth stream has ended (a camera whose depth frames
    come just before their colour frames pairs each one a depth frame later).

    Args:
        tolerance_ms: the largest time difference of a pair; a colour frame without a depth frame
            this close is skipped and counted in :attr:`skipped_color`.
    """

    def __init__(self, tolerance_ms: float) -> None:
        if not tolerance_ms > 0:
            raise ArgumentError(f"{{tolerance_ms}} must be > 0 milliseconds, got {tolerance_ms}", "tolerance_ms")
        self.tolerance_ms = float(tolerance_ms)
        self.skipped_color = 0
        self._depth: deque[tuple[float, Depth]] = deque()
        self._color: deque[tuple[float, Color]] = deque()

    def add_depth(self, timestamp_ms: float, frame: Depth) -> None:
        self._depth.append((float(timestamp_ms), frame))

    def add_color(self, timestamp_ms: float, frame: Color) -> None:
        self._color.append((float(timestamp_ms), frame))

    def pairs(self, ended: bool = False) -> Iterator[tuple[Depth, Color]]:
        """The ``(depth, colour)`` pairs now certain; ``ended=True``: both streams are over, pair the rest."""
        while self._color:
            color_ms, color = self._color[0]
            while len(self._depth) >= 2 and self._depth[1][0] <= color_ms:
                self._depth.popleft()  # a later depth frame is still no later than the colour frame
            if not self._depth or (self._depth[0][0] < color_ms and len(self._depth) < 2):
                if not ended:
                    return  # the nearest depth frame may be yet to come
                nearest = self._depth[0] if self._depth else None
            else:
                nearest = min(list(self._depth)[:2], key=lambda item: abs(item[0] - color_ms))
            self._color.popleft()
            if nearest is not None and abs(nearest[0] - color_ms) <= self.tolerance_ms:
                yield nearest[1], color
            else:
                self.skipped_color += 1
