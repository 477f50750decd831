"""Sample building shared by the real-dataset loaders.

* :func:`make_sample` turns the maps read from disk into the common sample of
  :mod:`htmnet.data.sample`: each map is resized to the working size on its own (rgb bilinear,
  depth / ground truth / masks nearest), the intrinsics are rescaled (:func:`scale_intrinsics`),
  depth outside ``[depth_min, depth_max]`` and NaN / Inf become 0, an optional train-time
  augmentation runs on the resized maps, and the maps become tensors.
* The augmentations are small composable callables ``(Frame, Generator) -> Frame``;
  :func:`transcg_augmentation` assembles the official TransCG recipe (HLS colour jitter, then
  Gaussian noise or motion blur, together with probability 0.8; vertical and horizontal flips
  with probability 0.5 each). Flips also move the principal point so that back-projection
  stays consistent. All randomness comes from the numpy ``Generator`` passed in.
* :class:`FrameDataset` is the base of the loaders: frames are indexed once at construction,
  read lazily in ``__getitem__``, and a missing or corrupt file either raises (naming it) or,
  with ``skip_corrupt=True``, is skipped with a warning.
"""
from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable, Sequence
from typing import Literal

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from htmnet.data.io import CorruptFileError
from htmnet.core.errors import UserInputError

HW = tuple[int, int]


@dataclasses.dataclass(frozen=True)
class Frame:
    """One frame's maps at the working size, before tensor conversion.

    Attributes:
        rgb: ``(H, W, 3)`` uint8 RGB.
        depth: ``(H, W)`` float32 raw depth in metres, 0 = no reading.
        depth_gt: ``(H, W)`` float32 ground truth in metres, 0 = invalid.
        mask: ``(H, W)`` bool object pixels.
        loss_mask: ``(H, W)`` bool pixels trained with full weight.
        intrinsics: ``(3, 3)`` float64 camera matrix for this ``(H, W)``.
    """

    rgb: np.ndarray
    depth: np.ndarray
    depth_gt: np.ndarray
    mask: np.ndarray
    loss_mask: np.ndarray
    intrinsics: np.ndarray


Augmentation = Callable[[Frame, np.random.Generator], Frame]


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


def valid_depth(depth: np.ndarray, depth_min: float, depth_max: float) -> np.ndarray:
    """Pixels whose depth is positive and inside ``[depth_min, depth_max]``.

    NaN fails every comparison and +Inf the upper bound, so neither is ever valid.
    """
    return (depth > 0) & (depth >= depth_min) & (depth <= depth_max)


def _resize(array: np.ndarray, size_hw: HW, interpolation: int) -> np.ndarray:
    if array.shape[:2] == tuple(size_hw):
        return array
    if array.dtype == np.bool_:
        resized = cv2.resize(array.view(np.uint8), (size_hw[1], size_hw[0]), interpolation=interpolation)
        return resized.view(np.bool_)
    return cv2.resize(array, (size_hw[1], size_hw[0]), interpolation=interpolation)


def _check_map(name: str, key: str, array: np.ndarray, ndim: int) -> None:
    if array.ndim != ndim:
        raise UserInputError(f"frame {name!r}: {key} must have {ndim} dimensions, got shape {array.shape}")


