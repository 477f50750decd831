"""Files that appear whole or not at all (written under a temporary name, then renamed), and
result files (``metrics.json``, ``bench.json``) that never overwrite older ones, not even one
another process writes at the same instant (:func:`write_new_json`).

Every file htmnet writes that a later step reads back (checkpoints, ``metrics.json``,
``bench.json``, a sweep's ``status.json`` and tables, predicted depth maps and point clouds, the
ONNX export and the stream's video) is written under its hidden temporary name
``.<name>.<pid>.tmp`` and renamed over the file once it is whole: :func:`atomic_open` for data
written through a file handle, :func:`atomic_path` for a writer that wants a path (the ONNX
exporter), :class:`PendingFile` for one written piece by piece over a run (the MP4 of a camera
stream). A process killed during the write leaves the previous file untouched and, at most, its
temporary beside it, which the next write of the same file removes.
"""
from __future__ import annotations

import errno
import itertools
import json
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

from htmnet.core.errors import UserInputError

DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)
"""What a write into a full disk, an exhausted quota or past the process's file-size limit raises."""


class DiskFullError(UserInputError):
    """A file could not be written for want of space; what was there before is kept."""


@contextmanager
def disk_full_reported(path: str | os.PathLike) -> Iterator[None]:
    """Turn a write's disk-full ``OSError`` inside the block into a one-line :class:`DiskFullError` naming ``path``."""
    try:
        yield
    except OSError as error:
        if error.errno not in DISK_FULL_ERRNOS:
            raise
        raise DiskFullError(
            f"{path}: cannot be written, {error.strerror.lower()} (errno {errno.errorcode[error.errno]}); the files "
            f"written before are kept, {Path(path).name} included: free space (or write elsewhere) and resume"
        ) from error


def check_free_space(path: str | os.PathLike, needed: int) -> None:
    """Refuse (:class:`DiskFullError`) to start writing ``path`` when its file system has less than
    ``needed`` bytes free."""
    folder = Path(path).parent
    free = shutil.disk_usage(folder).free
    if free < needed:
        raise DiskFullError(
            f"{path}: not written, {free / 1e6:.1f} MB free on its disk and it needs {needed / 1e6:.1f} MB (twice its "
            f"size, for the copy written beside the old one); the files written before are kept, {Path(path).name} "
            "included: free space (or write elsewhere) and resume"
        )


def temporary_path(path: str | os.PathLike, keep_suffix: bool = False) -> Path:
    """The hidden temporary name ``path`` is written under by this process: ``.<name>.<pid>.tmp``,
    with ``keep_suffix`` followed by ``path``'s suffix (for writers that choose the format by it)."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.tmp{path.suffix if keep_suffix else ''}")


def pid_alive(pid: int) -> bool:
    """Whether a process of this host with that pid runs (another user's counts as running)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def remove_stale_temporaries(path: str | os.PathLike) -> list[Path]:
    """Delete the temporaries of ``path`` left by processes that no longer run; returns them."""
    path = Path(path)
    removed = []
    for tmp in path.parent.glob(f".{path.name}.*.tmp*"):
        pid, _, rest = tmp.name[len(path.name) + 2 :].partition(".")
        if (
            rest in ("tmp", f"tmp{path.suffix}")
            and pid.isdigit()
            and int(pid) != os.getpid()
            and not pid_alive(int(pid))
        ):
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
    return removed


class PendingFile:
    """``path`` while it is being written: the data goes to :attr:`tmp` (:func:`temporary_path`),
    :meth:`commit` renames it over ``path`` (``os.replace``, atomic on POSIX and Windows) and
    :meth:`discard` removes what is left of it. Making one creates ``path``'s folder and removes
    the temporaries of dead processes."""

    def __init__(self, path: str | os.PathLike, keep_suffix: bool = False) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(self.path)
        self.tmp = temporary_path(self.path, keep_suffix)

    def commit(self) -> Path:
        os.replace(self.tmp, self.path)
        return self.path

    def discard(self) -> None:
        self.tmp.unlink(missing_ok=True)


@contextmanager
def atomic_path(path: str | os.PathLike, keep_suffix: bool = False) -> Iterator[Path]:
    """The temporary path to write ``path`` to; renamed over ``path`` once the ``with`` block has
    finished, removed (``path`` left as it was) when the block raises. See :class:`PendingFile`."""
    pending = PendingFile(path, keep_suffix)
    try:
        yield pending.tmp
        pending.commit()
    finally:
        pending.discard()


@contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
    """Open ``path`` for writing so that it is replaced only once the ``with`` block has finished.

    The data goes to :func:`temporary_path`, is flushed to the disk and renamed over ``path``
    (:func:`atomic_path`). An exception inside the block removes the temporary and leaves
    ``path`` as it was.
    """
    if mode not in ("wb", "w"):
        raise UserInputError(f"atomic_open: mode must be 'wb' or 'w', got {mode!r}")
    with atomic_path(path) as tmp, open(tmp, mode) as handle:
        yield handle
        handle.flush()
        os.fsync(handle.fileno())


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_open`); returns the path."""
    with atomic_open(path, "wb") as handle:
        handle.write(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (see :func:`atomic_open`); returns the path."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def write_new_json(folder: str | Path, stem: str, record: dict[str, Any]) -> Path:
    """Write ``record`` as ``folder/<stem>.json``, or ``<stem>-1.json``, ``-2``... if that exists.

    The file appears whole or not at all, and never over another: the JSON is written and flushed
    under a temporary name, then hard-linked to the first free name (``os.link`` fails if the
    name exists, atomically, so of two processes writing at once each gets its own file).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    pending = PendingFile(folder / f"{stem}.json")
    try:
        with disk_full_reported(folder / f"{stem}.json"), open(pending.tmp, "w", encoding="utf-8") as handle:
            handle.write(json.dumps(record, indent=2) + "\n")
            handle.flush()
            os.fsync(handle.fileno())
        for index in itertools.count():
            path = folder / (f"{stem}.json" if index == 0 else f"{stem}-{index}.json")
            try:
                os.link(pending.tmp, path)
            except FileExistsError:
                continue
            return path
    finally:
        pending.discard()
