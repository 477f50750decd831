"""The Hydra callback that locks a run's or a sweep's folder before Hydra writes into it.

Configured in ``conf/train.yaml`` and ``conf/eval.yaml`` (``hydra.callbacks.folder_lock``). A run
locks ``hydra.run.dir`` as it starts, before Hydra saves ``.hydra/`` or opens the log there; a
sweep locks ``hydra.sweep.dir`` (the ``sweep.resume`` folder when resuming) in the process that
launches its jobs. A second process into a locked folder ends at once with one line and exit
status 2, leaving the first one's files untouched (:class:`htmnet.core.folder_lock.FolderLock`).
"""
from __future__ import annotations

import os
import sys
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from htmnet.core.errors import UserInputError
from htmnet.core.folder_lock import FolderLock


def _secondary_rank() -> bool:
    """Whether this process is a rank > 0 of a distributed run (Lightning's DDP launcher starts the
    script again per rank with ``LOCAL_RANK``; torchrun sets ``RANK``, srun ``SLURM_PROCID``): the
    run's rank 0 holds the folder's lock for all of them."""
    return any(int(os.environ.get(name, "0") or 0) > 0 for name in ("LOCAL_RANK", "RANK", "SLURM_PROCID"))


class RunFolderLock(Callback):
    """Holds the lock of the run folder (run mode) or of the sweep folder (multirun) while Hydra works in it."""

    def __init__(self) -> None:
        self.lock: FolderLock | None = None

    def _acquire(self, folder: str, setting: str) -> None:
        try:
            self.lock = FolderLock(folder, setting).acquire()
        except UserInputError as error:  # Hydra turns a callback's exceptions into warnings: exit here
            print(f"error: {error}", file=sys.stderr)
            sys.exit(2)

    def _release(self) -> None:
        if self.lock is not None:
            self.lock.release()
            self.lock = None

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        if not _secondary_rank():
            self._acquire(config.hydra.run.dir, "hydra.run.dir")

    def on_run_end(self, config: DictConfig, **kwargs: Any) -> None:
        self._release()

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        self._acquire(config.hydra.sweep.dir, "hydra.sweep.dir")

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        self._release()
