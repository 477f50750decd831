"""Readers and writers for the image files of the depth-completion datasets.

Every reader names the file in its error: a missing file raises :class:`FileNotFoundError`, a
file that exists but cannot be decoded, or holds the wrong kind of data, raises
:class:`htmnet.core.errors.CorruptFileError` (a :class:`ValueError`) saying what is wrong with it.

* PNG / JPEG go through OpenCV (bytes read with numpy, decoded with ``cv2.imdecode``, which
  refuses truncated files instead of returning a half-grey image).
* EXR goes through the ``openexr`` package: PyPI's OpenCV wheels are built without OpenEXR.
  ClearGrasp stores depth as one ``RGB`` layer of half floats with R = G = B; STD's depth is
  read as its first channel.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import OpenEXR

from htmnet.core.errors import CorruptFileError, UserInputError

PathLike = str | Path


class DatasetLayoutError(FileNotFoundError):
    """A dataset root is missing or not laid out as its loader expects.

    The message names the root, what is wrong, what was expected there and where the dataset
    comes from.
    """

    def __init__(self, dataset: str, root: PathLike, problem: str, expected: str, source: str) -> None:
        self.root = Path(root)
        super().__init__(
            f"{dataset} root {self.root}: {problem}.\nExpected there: {expected}\n"
            f"{dataset} is not downloaded automatically; get it from {source} and pass its folder as data.root=PATH."
        )


@dataclass(frozen=True)
class DatasetLayout:
    """What a dataset's root must hold and where the dataset comes from: its layout errors' text.

    Attributes:
        name, expected, source: the dataset, what its root holds, where it is downloaded from.
        markers: entries of which the root holds at least one (a trailing ``/``: a folder,
            else a file); empty: any existing folder will do.
        absent: the problem to report when no marker is there.
    """

    name: str
    expected: str
    source: str
    markers: tuple[str, ...] = ()
    absent: str = ""

    def error(self, root: PathLike, problem: str) -> DatasetLayoutError:
        return DatasetLayoutError(self.name, root, problem, self.expected, self.source)

    def existing_root(self, root: PathLike) -> Path:
        """``root`` as a Path if it is a directory holding one of :attr:`markers`, else a layout error."""
        root = Path(root).expanduser()
        if not root.is_dir():
            raise self.error(root, "the folder does not exist")
        present = [(root / m).is_dir() if m.endswith("/") else (root / m).is_file() for m in self.markers]
        if self.markers and not any(present):
            raise self.error(root, self.absent)
        return root


def _existing(path: PathLike) -> Path:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found")
    return path


def _decode_image(path: PathLike, flags: int) -> np.ndarray:
    path = _existing(path)
    data = np.fromfile(path, dtype=np.uint8)
    if data.size == 0:
        raise CorruptFileError(path, "empty file")
    image = cv2.imdecode(data, flags)
    if image is None:
        raise CorruptFileError(path, "not a decodable image (truncated or not an image file)")
    return image


def _single_channel(path: Path, image: np.ndarray, what: str) -> np.ndarray:
    """The one channel of ``image``; a colour image is accepted only when its channels agree."""
    if image.ndim == 2:
        return image
    first = image[..., 0]
    colour = image[..., :3]
    if not (colour == first[..., None]).all():
        problem = f"{what} must be a single-channel image, found {image.shape[2]} differing channels"
        raise CorruptFileError(path, problem)
    return first


def read_json(path: PathLike) -> dict | list:
    """Parsed JSON file (metadata, ClearGrasp camera files)."""
    path = _existing(path)
    try:
        with path.open("r", encoding="utf-8") as handle:
            return json.load(handle)
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise CorruptFileError(path, f"not valid JSON ({error})") from error


def read_rgb(path: PathLike) -> np.ndarray:
    """Colour image as ``(H, W, 3)`` uint8 in RGB order (grey images are expanded to 3 channels)."""
    image = _decode_image(path, cv2.IMREAD_COLOR)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def read_depth_png(path: PathLike, scale: float) -> np.ndarray:
    """uint16 depth PNG as ``(H, W)`` float32 metres, ``value / scale`` (0 stays 0 = no reading).

    Args:
        path: the PNG file.
        scale: stored units per metre (TransCG: D435 1000, L515 4000).
    """
    path = Path(path)
    image = _decode_image(path, cv2.IMREAD_UNCHANGED)
    if image.dtype != np.uint16:
        raise CorruptFileError(path, f"depth PNG must be 16-bit (uint16), found {image.dtype}")
    if image.ndim != 2:
        raise CorruptFileError(path, f"depth PNG must have one channel, found {image.shape[2]}")
    return image.astype(np.float32) / np.float32(scale)


def read_label_map(path: PathLike) -> np.ndarray:
    """Single-channel label / mask PNG as ``(H, W)`` integer array of the stored values.

    A 3- or 4-channel file is accepted when its colour channels are equal (a grey image saved
    as colour); otherwise it is refused.
    """
    path = Path(path)
    return _single_channel(path, _decode_image(path, cv2.IMREAD_UNCHANGED), "label map")


def read_mask(path: PathLike) -> np.ndarray:
    """Binary mask PNG (0/1 or 0/255) as ``(H, W)`` bool: True where the stored value is non-zero."""
    return read_label_map(path) != 0


def read_exr_depth(path: PathLike, channel: str | None = None) -> np.ndarray:
    """Depth EXR as ``(H, W)`` float32 metres (NaN / Inf are returned as stored).

    Args:
        path: the EXR file.
        channel: which channel to read. ``None`` takes the file's only channel or, for a file with
            an RGB(A) layer (ClearGrasp: R = G = B = depth), its R component; that is also the
            "first channel" STD's loaders read. A name (``"R"``, ``"G"``, ``"B"``, ``"A"``,
            ``"Y"``, ``"Z"``...) picks that channel.
    """
    path = _existing(path)
    try:
        channels = OpenEXR.File(str(path)).channels()
        planes = {name: layer.pixels for name, layer in channels.items()}
    except Exception as error:  # the openexr bindings raise RuntimeError / ValueError / OSError
        raise CorruptFileError(path, f"cannot read EXR ({error})") from error
    layered = {}
    for name, pixels in planes.items():
        if pixels.ndim == 3:
            layered.update({component: pixels[..., i] for i, component in enumerate(name[: pixels.shape[2]])})
        else:
            layered[name] = pixels
    if channel is None:
        if len(layered) == 1:
            depth = next(iter(layered.values()))
        elif "R" in layered:
            depth = layered["R"]
        else:
            raise CorruptFileError(path, f"EXR has channels {sorted(layered)}; say which one holds depth (channel=...)")
    elif channel in layered:
        depth = layered[channel]
    else:
        raise CorruptFileError(path, f"EXR has no channel {channel!r}; it has {sorted(layered)}")
    return np.ascontiguousarray(depth, dtype=np.float32)


def write_exr_depth(path: PathLike, depth: np.ndarray, *, rgb_layer: bool = False, half: bool = False) -> Path:
    """Write a ``(H, W)`` depth map in metres as a ZIP-compressed EXR.

    Args:
        path: destination file (its folder must exist).
        depth: depth map; NaN / Inf are written as they are.
        rgb_layer: write one ``RGB`` layer with R = G = B = depth (ClearGrasp's layout) instead of
            a single ``Y`` channel.
        half: store 16-bit half floats (ClearGrasp) instead of 32-bit floats.
    """
    path = Path(path)
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise UserInputError(f"write_exr_depth({path}): depth must be (H, W), got shape {depth.shape}")
    pixels = np.ascontiguousarray(depth, dtype=np.float16 if half else np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    layers = {"RGB": np.repeat(pixels[..., None], 3, axis=2)} if rgb_layer else {"Y": pixels}
    OpenEXR.File(header, layers).write(str(path))
    return path


def read_depth_any(path: PathLike, depth_scale: float = 1000.0) -> np.ndarray:
    """Depth map in metres from a ``.png`` (uint16, ``value / depth_scale``), ``.exr`` or ``.npy``.

    ``.npy`` arrays hold float metres and may be ``(H, W)``, ``(1, H, W)`` or ``(H, W, 1)``.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".png":
        return read_depth_png(path, depth_scale)
    if suffix == ".exr":
        return read_exr_depth(path)
    if suffix == ".npy":
        _existing(path)
        try:
            array = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as error:
            raise CorruptFileError(path, f"cannot read .npy ({error})") from error
        array = np.squeeze(array)
        if array.ndim != 2 or not np.issubdtype(array.dtype, np.floating):
            problem = f"depth .npy must be a float (H, W) array of metres, found {array.dtype} {array.shape}" + (
                "; convert sensor units first (e.g. depth_mm / 1000.0)"
                if np.issubdtype(array.dtype, np.integer)
                else ""
            )
            raise CorruptFileError(path, problem)
        return array.astype(np.float32)
    raise UserInputError(f"{path}: unsupported depth file type {suffix!r}; use .png (uint16), .exr or .npy")
