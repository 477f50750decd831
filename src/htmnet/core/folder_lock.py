"""One writer per folder: a run or sweep folder is locked while a process works in it.

:class:`FolderLock` creates ``<folder>/.htmnet.lock`` exclusively (``O_CREAT | O_EXCL``, atomic on
POSIX file systems, NFS v3+ included) holding the owner's host, pid, SLURM job and command. A
second process that finds it is refused with one line naming the owner, before it writes
anything. A lock whose owner is gone is taken over: a process of this host that no longer
runs, or an earlier run of the same SLURM job (a requeued job restarts in its folder, maybe on
another node). A lock of a live process, or of another host that cannot be checked from here,
is never taken; the message says to delete the file if its owner is known to be gone. The lock
is removed when the owner ends (normally, by an error or ``sys.exit``: :func:`release_all`, which
the entry points call as they return and ``atexit`` as the process ends); a ``SIGKILL`` leaves
it, and the next run takes it over as above.
"""
from __future__ import annotations

import atexit
import json
import os
import socket
import sys
import time
from pathlib import Path
from typing import Any

from htmnet.core.errors import UserInputError
from htmnet.core.files import pid_alive

LOCK_NAME = ".htmnet.lock"
"""The lock file's name inside the locked folder."""
_HELD: list[FolderLock] = []
"""The locks this process holds."""


def _owner_record() -> dict[str, Any]:
    return {"host": socket.gethostname(), "pid": os.getpid(), "slurm_job": os.environ.get("SLURM_JOB_ID"),
            "since": time.strftime("%Y-%m-%d %H:%M:%S"), "command": " ".join(sys.argv)[:500]}


def _is_gone(owner: dict[str, Any]) -> bool:
    """Whether the process that wrote the lock ``owner`` no longer works in the folder."""
    here = _owner_record()
    if owner.get("slurm_job") and owner.get("slurm_job") == here["slurm_job"] and owner.get("pid") != here["pid"]:
        return True  # an earlier run of this (requeued) SLURM job
    pid = owner.get("pid")
    return owner.get("host") == here["host"] and isinstance(pid, int) and pid != here["pid"] and not pid_alive(pid)


class FolderLock:
    """The lock of ``folder`` (created if missing), held from :meth:`acquire` to :meth:`release`.

    Args:
        folder: the run or sweep folder.
        setting: the setting that chose the folder, named in the refusal (``hydra.run.dir``).
    """

    def __init__(self, folder: str | os.PathLike, setting: str) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self.setting = setting
        self.held = False

    def _read_owner(self) -> dict[str, Any] | None:
        try:
            owner = json.loads(self.path.read_text())
        except FileNotFoundError:
            return None
        except (OSError, ValueError):  # being written this instant, or damaged: an unknown owner
            return {}
        return owner if isinstance(owner, dict) else {}

    def _take_over(self, owner: dict[str, Any]) -> bool:
        """Move a gone owner's lock aside (an atomic rename: of two processes taking it over, one wins)."""
        aside = self.path.with_name(f"{LOCK_NAME}.stale.{os.getpid()}")
        try:
            os.rename(self.path, aside)
        except FileNotFoundError:
            return True  # another process removed it first; try to create ours
        try:
            moved = json.loads(aside.read_text())
        except (OSError, ValueError):
            moved = {}
        if moved != owner:  # a live owner's lock, created after we read the stale one: put it back
            os.replace(aside, self.path)
            return False
        aside.unlink(missing_ok=True)
        return True

    def acquire(self) -> FolderLock:
        """Create the lock, taking over a gone owner's; raises :class:`UserInputError` if another process holds it."""
        self.folder.mkdir(parents=True, exist_ok=True)
        for _ in range(3):
            try:
                descriptor = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                owner = self._read_owner()
                if owner is None or (owner and _is_gone(owner) and self._take_over(owner)):
                    continue
                raise UserInputError(self._refusal(owner)) from None
            with os.fdopen(descriptor, "w") as handle:
                json.dump(_owner_record(), handle)
                handle.flush()
                os.fsync(handle.fileno())
            self.held = True
            _HELD.append(self)
            return self
        raise UserInputError(self._refusal(self._read_owner() or {}))

    def _refusal(self, owner: dict[str, Any]) -> str:
        who = (f"pid {owner.get('pid')} on {owner.get('host')}, since {owner.get('since')}" if owner
               else "an unknown process")
        return (f"{self.folder}: another htmnet process works in this folder ({who}); refused, so that neither "
                f"overwrites the other: choose another {self.setting}, or wait for it to end (if it is gone, "
                f"delete {self.path})")

    def release(self) -> None:
        """Remove the lock if this process holds it."""
        if not self.held:
            return
        self.held = False
        _HELD.remove(self)
        owner = self._read_owner()
        if owner and owner.get("pid") == os.getpid() and owner.get("host") == socket.gethostname():
            self.path.unlink(missing_ok=True)


@atexit.register
def release_all() -> None:
    """Release every lock this process holds (an entry point's last step, and the process's at exit)."""
    for lock in list(_HELD):
        lock.release()
