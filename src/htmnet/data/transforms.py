"""Sample building shared by the real-dataset loaders, and the train-time augmentations.

* :func:`make_sample` turns the maps read from disk into the common sample of
  :mod:`htmnet.data.sample`: the network's inputs go through the preprocessing inference uses
  too (:func:`htmnet.data.preprocess.prepare_frame`: each map resized to the working size on
  its own, rgb bilinear, depth and masks nearest; depth outside ``[depth_min, depth_max]`` and
  NaN / Inf set to 0; the intrinsics rescaled), the ground truth and the loss mask are resized
  and range-checked the same way, an optional train-time augmentation runs on the resized maps,
  and the maps become tensors (:func:`htmnet.data.sample.build_sample`).
* The augmentations are small composable callables ``(Frame, Generator) -> Frame``;
  :func:`transcg_augmentation` assembles the official TransCG recipe (HLS colour jitter, then
  Gaussian noise or motion blur, together with probability 0.8; vertical and horizontal flips
  with probability 0.5 each). Flips also move the principal point so that back-projection
  stays consistent. All randomness comes from the numpy ``Generator`` passed in.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Literal

import cv2
import numpy as np

from htmnet.core.camera import mirror_intrinsics
from htmnet.core.errors import UserInputError
from htmnet.data.preprocess import prepare_frame, resize_map, resize_mask, rgb_tensor, valid_depth
from htmnet.data.sample import build_sample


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
    inputs = prepare_frame(
        rgb_u8, depth, image_size, depth_min, depth_max, mask=mask, intrinsics=intrinsics, intrinsics_hw=intrinsics_hw
    )
    size = inputs.depth.shape
    depth_gt = resize_map(np.asarray(depth_gt, dtype=np.float32), size, cv2.INTER_NEAREST)
    gt_valid = valid_depth(depth_gt, depth_min, depth_max)
    region = inputs.mask if loss_mask is None else resize_mask(loss_mask, size)
    frame = Frame(
        inputs.rgb, inputs.depth, np.where(gt_valid, depth_gt, np.float32(0)), inputs.mask, region & gt_valid,
        inputs.intrinsics,
    )
    if augment is not None:
        frame = augment(frame, rng)
    return build_sample(
        rgb_tensor(frame.rgb), frame.depth, frame.depth_gt, frame.mask, frame.loss_mask, frame.intrinsics, name
    )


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

    The principal point moves with the pixels (:func:`htmnet.core.camera.mirror_intrinsics`); the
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
        return Frame(
            rgb=np.flip(frame.rgb, axis),
            depth=np.flip(frame.depth, axis),
            depth_gt=np.flip(frame.depth_gt, axis),
            mask=np.flip(frame.mask, axis),
            loss_mask=np.flip(frame.loss_mask, axis),
            intrinsics=mirror_intrinsics(frame.intrinsics, frame.rgb.shape[:2], horizontal=axis == 1),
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
