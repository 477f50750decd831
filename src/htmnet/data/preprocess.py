"""A frame at its native size -> the network's input: the one preprocessing of training and inference.

:func:`prepare_frame` is what every training sample (:func:`htmnet.data.transforms.make_sample`)
and every frame given to a trained model (:meth:`htmnet.infer.completer.DepthCompleter.network_inputs`)
goes through, so that the network sees at inference what it saw in training:

* the working size follows the aspect rule of :func:`working_size` (``stretch`` to
  ``image_size``, ``keep`` by the short side, or the frame's own size when ``image_size`` is
  ``None``);
* each map is resized to it on its own: RGB bilinearly, depth and masks by nearest neighbour
  (a map stored at another resolution than the RGB reaches the same working size);
* depth that is NaN, Inf, <= 0 or outside ``[depth_min, depth_max]`` becomes 0, "no reading"
  (:func:`valid_depth`); at inference a reading outside the range is passed through to the
  output as it is (:func:`out_of_range_readings`), the network never judged it;
* the camera matrix is rescaled to the working size (:func:`htmnet.core.camera.scale_intrinsics`).

:func:`rgb_tensor` and :func:`map_tensor` turn the prepared maps into the tensors of
:mod:`htmnet.data.sample` (``(3, h, w)`` float RGB in [0, 1], ``(1, h, w)`` planes).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from htmnet.core.camera import scale_intrinsics

ASPECTS = ("stretch", "keep")
INPUT_MULTIPLE = 16
"""Side lengths of a kept-aspect working size are multiples of this (HTMNet's largest stride)."""


def working_size(frame_hw: Sequence[int], image_size: Sequence[int] | None, aspect: str = "stretch") -> tuple[int, int]:
    """The ``(h, w)`` a ``frame_hw`` frame runs at, for a network trained at ``image_size``.

    ``None``: the frame's own size. ``stretch``: ``image_size`` itself. ``keep``: scaled by
    ``min(image_size) / min(frame_hw)``, each side rounded to the nearest multiple of
    :data:`INPUT_MULTIPLE` (at least one).
    """
    if image_size is None:
        return int(frame_hw[0]), int(frame_hw[1])
    if aspect == "stretch":
        return int(image_size[0]), int(image_size[1])
    scale = min(image_size) / min(frame_hw)
    return tuple(max(INPUT_MULTIPLE, INPUT_MULTIPLE * round(side * scale / INPUT_MULTIPLE)) for side in frame_hw)


def valid_depth(depth: np.ndarray, depth_min: float, depth_max: float) -> np.ndarray:
    """Pixels whose depth is positive, finite and inside ``[depth_min, depth_max]``.

    NaN fails every comparison and +Inf the finiteness test, so neither is ever valid (also for
    ``depth_max = inf``). Works on numpy arrays and torch tensors alike. With ``depth_min > 0`` and a
    finite ``depth_max`` (every trained model's range) the two range comparisons say it all, half
    the passes over a full-resolution frame.
    """
    if depth_min > 0 and depth_max < math.inf:
        return (depth >= depth_min) & (depth <= depth_max)
    return (depth > 0) & (depth < math.inf) & (depth >= depth_min) & (depth <= depth_max)


def out_of_range_readings(depth: np.ndarray, depth_min: float, depth_max: float) -> np.ndarray:
    """Sensor readings (finite, > 0) outside ``[depth_min, depth_max]``: the network sees them as
    holes, and the completed depth returns them as they are. Numpy arrays or torch tensors."""
    return (depth > 0) & (depth < math.inf) & ~valid_depth(depth, depth_min, depth_max)


def zero_outside_range(depth: np.ndarray, depth_min: float, depth_max: float) -> np.ndarray:
    """``depth`` with every pixel outside :func:`valid_depth` set to 0 (float32)."""
    return np.where(valid_depth(depth, depth_min, depth_max), depth, np.float32(0))


def resize_map(array: np.ndarray, size_hw: Sequence[int], interpolation: int) -> np.ndarray:
    """``array`` ((H, W) or (H, W, C); bool, uint8 or float) resized to ``size_hw`` with OpenCV."""
    if array.shape[:2] == tuple(size_hw):
        return array
    if array.dtype == np.bool_:
        resized = cv2.resize(array.view(np.uint8), (size_hw[1], size_hw[0]), interpolation=interpolation)
        return resized.view(np.bool_)
    return cv2.resize(array, (size_hw[1], size_hw[0]), interpolation=interpolation)


def resize_mask(mask: np.ndarray, size_hw: Sequence[int]) -> np.ndarray:
    """A mask (bool or 0/1) as bool, resized to ``size_hw`` by nearest neighbour."""
    return resize_map(np.asarray(mask).astype(bool, copy=False), size_hw, cv2.INTER_NEAREST)


@dataclass(frozen=True)
class NetworkInput:
    """One frame prepared for the network, at its working size ``(h, w)``.

    Attributes:
        rgb: ``(h, w, 3)`` uint8 RGB.
        depth: ``(h, w)`` float32 metres, 0 = no usable reading.
        mask: ``(h, w)`` bool object pixels, or ``None``.
        intrinsics: ``(3, 3)`` float64 camera matrix for ``(h, w)``, or ``None``.
    """

    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray | None
    intrinsics: np.ndarray | None


def prepare_frame(
    rgb_u8: np.ndarray,
    depth: np.ndarray,
    image_size: Sequence[int] | None,
    depth_min: float,
    depth_max: float,
    *,
    aspect: str = "stretch",
    mask: np.ndarray | None = None,
    intrinsics: np.ndarray | None = None,
    intrinsics_hw: Sequence[int] | None = None,
) -> NetworkInput:
    """Resize, range-clip and rescale one frame for the network (see the module docstring).

    Args:
        rgb_u8: ``(H, W, 3)`` uint8 RGB; its size decides the working size.
        depth: ``(H', W')`` depth in metres, any size (NaN / Inf allowed: they become 0).
        image_size: the network's ``(h, w)``, or ``None`` for the frame's own size.
        depth_min, depth_max: the valid depth range, metres.
        aspect: ``"stretch"`` or ``"keep"`` (:func:`working_size`).
        mask: optional object mask (bool or 0/1), any 2-D size.
        intrinsics: optional camera matrix at ``intrinsics_hw`` (default: the RGB's size).
        intrinsics_hw: the ``(H, W)`` the intrinsics belong to.
    """
    native_hw = rgb_u8.shape[:2]
    size = working_size(native_hw, image_size, aspect)
    rgb = resize_map(rgb_u8, size, cv2.INTER_LINEAR)
    depth = resize_map(np.asarray(depth, dtype=np.float32), size, cv2.INTER_NEAREST)
    matrix = None
    if intrinsics is not None:
        matrix = scale_intrinsics(intrinsics, native_hw if intrinsics_hw is None else intrinsics_hw, size)
    return NetworkInput(
        rgb=rgb,
        depth=zero_outside_range(depth, depth_min, depth_max),
        mask=None if mask is None else resize_mask(mask, size),
        intrinsics=matrix,
    )


def rgb_tensor(rgb_u8: np.ndarray) -> torch.Tensor:
    """``(h, w, 3)`` uint8 RGB -> ``(3, h, w)`` float32 in [0, 1] (RGB / 255, no normalisation)."""
    return torch.from_numpy(np.ascontiguousarray(rgb_u8.transpose(2, 0, 1))).float().div_(255.0)


def map_tensor(array: np.ndarray) -> torch.Tensor:
    """``(h, w)`` map -> ``(1, h, w)`` tensor of the same dtype."""
    return torch.from_numpy(np.ascontiguousarray(array)[None])


def network_batch(inputs: Sequence[NetworkInput]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """Prepared frames of one working size -> ``(rgb (B,3,h,w), depth (B,1,h,w), mask (B,1,h,w) | None)``."""
    rgb = torch.stack([rgb_tensor(frame.rgb) for frame in inputs])
    depth = torch.stack([map_tensor(frame.depth) for frame in inputs])
    if any(frame.mask is None for frame in inputs):
        return rgb, depth, None
    return rgb, depth, torch.stack([map_tensor(frame.mask) for frame in inputs])
