"""A training loader that a killed run resumes in the middle of an epoch, batch for batch.

PyTorch's shuffling ``RandomSampler`` draws each epoch's order from the global RNG when the
epoch starts, and a plain ``DataLoader`` has no state, so Lightning restarts an interrupted
epoch from its first batch (it warns "your dataloader is not resumable"). Here:

* :class:`EpochShuffleSampler` draws epoch ``e``'s order from ``(seed, e)`` alone, so any
  process rebuilds it; Lightning hands it the epoch through ``set_epoch``.
* :class:`ResumableDataLoader` counts the batches it has handed out this epoch and implements
  ``state_dict`` / ``load_state_dict``, which Lightning stores in every checkpoint (under
  ``loops.fit_loop.state_dict.combined_loader``) and restores on ``ckpt_path=``: the resumed
  epoch continues with the next unseen batch. The workers' base seed comes from the loader's
  own generator, seeded per epoch, so creating an iterator never draws from the global RNG
  (which :class:`htmnet.train.checkpointing.RngStateCheckpoint` restores for dropout and drop-path).
"""
from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Sampler

from htmnet.core.errors import UserInputError


class EpochShuffleSampler(Sampler[int]):
    """A random order of ``range(num_samples)`` per epoch, drawn from ``np.random.default_rng([seed, epoch])``.

    Args:
        num_samples: length of the dataset.
        seed: base seed of the orders.
    """

    def __init__(self, num_samples: int, seed: int = 0) -> None:
        self.num_samples = int(num_samples)
        self.seed = int(seed)
        self.epoch = 0
        self.start = 0  # samples of this epoch to skip in the next iteration (a resumed epoch)

    def order(self, epoch: int) -> np.ndarray:
        """The sample indices of ``epoch``, in the order they are served."""
        return np.random.default_rng([self.seed, int(epoch)]).permutation(self.num_samples)

    def set_epoch(self, epoch: int) -> None:
        if int(epoch) != self.epoch:
            self.start = 0
        self.epoch = int(epoch)

    def resume(self, epoch: int, start: int) -> None:
        """Serve epoch ``epoch`` from its ``start``-th sample on, in the next iteration only."""
        self.epoch, self.start = int(epoch), int(start)

    def __iter__(self) -> Iterator[int]:
        start, self.start = self.start, 0
        return iter(self.order(self.epoch)[start:].tolist())

    def __len__(self) -> int:
        return self.num_samples


class ResumableDataLoader(DataLoader):
    """A ``DataLoader`` over an :class:`EpochShuffleSampler` whose position in the epoch is checkpointed.

    Takes the ``DataLoader`` arguments (``sampler`` must be an :class:`EpochShuffleSampler`;
    ``drop_last`` must be false, so that a position is a whole number of batches).
    """

    def __init__(self, dataset: Any, sampler: Sampler, **kwargs: Any) -> None:
        if kwargs.get("drop_last"):
            raise UserInputError("ResumableDataLoader: drop_last=True would make a resumed position ambiguous")
        kwargs.setdefault("generator", torch.Generator())
        super().__init__(dataset, sampler=sampler, **kwargs)
        self.batches_served = 0

    @property
    def _epoch_sampler(self) -> EpochShuffleSampler | None:
        # Lightning wraps the sampler (DistributedSamplerWrapper) under DDP: then no position is restored
        return self.sampler if isinstance(self.sampler, EpochShuffleSampler) else None

    def __iter__(self) -> Iterator[Any]:
        sampler = self._epoch_sampler
        if sampler is not None:
            self.generator.manual_seed(int(np.random.SeedSequence([sampler.seed, sampler.epoch]).generate_state(1)[0]))
            self.batches_served = sampler.start // self.batch_size
        else:
            self.batches_served = 0
        for batch in super().__iter__():
            self.batches_served += 1
            yield batch

    def state_dict(self) -> dict[str, int]:
        sampler = self._epoch_sampler
        return {"epoch": sampler.epoch if sampler is not None else -1, "batches_served": self.batches_served}

    def load_state_dict(self, state_dict: dict[str, int]) -> None:
        sampler = self._epoch_sampler
        if sampler is not None and state_dict.get("epoch", -1) >= 0:
            sampler.resume(state_dict["epoch"], state_dict["batches_served"] * self.batch_size)
