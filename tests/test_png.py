"""htmnet.core.png: the PNG files predict.py writes decode to exactly the pixels given, whichever encoder wrote them."""
from __future__ import annotations

import io

import cv2
import numpy as np
import pytest
from PIL import Image

from htmnet.core import png
from htmnet.core.png import png_bytes

ENCODERS = ["opencv", pytest.param("isal", marks=pytest.mark.skipif(png.isal_zlib is None, reason="isal missing"))]


def images() -> dict[str, np.ndarray]:
    """Odd sizes (rows not a multiple of anything), every value of each dtype's range, smooth and noisy parts."""
    rng = np.random.default_rng(3)
    depth = rng.integers(0, 65536, (37, 53), dtype=np.uint16)
    depth[:, :20] = np.arange(400, 400 + 20 * 37, dtype=np.uint16).reshape(37, 20)  # a smooth ramp
    return {
        "depth": depth,
        "trust": rng.integers(0, 256, (41, 29), dtype=np.uint8),
        "panel": rng.integers(0, 256, (19, 31, 3), dtype=np.uint8),
    }


def decoded_by_opencv(data: bytes, image: np.ndarray) -> np.ndarray:
    pixels = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    return cv2.cvtColor(pixels, cv2.COLOR_BGR2RGB) if image.ndim == 3 else pixels


@pytest.mark.parametrize("encoder", ENCODERS)
@pytest.mark.parametrize("name", ["depth", "trust", "panel"])
def test_png_decodes_to_the_same_pixels(encoder, name):
    # catches a wrong SUB filter (e.g. a 16-bit pixel's bytes subtracted one byte to the left), a
    # little-endian uint16, swapped colour channels or a wrong header (bit depth, colour type)
    image = images()[name]
    data = png_bytes(image, encoder)
    from_opencv = decoded_by_opencv(data, image)
    assert from_opencv.dtype == image.dtype and from_opencv.shape == image.shape
    np.testing.assert_array_equal(from_opencv, image)
    from_pillow = np.asarray(Image.open(io.BytesIO(data)))  # a second decoder, libpng not involved in its parsing
    np.testing.assert_array_equal(from_pillow.astype(image.dtype), image)


def test_without_isal_opencv_writes_its_own_bytes(monkeypatch):
    # catches the fallback not being OpenCV's encoder (a missing isal must not break predict.py)
    monkeypatch.setattr(png, "isal_zlib", None)
    depth = images()["depth"]
    assert png_bytes(depth) == cv2.imencode(".png", depth)[1].tobytes()
    with pytest.raises(ValueError, match="isal"):
        png_bytes(depth, "isal")


@pytest.mark.skipif(png.isal_zlib is None, reason="isal missing")
def test_isal_is_the_default_where_installed():
    depth = images()["depth"]
    assert png_bytes(depth) == png_bytes(depth, "isal") != png_bytes(depth, "opencv")


@pytest.mark.parametrize("image", [np.zeros((4, 4), np.float32), np.zeros((4, 4, 4), np.uint8),
                                   np.zeros((4, 4, 3), np.uint16)])
def test_other_images_are_refused(image):
    with pytest.raises(ValueError, match="png_bytes takes"):
        png_bytes(image)
