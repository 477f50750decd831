"""Camera matrices: building, rescaling and parsing the pinhole intrinsics ``K``.

Every 3x3 camera matrix of htmnet is built here (:func:`camera_matrix`,
:func:`intrinsics_from_fov`), rescaled or mirrored here (:func:`scale_intrinsics`,
:func:`mirror_intrinsics`) and read from a camera file here (:func:`read_camera_yaml`,
:func:`read_camera_npy`); the dataset loaders read their own metadata and call these.

Three forms are accepted (:func:`parse_intrinsics`):

* four numbers ``fx, fy, cx, cy`` in pixels (a string ``"fx,fy,cx,cy"`` or a sequence);
* a ClearGrasp ``camera_intrinsics.yaml`` with keys ``fx``, ``fy``, ``cx``, ``cy`` and the
  resolution they belong to, ``xres`` (width) and ``yres`` (height);
* a ``.npy`` 3x3 camera matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` (TransCG's
  ``camIntrinsics-D435.npy``, which belongs to 1280x720 frames but does not say so).

When the resolution the values belong to is known (the YAML's ``xres``/``yres``, or
``size_hw`` given explicitly), :meth:`CameraIntrinsics.for_size` rescales them to a frame of
another size: fx and cx by ``W' / W``, fy and cy by ``H' / H``. Otherwise they are taken to
belong to the frame they are used with, and a principal point outside that frame is refused as
a sign that they belong to a larger image.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml

from htmnet.core.errors import CorruptFileError, UserInputError


@dataclasses.dataclass(frozen=True)
class CameraIntrinsics:
    """A pinhole camera matrix and, when known, the ``(H, W)`` resolution it belongs to.

    Attributes:
        matrix: ``(3, 3)`` float64 ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``, pixels.
        size_hw: the frame size the matrix belongs to, or ``None`` (= the frame it is used with).
        source: where the values came from, used in error messages.
    """

    matrix: np.ndarray
    size_hw: tuple[int, int] | None
    source: str

    def for_size(self, size_hw: Sequence[int]) -> np.ndarray:
        """The camera matrix for a frame of ``size_hw = (H, W)`` pixels (rescaled when needed)."""
        height, width = int(size_hw[0]), int(size_hw[1])
        matrix = self.matrix if self.size_hw is None else scale_intrinsics(self.matrix, self.size_hw, (height, width))
        cx, cy = matrix[0, 2], matrix[1, 2]
        if not (0 <= cx <= width and 0 <= cy <= height):
            raise UserInputError(
                f"intrinsics {self.source}: principal point (cx={cx:g}, cy={cy:g}) lies outside the "
                f"{width}x{height} frame; the values belong to another resolution: give it as "
                "intrinsics_size=[H,W]"
            )
        return matrix


def camera_matrix(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` as float64."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=np.float64)


def intrinsics_from_fov(fov_x: float, fov_y: float, width: int, height: int) -> np.ndarray:
    """Camera matrix of a ``width x height`` image with fields of view ``fov_x``, ``fov_y`` (radians).

    ``fx = (W/2) / tan(fov_x/2)``, ``fy = (H/2) / tan(fov_y/2)``, ``cx = W/2``, ``cy = H/2``.
    """
    return camera_matrix((width / 2) / math.tan(fov_x / 2), (height / 2) / math.tan(fov_y / 2), width / 2, height / 2)


def scale_intrinsics(intrinsics: np.ndarray, from_hw: Sequence[int], to_hw: Sequence[int]) -> np.ndarray:
    """Camera matrix of an image resized from ``from_hw`` to ``to_hw`` (both ``(H, W)``).

    fx and cx scale by ``W' / W``, fy and cy by ``H' / H``; the result is float64.
    """
    intrinsics = np.asarray(intrinsics, dtype=np.float64)
    if intrinsics.shape != (3, 3):
        raise UserInputError(f"intrinsics must be a 3x3 matrix, got shape {intrinsics.shape}")
    scaled = intrinsics.copy()
    scaled[0, [0, 2]] *= to_hw[1] / from_hw[1]
    scaled[1, [1, 2]] *= to_hw[0] / from_hw[0]
    return scaled


def mirror_intrinsics(intrinsics: np.ndarray, size_hw: Sequence[int], horizontal: bool) -> np.ndarray:
    """Camera matrix of a ``size_hw = (H, W)`` image mirrored horizontally (or vertically).

    A horizontal flip sends column ``u`` to ``W - 1 - u`` and so ``cx`` to ``W - 1 - cx``;
    a vertical one ``cy`` to ``H - 1 - cy``. The result is a float64 copy.
    """
    mirrored = np.array(intrinsics, dtype=np.float64)
    row, side = (0, size_hw[1]) if horizontal else (1, size_hw[0])
    mirrored[row, 2] = side - 1 - mirrored[row, 2]
    return mirrored


def read_camera_yaml(path: Path) -> tuple[np.ndarray, tuple[int, int]]:
    """Camera matrix and its ``(H, W)`` from a ClearGrasp-style ``camera_intrinsics.yaml``
    (keys ``fx``, ``fy``, ``cx``, ``cy``, ``xres``, ``yres``)."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found (every real ClearGrasp camera folder has one)")
    try:
        values = yaml.safe_load(path.read_text(encoding="utf-8"))
        fx, fy, cx, cy = (float(values[key]) for key in ("fx", "fy", "cx", "cy"))
        hw = (int(values["yres"]), int(values["xres"]))
    except (yaml.YAMLError, KeyError, TypeError, ValueError) as error:
        raise CorruptFileError(path, f"expected fx, fy, cx, cy, xres, yres ({error!r})") from error
    return camera_matrix(fx, fy, cx, cy), hw