def make_sample(
    rgb_u8: np.ndarray,
    depth: np.ndarray,
    depth_gt: np.ndarray,
    mask: np.ndarray,
    intrinsics: np.ndarray,
    image_size: Sequence[int],
    depth_min: float,
    depth_max: float,
    loss_mask: np.ndarray | None = None,
    name: str = "",
    *,
    intrinsics_hw: Sequence[int] | None = None,
    augment: Augmentation | None = None,
    rng: np.random.Generator | None = None,
) -> dict:
    """Build the common sample (see :mod:`htmnet.data.sample`) from maps as read from disk.

    Args:
        rgb_u8: ``(H0, W0, 3)`` uint8 RGB.
        depth, depth_gt: raw and ground-truth depth in metres, any 2-D size each.
        mask: object pixels (bool or 0/1), any 2-D size.
        intrinsics: camera matrix at ``intrinsics_hw`` (default: the rgb's size).
        image_size: working size ``(H, W)``; ``None`` keeps the RGB image's native size (the
            other maps are resized to it), as the real-frame evaluation reads frames.
        depth_min, depth_max: valid depth range in metres.
        loss_mask: pixels the loss may use before the valid-ground-truth test, any 2-D size
            (default: ``mask``); the sample's ``loss_mask`` is this AND valid ground truth.
        name: frame identifier, kept in the sample and used in error messages.
        intrinsics_hw: size ``(H, W)`` the intrinsics belong to.
        augment: train-time augmentation run on the resized maps (needs ``rng``).
        rng: random generator for ``augment``.
    """
    _check_map(name, "rgb", rgb_u8, 3)
    if rgb_u8.shape[2] != 3 or rgb_u8.dtype != np.uint8:
        raise UserInputError(f"frame {name!r}: rgb must be (H, W, 3) uint8, got {rgb_u8.dtype} {rgb_u8.shape}")
    for key, array in (("depth", depth), ("depth_gt", depth_gt), ("mask", mask)):
        _check_map(name, key, array, 2)
    if augment is not None and rng is None:
        raise UserInputError(f"frame {name!r}: an augmentation needs a numpy Generator (rng=...)")
    size = rgb_u8.shape[:2] if image_size is None else (int(image_size[0]), int(image_size[1]))
    from_hw = tuple(intrinsics_hw) if intrinsics_hw is not None else rgb_u8.shape[:2]

    rgb = _resize(rgb_u8, size, cv2.INTER_LINEAR)
    depth = _resize(np.asarray(depth, dtype=np.float32), size, cv2.INTER_NEAREST)
    depth_gt = _resize(np.asarray(depth_gt, dtype=np.float32), size, cv2.INTER_NEAREST)
    mask = _resize(np.asarray(mask).astype(bool, copy=False), size, cv2.INTER_NEAREST)
    region = mask
    if loss_mask is not None:
        region = _resize(np.asarray(loss_mask).astype(bool, copy=False), size, cv2.INTER_NEAREST)

    depth = np.where(valid_depth(depth, depth_min, depth_max), depth, np.float32(0))
    gt_valid = valid_depth(depth_gt, depth_min, depth_max)
    depth_gt = np.where(gt_valid, depth_gt, np.float32(0))
    frame = Frame(rgb, depth, depth_gt, mask, region & gt_valid, scale_intrinsics(intrinsics, from_hw, size))
    if augment is not None:
        frame = augment(frame, rng)

    def plane(array: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(array)[None])

    return {
        "rgb": torch.from_numpy(np.ascontiguousarray(frame.rgb.transpose(2, 0, 1))).float().div_(255.0),
        "depth": plane(frame.depth.astype(np.float32, copy=False)),
        "depth_gt": plane(frame.depth_gt.astype(np.float32, copy=False)),
        "mask": plane(frame.mask),
        "loss_mask": plane(frame.loss_mask),
        "intrinsics": torch.from_numpy(frame.intrinsics.astype(np.float32)),
        "name": name,
    }


class Compose:
    """Run augmentations one after another."""

    def __init__(self, transforms: Sequence[Augmentation]) -> None:
        self.transforms = list(transforms)

    def __call__(self, frame: Frame, rng: np.random.Generator) -> Frame:
        for transform in self.transforms:
            frame = transform(frame, rng)
        return frame

    def __repr__(self) -> str:
        return f"Compose({self.transforms!r})"


class RandomApply:
    """Run ``transform`` with probability ``p``."""

    def __init__(self, transform: Augmentation, p: float) -> None:
        self.transform = transform
        self.p = float(p)

    def __call__(self, frame: Frame, rng: np.random.Generator) -> Frame:
        return self.transform(frame, rng) if rng.random() < self.p else frame

    def __repr__(self) -> str:
        return f"RandomApply({self.transform!r}, p={self.p})"


class HLSColourJitter:
    """Shift hue, lightness and saturation by one uniform random amount each (rgb only).

    Hue moves by up to ``±hue * 90`` of OpenCV's 180 hue steps (wrapping), lightness and
    saturation by up to ``±lightness * 128`` / ``±saturation * 128`` of 255 (clipped): the
    TransCG / implicit-depth defaults are 0.1, 0.2, 0.2, i.e. ±9, ±25.6, ±25.6.
    """

    def __init__(self, hue: float = 0.1, lightness: float = 0.2, saturation: float = 0.2) -> None:
        self.hue, self.lightness, self.saturation = float(hue), float(lightness), float(saturation)

    def __call__(self, frame: Frame, rng: np.random.Generator) -> Frame:
        u = rng.random(3) - 0.5
        shift = np.array([u[0] * self.hue * 180, u[1] * self.lightness * 256, u[2] * self.saturation * 256], np.float32)
        hls = cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2HLS).astype(np.float32) + shift
        hls[..., 0] %= 180
        np.clip(hls[..., 1:], 0, 255, out=hls[..., 1:])
        rgb = cv2.cvtColor(hls.astype(np.uint8), cv2.COLOR_HLS2RGB)
        return dataclasses.replace(frame, rgb=rgb)

    def __repr__(self) -> str:
        return f"HLSColourJitter(hue={self.hue}, lightness={self.lightness}, saturation={self.saturation})"


