"""The Lightning DataModule every dataset of htmnet builds on.

A dataset module subclasses :class:`DepthDataModule` and implements
:meth:`DepthDataModule.build_dataset`; the base class owns the loaders. Every dataset yields
the common sample of :mod:`htmnet.data.sample`.
"""
from __future__ import annotations

from typing import Literal

import lightning as L
import torch
from torch.utils.data import DataLoader, Dataset

from htmnet.core.errors import ArgumentError
from htmnet.data.resumable import EpochShuffleSampler, ResumableDataLoader

Stage = Literal["train", "val", "test"]


MIN_IMAGE_SIDE = 16
"""The smallest working size side: the encoder's deepest stage has stride 16."""


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _check_settings(image_size: object, depth_min: object, depth_max: object, batch_size: object,
                    num_workers: object) -> None:
    """One-line errors naming the argument (the entry layer names its ``data.*`` key) for the loader
    settings every dataset shares."""
    size = list(image_size) if isinstance(image_size, (list, tuple)) or hasattr(image_size, "__len__") else None
    if image_size is not None and (isinstance(image_size, str) or size is None or len(size) != 2 or not all(
            _is_int(side) and side >= MIN_IMAGE_SIDE for side in size)):
        raise ArgumentError(
            f"{{image_size}} must be [H, W], two integers >= {MIN_IMAGE_SIDE} (pixels), or null (each frame's "
            f"native size), got {image_size!r}", "image_size")
    if not _is_int(batch_size) or batch_size < 1:
        raise ArgumentError(f"{{batch_size}} must be an integer >= 1, got {batch_size!r}", "batch_size")
    if not _is_int(num_workers) or num_workers < 0:
        raise ArgumentError(
            f"{{num_workers}} must be an integer >= 0 (0 loads in the main process), got {num_workers!r}", "num_workers"
        )
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (depth_min, depth_max)) or not (
            0 <= depth_min < depth_max):
        raise ArgumentError(f"{{depth_min}} and {{depth_max}} must be metres with 0 <= min < max, "
                            f"got {depth_min!r} and {depth_max!r}", "depth_min", "depth_max")


class DepthDataModule(L.LightningDataModule):
    """Loaders for the train / val / test splits of one depth-completion dataset.

    Args:
        image_size: working size ``(H, W)``; every map of a sample is resized to it. ``None``
            (file datasets only) keeps each frame at its native size, for ``eval.py native=true``.
        depth_min, depth_max: valid depth range in metres; readings outside become 0.
        batch_size: samples per batch.
        num_workers: loader worker processes (0 loads in the main process).
        pin_memory: pin host memory for faster copies to a GPU.
    """

    def __init__(
        self,
        image_size: tuple[int, int] | None,
        depth_min: float,
        depth_max: float,
        batch_size: int,
        num_workers: int,
        pin_memory: bool,
    ) -> None:
        super().__init__()
        _check_settings(image_size, depth_min, depth_max, batch_size, num_workers)
        self.image_size = None if image_size is None else (int(image_size[0]), int(image_size[1]))
        self.depth_min = float(depth_min)
        self.depth_max = float(depth_max)
        self.batch_size = int(batch_size)
        self.num_workers = int(num_workers)
        self.pin_memory = bool(pin_memory)
        self._datasets: dict[str, Dataset] = {}

    def build_dataset(self, stage: Stage) -> Dataset:
        """Return the dataset of one split; subclasses implement it."""
        raise NotImplementedError(f"{type(self).__name__} must implement build_dataset()")

    def dataset(self, stage: Stage) -> Dataset:
        """The dataset of ``stage``, built once and cached."""
        if stage not in self._datasets:
            self._datasets[stage] = self.build_dataset(stage)
        return self._datasets[stage]

    def setup(self, stage: str | None = None) -> None:
        wanted = {"fit": ("train", "val"), "validate": ("val",), "test": ("test",), "predict": ("test",)}
        for split in wanted.get(stage, ("train", "val", "test")):
            self.dataset(split)

    def _loader_options(self) -> dict:
        return {"batch_size": self.batch_size, "num_workers": self.num_workers, "pin_memory": self.pin_memory,
                "persistent_workers": self.num_workers > 0, "drop_last": False}

    def train_dataloader(self) -> ResumableDataLoader:
        """Shuffled per epoch from the run's seed (``torch.initial_seed()``, set by ``seed=``), and
        resumable mid-epoch from a checkpoint (see :mod:`htmnet.data.resumable`)."""
        dataset = self.dataset("train")
        sampler = EpochShuffleSampler(len(dataset), seed=torch.initial_seed())
        return ResumableDataLoader(dataset, sampler=sampler, **self._loader_options())

    def val_dataloader(self) -> DataLoader:
        return DataLoader(self.dataset("val"), shuffle=False, **self._loader_options())

    def test_dataloader(self) -> DataLoader:
        return DataLoader(self.dataset("test"), shuffle=False, **self._loader_options())
