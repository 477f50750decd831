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

The position is stored with what it depends on (the dataset's length, the batch size, the
order's seed); a resume whose settings differ would serve other samples than the interrupted
run, and is refused naming the setting. Under DDP Lightning wraps the sampler, and the position
cannot be restored: the resumed epoch then starts from its first batch, with a warning saying so.
"""
from __future__ import annotations

import warnings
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


POSITION_SETTINGS = {"num_samples": "the training set's length (data.num_train, or the dataset's files)",
                     "batch_size": "data.batch_size", "seed": "seed"}
"""What a stored position depends on, and the setting of each."""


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

    def _position_settings(self, sampler: EpochShuffleSampler) -> dict[str, int]:
        return {"num_samples": sampler.num_samples, "batch_size": int(self.batch_size), "seed": sampler.seed}

    def state_dict(self) -> dict[str, int]:
        sampler = self._epoch_sampler
        if sampler is None:
            return {"epoch": -1, "batches_served": self.batches_served}
        return {"epoch": sampler.epoch, "batches_served": self.batches_served, **self._position_settings(sampler)}

    def load_state_dict(self, state_dict: dict[str, int]) -> None:
        """Continue at a stored position (checkpoints of before the settings were stored: unchecked).

        Raises:
            UserInputError: the position was stored with another dataset length, batch size or seed.
        """
        if state_dict.get("epoch", -1) < 0:
            return
        sampler = self._epoch_sampler
        if sampler is None:
            warnings.warn(
                f"the checkpoint's place in the training data (epoch {state_dict['epoch']}, batch "
                f"{state_dict['batches_served']}) is not restored: under DDP the sampler is Lightning's, so the "
                "resumed epoch starts again from its first batch", stacklevel=2)
            return
        for key, now in self._position_settings(sampler).items():
            if key in state_dict and state_dict[key] != now:
                raise UserInputError(
                    f"the checkpoint's place in the training data was stored with {key}={state_dict[key]}, this run "
                    f"has {now}: resuming would serve other samples than the interrupted run; resume with "
                    f"{POSITION_SETTINGS[key]} as it was, or train a new run"
                )
        sampler.resume(state_dict["epoch"], state_dict["batches_served"] * self.batch_size)
