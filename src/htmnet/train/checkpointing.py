"""Checkpoints that survive a killed process, and a resume that ends where an uninterrupted run ends.

* :class:`AtomicCheckpointIO` (the Trainer's checkpoint plugin, see
  :func:`htmnet.app.pipeline.build_trainer`) writes every ``.ckpt`` under a temporary name and renames
  it into place (:mod:`htmnet.core.files`): a kill during the write leaves the previous
  ``last.ckpt`` loadable. It stamps each file with its format number (:data:`htmnet.models.checkpoint.FORMAT_KEY`)
  and reads checkpoints through
  :func:`htmnet.models.checkpoint.read_checkpoint`, so a truncated or foreign file is one line
  naming it rather than a traceback.
* :class:`RunCheckpoint` is Lightning's ``ModelCheckpoint`` that keeps tracking the best model
  when a run is resumed into a new run folder (Lightning forgets the best score there, and the
  resumed run then tests the best of the epochs after the restart only).
* :class:`RngStateCheckpoint` stores the torch / numpy / Python RNG states in each checkpoint and
  restores them when the resumed fit starts, so that drop-path and dropout draw what they would
  have drawn. With :class:`htmnet.data.resumable.ResumableDataLoader` (data order and position in
  the epoch) and Lightning's own state (weights, optimiser, LR schedule, loop progress), a run
  resumed from any checkpoint, mid-epoch included, repeats nothing and ends with the test metrics
  of the uninterrupted run (CPU; tested in ``tests/test_reliability.py``).
"""
from __future__ import annotations

import random
from collections.abc import Callable
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.plugins.io import TorchCheckpointIO

from htmnet.core.errors import UserInputError
from htmnet.core.files import atomic_open, check_free_space, disk_full_reported
from htmnet.models.checkpoint import CHECKPOINT_FORMAT, FORMAT_KEY, read_checkpoint


def tensor_bytes(contents: Any) -> int:
    """The bytes of the tensors in nested dicts / lists / tuples: about the size of their ``torch.save`` file."""
    if isinstance(contents, torch.Tensor):
        return contents.numel() * contents.element_size()
    if isinstance(contents, dict):
        return sum(tensor_bytes(value) for value in contents.values())
    if isinstance(contents, (list, tuple)):
        return sum(tensor_bytes(value) for value in contents)
    return 0


class _WriteErrorKeeper:
    """A file handle for ``torch.save`` that keeps the ``OSError`` of a failed write (torch replaces it)."""

    def __init__(self, handle: Any) -> None:
        self.handle = handle
        self.error: OSError | None = None

    def write(self, data: bytes) -> int:
        try:
            return self.handle.write(data)
        except OSError as error:
            self.error = error
            raise

    def flush(self) -> None:
        self.handle.flush()


class AtomicCheckpointIO(TorchCheckpointIO):
    """``torch.save`` to a temporary file renamed into place, stamped with the format number; reads
    through :func:`htmnet.models.checkpoint.read_checkpoint` (data only, never code).

    A disk without twice the checkpoint's size free is refused before the write, and a write that
    fails for want of space is one line (:class:`htmnet.core.files.DiskFullError`); the previous
    file is kept either way."""

    def save_checkpoint(self, checkpoint: dict[str, Any], path: str | Path, storage_options: Any = None) -> None:
        if storage_options is not None:
            raise TypeError(f"AtomicCheckpointIO.save_checkpoint takes no storage_options, got {storage_options!r}")
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        check_free_space(path, 2 * tensor_bytes(checkpoint))
        with disk_full_reported(path), atomic_open(path, "wb") as handle:
            writer = _WriteErrorKeeper(handle)
            try:
                torch.save({**checkpoint, FORMAT_KEY: CHECKPOINT_FORMAT}, writer)
            except RuntimeError:
                if writer.error is None:
                    raise
                raise writer.error from None  # torch's zip writer reports the OSError as "unexpected pos"

    def load_checkpoint(
        self, path: str | Path, map_location: Callable | Any = None, weights_only: bool | None = None
    ) -> dict[str, Any]:
        return read_checkpoint(path, map_location=map_location, resumable=True)