def read_camera_npy(path: Path) -> np.ndarray:
    """A 3x3 pinhole camera matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` from a ``.npy`` file, float64."""
    try:
        matrix = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as error:
        raise CorruptFileError(path, f"cannot read .npy ({error})") from error
    if matrix.shape != (3, 3) or not np.issubdtype(matrix.dtype, np.number):
        raise CorruptFileError(path, f"expected a numeric 3x3 camera matrix, found {matrix.dtype} {matrix.shape}")
    matrix = matrix.astype(np.float64)
    if not np.allclose(matrix[2], [0.0, 0.0, 1.0]) or matrix[0, 1] != 0 or matrix[1, 0] != 0:
        raise CorruptFileError(path, f"not a pinhole camera matrix [[fx,0,cx],[0,fy,cy],[0,0,1]]: {matrix.tolist()}")
    return matrix


def _checked(matrix: np.ndarray, source: str) -> np.ndarray:
    if not np.isfinite(matrix).all() or matrix[0, 0] <= 0 or matrix[1, 1] <= 0:
        raise UserInputError(
            f"intrinsics {source}: fx and fy must be positive and all values finite, got {matrix.tolist()}"
        )
    return matrix


def _from_numbers(values: Sequence, source: str) -> np.ndarray:
    try:
        numbers = [float(value) for value in values]
    except (TypeError, ValueError):
        numbers = []
    if len(numbers) != 4:
        raise UserInputError(
            f"intrinsics {source}: expected four numbers fx,fy,cx,cy (e.g. intrinsics=[921,921,642,359]), "
            "a camera_intrinsics.yaml or a 3x3 .npy"
        )
    return camera_matrix(*numbers)


def parse_intrinsics(spec: str | Path | Sequence[float], size_hw: Sequence[int] | None = None) -> CameraIntrinsics:
    """Read intrinsics from ``"fx,fy,cx,cy"``, four numbers, a ``.yaml`` or a 3x3 ``.npy`` file.

    Args:
        spec: the numbers, or the path of a ``camera_intrinsics.yaml`` / ``.npy`` file.
        size_hw: the ``(H, W)`` resolution the values belong to; overrides a YAML's
            ``xres``/``yres``. ``None``: the YAML's, else the frame they are used with.

    Raises:
        FileNotFoundError: ``spec`` names a ``.yaml``/``.yml``/``.npy`` file that does not exist.
        CorruptFileError: the file cannot be read as intrinsics.
        UserInputError: anything else that is not intrinsics.
    """
    stated_size = None
    if isinstance(spec, (str, Path)) and Path(spec).suffix.lower() in (".yaml", ".yml", ".npy"):
        path = Path(spec)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: intrinsics file not found")
        if path.suffix.lower() == ".npy":
            matrix = read_camera_npy(path)
        else:
            matrix, stated_size = read_camera_yaml(path)
        source = str(path)
    elif isinstance(spec, str):
        source = repr(spec)
        matrix = _from_numbers(spec.split(","), source)
    else:
        source = str(list(spec))
        matrix = _from_numbers(spec, source)
    if size_hw is not None:
        if len(size_hw) != 2 or min(int(s) for s in size_hw) <= 0:
            raise UserInputError(f"intrinsics_size must be [H, W] in pixels, got {list(size_hw)}")
        stated_size = (int(size_hw[0]), int(size_hw[1]))
    return CameraIntrinsics(_checked(matrix, source), stated_size, source)
