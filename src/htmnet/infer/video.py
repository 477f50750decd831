"""An MP4 of RGB pictures (OpenCV's ``mp4v`` writer, which needs no display and no system codec).

Frames are written as they come, under a hidden temporary name
(:class:`htmnet.core.files.PendingFile`) that :meth:`PanelVideo.close` renames into place, so the
file a person opens is always a finished one: after a camera was unplugged mid-run too, since
``predict.py`` closes the video on every exit.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from htmnet.core.errors import UserInputError
from htmnet.core.files import PendingFile


class PanelVideo:
    """Writes ``(H, W, 3)`` uint8 RGB pictures of one size to ``path`` at ``fps`` frames per second.

    The size is the first picture's; odd sides are padded by one black row / column (MPEG-4
    wants even ones). ``frames`` counts what was written.
    """

    def __init__(self, path: str | Path, fps: float) -> None:
        if not fps > 0:
            raise UserInputError(f"PanelVideo({path}): fps must be > 0, got {fps}")
        self.path = Path(path)
        self.fps = float(fps)
        self.frames = 0
        self._pending: PendingFile | None = None
        self._writer = None
        self._size = None

    def write(self, rgb: np.ndarray) -> None:
        height, width = rgb.shape[:2]
        if self._writer is None:
            self._size = (width + width % 2, height + height % 2)
            self._pending = PendingFile(self.path, keep_suffix=True)  # OpenCV picks the container by the suffix
            self._writer = cv2.VideoWriter(
                str(self._pending.tmp), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, self._size
            )
            if not self._writer.isOpened():
                self._writer = None
                raise RuntimeError(f"OpenCV cannot write an mp4v video to {self._pending.tmp}")
        elif (width + width % 2, height + height % 2) != self._size:
            raise UserInputError(f"{self.path}: picture {width}x{height} after {self._size[0]}x{self._size[1]} ones")
        bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
        if (width, height) != self._size:
            bgr = cv2.copyMakeBorder(bgr, 0, self._size[1] - height, 0, self._size[0] - width, cv2.BORDER_CONSTANT)
        self._writer.write(bgr)
        self.frames += 1

    def close(self) -> Path | None:
        """Finish the file and move it into place; ``None`` when no picture was written."""
        if self._writer is None:
            return None
        writer, self._writer = self._writer, None
        writer.release()
        return self._pending.commit()
