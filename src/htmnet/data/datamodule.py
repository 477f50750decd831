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

from htmnet.data.resumable import EpochShuffleSampler, ResumableDataLoader

Stage = Literal["train", "val", "test"]


class DepthDataModule(L.LightningDataModule):
    """Loaders for the train / val / test splits of one depth-completion dataset.

    Args:
        image_size: working size ``(H, W)``; every map of a sample is resized to it.
        depth_min, depth_max: valid depth range in metres; readings outside become 0.
        batch_size: samples per batch.
        num_workers: loader worker processes (0 loads in the main process).
        pin_memory: pin host memory for faster copies to a GPU.
    """

    def __init__(
        self,
        image_size: tuple[int, int] = (240, 320),
        depth_min: float = 0.3,
        depth_max: float = 1.5,
        batch_size: int = 8,
        num_workers: int = 2,
        pin_memory: bool = False,
    ) -> None:
        super().__init__()
        self.image_size = (int(image_size[0]), int(image_size[1]))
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
