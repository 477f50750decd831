"""Lossless PNG encoding of the per-frame files ``predict.py`` writes (depth, trust, panel).

OpenCV's encoder (libpng and zlib at level 1) spends 8 ms on a 640x480 uint16 depth map and 27 ms
on a 1280x720 one on a 2-core AVX2 EPYC: on a camera stream that CPU time is taken from the
network (docs/camera-loop.md). :func:`png_bytes` writes the same pixels with Intel's ISA-L
deflate (``isal``, in the ``camera`` extra) where it is installed: every row SUB-filtered (each
byte minus the one a pixel to its left, as OpenCV's default does), one IDAT chunk compressed at
ISA-L's level 1, 3-5 times less CPU for files of about the same size. Without ``isal`` it falls
back to OpenCV. Either file decodes to exactly the same pixels; the bytes of the two differ.
"""
from __future__ import annotations

import struct
import zlib

import cv2
import numpy as np

try:
    from isal import isal_zlib
except ImportError:  # the camera extra is not installed: OpenCV encodes
    isal_zlib = None

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
ISAL_LEVEL = 1
"""ISA-L's compression level (0-3): 1 compressed the bench's depth and trust maps as small as 2 and 3 did, quicker."""
GREY, RGB = 0, 2
"""PNG colour types."""


def png_bytes(image: np.ndarray, encoder: str | None = None) -> bytes:
    """A PNG file of ``image``: ``(H, W)`` uint8 or uint16 grey, or ``(H, W, 3)`` uint8 RGB (RGB order).

    ``encoder``: ``"isal"`` or ``"opencv"``; ``None``: ISA-L where it is installed, else OpenCV.
    """
    grey = image.ndim == 2 and image.dtype in (np.uint8, np.uint16)
    rgb = image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8
    if not (grey or rgb):
        raise ValueError(f"png_bytes takes (H, W) uint8/uint16 or (H, W, 3) uint8 images, got {image.dtype} "
                         f"{image.shape}")
    if encoder is None:
        encoder = "opencv" if isal_zlib is None else "isal"
    if encoder == "opencv":
        ok, encoded = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if rgb else image)
        if not ok:
            raise RuntimeError(f"OpenCV could not encode a {image.dtype} {image.shape} image as PNG")
        return encoded.tobytes()
    if encoder != "isal" or isal_zlib is None:
        raise ValueError(f"encoder must be 'isal' (installed: {isal_zlib is not None}) or 'opencv', got {encoder!r}")
    height, width = image.shape[:2]
    bit_depth = 8 * image.dtype.itemsize
    header = struct.pack(">IIBBBBB", width, height, bit_depth, RGB if rgb else GREY, 0, 0, 0)
    rows = _sub_filtered_rows(image)
    return (PNG_SIGNATURE + _chunk(b"IHDR", header) + _chunk(b"IDAT", isal_zlib.compress(rows, ISAL_LEVEL))
            + _chunk(b"IEND", b""))


def _sub_filtered_rows(image: np.ndarray) -> np.ndarray:
    """PNG's scanlines of ``image``: each row's big-endian bytes with filter type 1 (SUB) first."""
    height = image.shape[0]
    raw = image.astype(image.dtype.newbyteorder(">"), copy=False).reshape(height, -1).view(np.uint8)
    pixel_bytes = image.dtype.itemsize * (image.shape[2] if image.ndim == 3 else 1)
    rows = np.empty((height, raw.shape[1] + 1), np.uint8)
    rows[:, 0] = 1
    rows[:, 1 : 1 + pixel_bytes] = raw[:, :pixel_bytes]
    np.subtract(raw[:, pixel_bytes:], raw[:, :-pixel_bytes], out=rows[:, 1 + pixel_bytes :])  # modulo 256
    return rows


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
