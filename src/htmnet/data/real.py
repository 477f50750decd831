"""What the real-dataset loaders (TransCG, ClearGrasp, STD, ClearPose) share.

* :class:`FrameDataset`: the base of each loader. It checks the split and the dataset root,
  lists frames once at construction (:meth:`FrameDataset.frame_stems`), reads them lazily in
  ``__getitem__`` through :func:`htmnet.data.transforms.make_sample`, and either raises on a
  missing or corrupt file (naming it) or, with ``skip_corrupt=True``, skips it with a warning.
* :class:`RealDataModule`: the DataModule of one such loader: the ``data.split`` /
  ``data.val_split`` checks, the root check at construction, the train-time augmentation on the
  train split only.

A dataset module keeps only its own layout: where a split's frames are, which files make a
frame, how its depth, masks and intrinsics are read.
"""
from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import ClassVar

import numpy as np
import torch
from torch.utils.data import Dataset

from htmnet.core.errors import ArgumentError, UserInputError
from htmnet.data.datamodule import DepthDataModule, Stage
from htmnet.data.io import CorruptFileError, DatasetLayout
from htmnet.data.transforms import Augmentation, make_sample, transcg_augmentation


def chosen_subset(what: str, values: Sequence, allowed: Sequence[str]) -> tuple[str, ...]:
    """``values`` as a tuple of strings if it is a non-empty subset of ``allowed``, else a one-line error."""
    chosen = tuple(str(value) for value in values)
    if not chosen or any(value not in allowed for value in chosen):
        raise UserInputError(f"{what} must be a non-empty subset of {tuple(allowed)}, got {chosen}")
    return chosen


class FrameDataset(Dataset):
    """Base of the real-dataset loaders: an index of frames built once, files read lazily.

    Subclasses set :attr:`layout` and :attr:`splits`, fill :attr:`frames` (one entry per frame,
    cheap to build: paths and flags, with a ``name``) in their constructor, and implement
    :meth:`load_frame`, which reads one frame's files and returns :meth:`sample_from_maps`'s result.

    A missing or corrupt file raises :class:`FileNotFoundError` / :class:`CorruptFileError`
    naming it. With ``skip_corrupt=True`` such a frame is instead skipped with a
    ``warnings.warn`` and the next frame in index order (wrapping round at the end) is tried,
    until a good one is found; frames found bad are remembered, so they are warned about once
    and passed over at once afterwards. :attr:`skipped` counts them. With DataLoader workers
    each worker process keeps its own count.

    Args:
        root: the dataset root; it must hold what :attr:`layout` names.
        split: one of :attr:`splits`.
        image_size: working size ``(H, W)``, or ``None`` for every frame at its native size.
        depth_min, depth_max: valid depth range in metres.
        augment: train-time augmentation (see :func:`transcg_augmentation`) or None. Its random
            generator is seeded from torch's RNG per call, so ``torch.manual_seed`` / Lightning's
            ``seed_everything`` and the per-worker seeds make it reproducible.
        skip_corrupt: skip frames with missing / corrupt files instead of raising.
    """

    layout: ClassVar[DatasetLayout]
    splits: ClassVar[Sequence[str]]
    split_hint: ClassVar[str] = ""
    """Said after a wrong split's error, e.g. that the dataset has no validation split."""
    frames: list

    def __init__(
        self,
        root: str | Path,
        split: str,
        image_size: Sequence[int] | None = (240, 320),
        depth_min: float = 0.0,
        depth_max: float = 10.0,
        augment: Augmentation | None = None,
        skip_corrupt: bool = False,
    ) -> None:
        super().__init__()
        self.image_size = None if image_size is None else (int(image_size[0]), int(image_size[1]))
        self.depth_min = float(depth_min)
        self.depth_max = float(depth_max)
        if not self.depth_max > self.depth_min:
            raise UserInputError(f"depth_max ({depth_max}) must be greater than depth_min ({depth_min})")
        if split not in self.splits:
            raise ArgumentError(
                f"{self.layout.name} {{split}} must be one of {tuple(self.splits)}, got {split!r}{self.split_hint}",
                "split")
        self.root = self.layout.existing_root(root)
        self.split = split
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
        return self.frames[index].name

    def frame_stems(self, folder: Path, suffix: str, what: str, where: str,
                    key: Callable[[str], object] | None = None) -> list[str]:
        """Stems of the ``*<suffix>`` files of ``folder``, sorted (by ``key``); a layout error
        ``no <what> frames in <where>`` when there are none."""
        stems = sorted((path.name.removesuffix(suffix) for path in folder.glob(f"*{suffix}")), key=key)
        if not stems:
            raise self.layout.error(self.root, f"no {what} frames in {where}")
        return stems

    def load_frame(self, index: int) -> dict:
        """Read frame ``index`` from disk and return its sample."""
        raise NotImplementedError(f"{type(self).__name__} must implement load_frame()")

    def sample_from_maps(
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


class RealDataModule(DepthDataModule):
    """Train / val / test loaders of one :class:`FrameDataset` subclass (:attr:`dataset_class`).

    Subclasses set :attr:`dataset_class`, :attr:`split_choices` (and :attr:`train_split`), take
    their own ``data.*`` keys (cameras, materials...), pass the loader settings below on as
    ``**settings`` and return their dataset's own arguments from :meth:`dataset_options`.

    Args:
        root: the dataset root, checked now against the dataset's layout.
        val_split, split: the dataset splits validated and tested on (``data.val_split``,
            ``data.split``), each one of :attr:`split_choices`.
        depth_min, depth_max: valid depth range in metres (0 - 10: the TransCG-lineage configs).
        augment: use :func:`~htmnet.data.transforms.transcg_augmentation` on the train split.
        skip_corrupt: skip frames with missing / corrupt files (see :class:`FrameDataset`).
        image_size, batch_size, num_workers, pin_memory: see
            :class:`~htmnet.data.datamodule.DepthDataModule`.
    """

    dataset_class: ClassVar[type[FrameDataset]]
    split_choices: ClassVar[Sequence[str]]
    """The splits ``data.val_split`` and ``data.split`` may name."""
    train_split: ClassVar[str] = "train"

    def __init__(
        self,
        root: str | Path,
        val_split: str,
        split: str,
        *,
        depth_min: float = 0.0,
        depth_max: float = 10.0,
        augment: bool = True,
        skip_corrupt: bool = False,
        image_size: Sequence[int] | None = (240, 320),
        batch_size: int = 8,
        num_workers: int = 4,
        pin_memory: bool = False,
    ) -> None:
        super().__init__(image_size, depth_min, depth_max, batch_size, num_workers, pin_memory)
        layout = self.dataset_class.layout
        for key, value in (("val_split", val_split), ("split", split)):
            if value not in self.split_choices:
                raise ArgumentError(
                    f"{{{key}}}: {layout.name} splits are {tuple(self.split_choices)}, got {value!r}", key)
        self.root = layout.existing_root(root)
        self.splits: dict[Stage, str] = {"train": self.train_split, "val": val_split, "test": split}
        self.augment = bool(augment)
        self.skip_corrupt = bool(skip_corrupt)

    def dataset_options(self) -> dict:
        """The dataset's own constructor arguments (cameras, materials, ...); none by default."""
        return {}

    def build_dataset(self, stage: Stage) -> FrameDataset:
        return self.dataset_class(
            self.root,
            self.splits[stage],
            image_size=self.image_size,
            depth_min=self.depth_min,
            depth_max=self.depth_max,
            augment=transcg_augmentation() if stage == "train" and self.augment else None,
            skip_corrupt=self.skip_corrupt,
            **self.dataset_options(),
        )