class RunCheckpoint(ModelCheckpoint):
    """``ModelCheckpoint`` whose best-model record carries over when a run resumes in a new folder,
    and which can save every N optimiser steps on top of its epoch saves.

    The records point at files of the earlier run folder; Lightning never deletes checkpoints
    outside its own ``dirpath``, so those files stay, and the resumed run tests the best of all
    epochs, before and after the restart.

    Args:
        every_n_train_steps: also save after every this many optimiser steps (None: epochs only).
            Lightning's own argument of that name excludes the epoch saves; here both happen.
        *args, **kwargs: those of ``ModelCheckpoint``.
    """

    def __init__(self, *args: Any, every_n_train_steps: int | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if every_n_train_steps is not None:
            if int(every_n_train_steps) < 1:
                raise UserInputError(
                    f"callbacks.last_checkpoint.every_n_train_steps must be >= 1 (or null), got {every_n_train_steps}"
                )
            self._every_n_train_steps = int(every_n_train_steps)  # read by ModelCheckpoint.on_train_batch_end

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, outputs: Any, batch: Any,
                           batch_idx: int) -> None:
        # No step save after an epoch's last batch: that epoch's validation has not run yet, and a
        # run resumed from such a file would skip it (and the best-model choice it makes). The
        # epoch save after the validation holds the same step.
        if batch_idx + 1 >= trainer.num_training_batches:
            return
        super().on_train_batch_end(trainer, pl_module, outputs, batch, batch_idx)

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        earlier = state_dict.get("dirpath", self.dirpath)
        best = state_dict.get("best_model_path") or ""
        if earlier == self.dirpath or (best and not Path(best).is_file()):
            super().load_state_dict(state_dict)
            return
        self.best_model_score = state_dict["best_model_score"]
        self.best_model_path = best
        self.kth_best_model_path = state_dict.get("kth_best_model_path", self.kth_best_model_path)
        self.kth_value = state_dict.get("kth_value", self.kth_value)
        self.best_k_models = state_dict.get("best_k_models", self.best_k_models)


def rng_states() -> dict[str, Any]:
    """The global RNG states of torch (CPU and every CUDA device), numpy and Python, as tensors and
    plain data (what a checkpoint read as data only may hold)."""
    numpy_state = np.random.get_state(legacy=False)
    numpy_state["state"]["key"] = torch.from_numpy(numpy_state["state"]["key"].astype(np.int64))
    states = {"torch": torch.get_rng_state(), "numpy": numpy_state, "python": random.getstate()}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        states["cuda"] = torch.cuda.get_rng_state_all()
    return states


def set_rng_states(states: dict[str, Any]) -> None:
    """Restore what :func:`rng_states` returned (or the tuple of numpy's state a checkpoint of format 0 holds)."""
    torch.set_rng_state(states["torch"])
    numpy_state = states["numpy"]
    if isinstance(numpy_state, dict):
        key = np.asarray(numpy_state["state"]["key"], dtype=np.uint32)
        numpy_state = {**numpy_state, "state": {**numpy_state["state"], "key": key}}
    np.random.set_state(numpy_state)
    random.setstate(states["python"])
    if "cuda" in states and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(states["cuda"])


class RngStateCheckpoint(L.Callback):
    """Saves the RNG states with every checkpoint; restores them as the resumed fit starts training."""

    def __init__(self) -> None:
        self._to_restore: dict[str, Any] | None = None

    def state_dict(self) -> dict[str, Any]:
        return {"rng": rng_states()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._to_restore = state_dict.get("rng")

    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        # after the sanity check and the model set-up, which draw from the RNG in the resumed process only
        if self._to_restore is not None:
            set_rng_states(self._to_restore)
            self._to_restore = None