class GaussianNoiseOrMotionBlur:
    """Either additive Gaussian noise (probability ``noise_p``) or a line motion blur (rgb only).

    Noise: one grey noise field for all channels with standard deviation
    ``U(0,1) * U(0, max_noise) * 256``. Blur: a horizontal or vertical box line of a length drawn
    from ``blur_sizes``. Both as in TransCG's ``add_noise``.
    """

    def __init__(
        self, noise_p: float = 0.9, max_noise: float = 0.1, blur_sizes: Sequence[int] = (3, 5, 7, 9, 11, 15)
    ) -> None:
        self.noise_p = float(noise_p)
        self.max_noise = float(max_noise)
        self.blur_sizes = tuple(int(size) for size in blur_sizes)

    def __call__(self, frame: Frame, rng: np.random.Generator) -> Frame:
        rgb = frame.rgb
        if rng.random() < self.noise_p:
            sigma = rng.random() * rng.uniform(0.0, self.max_noise) * 256
            noise = (sigma * rng.standard_normal(rgb.shape[:2])).astype(np.float32)
            noisy = np.clip(rgb.astype(np.float32) + noise[..., None], 0, 255)
            return dataclasses.replace(frame, rgb=noisy.astype(np.uint8))
        size = self.blur_sizes[rng.integers(len(self.blur_sizes))]
        kernel = np.zeros((size, size), np.float32)
        if rng.random() < 0.5:
            kernel[size // 2, :] = 1.0 / size
        else:
            kernel[:, size // 2] = 1.0 / size
        return dataclasses.replace(frame, rgb=cv2.filter2D(rgb, -1, kernel))

    def __repr__(self) -> str:
        return (
            f"GaussianNoiseOrMotionBlur(noise_p={self.noise_p}, max_noise={self.max_noise}, "
            f"blur_sizes={self.blur_sizes})"
        )


class RandomFlip:
    """Mirror every map horizontally or vertically with probability ``p``.

    The principal point moves with the pixels: a horizontal flip sends column ``u`` to
    ``W - 1 - u`` and so ``cx`` to ``W - 1 - cx`` (vertical: ``cy`` to ``H - 1 - cy``); the
    back-projected point cloud is then the mirror image of the original one.
    """

    def __init__(self, direction: Literal["horizontal", "vertical"], p: float = 0.5) -> None:
        if direction not in ("horizontal", "vertical"):
            raise UserInputError(f"RandomFlip direction must be 'horizontal' or 'vertical', got {direction!r}")
        self.direction = direction
        self.p = float(p)

    def __call__(self, frame: Frame, rng: np.random.Generator) -> Frame:
        if rng.random() >= self.p:
            return frame
        axis = 1 if self.direction == "horizontal" else 0
        intrinsics = frame.intrinsics.copy()
        row = 0 if axis == 1 else 1
        intrinsics[row, 2] = frame.rgb.shape[axis] - 1 - intrinsics[row, 2]
        return Frame(
            rgb=np.flip(frame.rgb, axis),
            depth=np.flip(frame.depth, axis),
            depth_gt=np.flip(frame.depth_gt, axis),
            mask=np.flip(frame.mask, axis),
            loss_mask=np.flip(frame.loss_mask, axis),
            intrinsics=intrinsics,
        )

    def __repr__(self) -> str:
        return f"RandomFlip({self.direction!r}, p={self.p})"


def transcg_augmentation(rgb_p: float = 0.8, flip_p: float = 0.5) -> Compose:
    """The official TransCG train-time augmentation.

    With probability ``rgb_p``: HLS colour jitter followed by Gaussian noise (90 %) or motion
    blur (10 %); then a vertical and a horizontal flip with probability ``flip_p`` each.
    """
    return Compose(
        [
            RandomApply(Compose([HLSColourJitter(), GaussianNoiseOrMotionBlur()]), p=rgb_p),
            RandomFlip("vertical", p=flip_p),
            RandomFlip("horizontal", p=flip_p),
        ]
    )


class FrameDataset(Dataset):
    """Base of the real-dataset loaders: an index of frames built once, files read lazily.

    Subclasses fill :attr:`frames` (one entry per frame, cheap to build: paths and flags) in
    their constructor, and implement :meth:`load_frame`, which reads one frame's files and
    returns :meth:`build_sample`'s result.

    A missing or corrupt file raises :class:`FileNotFoundError` / :class:`CorruptFileError`
    naming it. With ``skip_corrupt=True`` such a frame is instead skipped with a
    ``warnings.warn`` and the next frame in index order (wrapping round at the end) is tried,
    until a good one is found; frames found bad are remembered, so they are warned about once
    and passed over at once afterwards. :attr:`skipped` counts them. With DataLoader workers
    each worker process keeps its own count.

    Args:
        image_size: working size ``(H, W)``, or ``None`` for every frame at its native size.
        depth_min, depth_max: valid depth range in metres.
        augment: train-time augmentation (see :func:`transcg_augmentation`) or None. Its random
            generator is seeded from torch's RNG per call, so ``torch.manual_seed`` / Lightning's
            ``seed_everything`` and the per-worker seeds make it reproducible.
        skip_corrupt: skip frames with missing / corrupt files instead of raising.
    """

    frames: list

    def __init__(
        self,
        image_size: Sequence[int] = (240, 320),
        depth_min: float = 0.3,
        depth_max: float = 1.5,
        augment: Augmentation | None = None,
        skip_corrupt: bool = False,
    ) -> None:
        super().__init__()
        self.image_size = None if image_size is None else (int(image_size[0]), int(image_size[1]))
        self.depth_min = float(depth_min)
        self.depth_max = float(depth_max)
        if not self.depth_max > self.depth_min:
            raise UserInputError(f"depth_max ({depth_max}) must be greater than depth_min ({depth_min})")
        self.augment = augment
        self.skip_corrupt = bool(skip_corrupt)
        self.bad_frames: set[int] = set()
        self.frames = []

    @property
    def skipped(self) -> int:
        """How many frames were skipped for a missing or corrupt file (in this process)."""
        return len(self.bad_frames)

    def __len__(self) -> int:
        return len(self.frames)

    def frame_name(self, index: int) -> str:
        """Identifier of frame ``index`` (used in warnings and as the sample's ``name``)."""
        raise NotImplementedError(f"{type(self).__name__} must implement frame_name()")

    def load_frame(self, index: int) -> dict:
        """Read frame ``index`` from disk and return its sample."""
        raise NotImplementedError(f"{type(self).__name__} must implement load_frame()")

    def build_sample(
        self,
        index: int,
        rgb_u8: np.ndarray,
        depth: np.ndarray,
        depth_gt: np.ndarray,
        mask: np.ndarray,
        intrinsics: np.ndarray,
        intrinsics_hw: Sequence[int],
        loss_mask: np.ndarray | None = None,
    ) -> dict:
        """:func:`make_sample` with this dataset's size, depth range and augmentation."""
        rng = None
        if self.augment is not None:
            rng = np.random.default_rng(int(torch.randint(0, 2**62, ()).item()))
        return make_sample(
            rgb_u8, depth, depth_gt, mask, intrinsics, self.image_size, self.depth_min, self.depth_max,
            loss_mask=loss_mask, name=self.frame_name(index), intrinsics_hw=intrinsics_hw,
            augment=self.augment, rng=rng,
        )

    def __getitem__(self, index: int) -> dict:
        count = len(self)
        if not 0 <= index < count:
            raise IndexError(f"{type(self).__name__}: index {index} out of range for {count} frames")
        if not self.skip_corrupt:
            return self.load_frame(index)
        for offset in range(count):
            candidate = (index + offset) % count
            if candidate in self.bad_frames:
                continue
            try:
                return self.load_frame(candidate)
            except (FileNotFoundError, CorruptFileError) as error:
                self.bad_frames.add(candidate)
                message = f"{type(self).__name__}: skipping frame {self.frame_name(candidate)}: {error}"
                warnings.warn(message, stacklevel=2)
        raise RuntimeError(f"{type(self).__name__}: all {count} frames have missing or corrupt files")
