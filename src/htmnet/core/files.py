"""Files that appear whole or not at all (written under a temporary name, then renamed), and
result files (``metrics.json``, ``bench.json``) that never overwrite older ones.

Every file htmnet writes that a later step reads back (checkpoints, ``metrics.json``,
``bench.json``, a sweep's ``status.json`` and tables, predicted depth maps and point clouds)
goes through :func:`atomic_open`. A process killed during the write leaves the previous file
untouched and, at most, its hidden temporary ``.<name>.<pid>.tmp`` beside it, which the next
write of the same file removes.
"""
from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

from htmnet.core.errors import UserInputError


def temporary_path(path: str | os.PathLike) -> Path:
    """The hidden temporary name ``path`` is written under by this process: ``.<name>.<pid>.tmp``."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def _pid_alive(pid: int) -> bool:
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
    for tmp in path.parent.glob(f".{path.name}.*.tmp"):
        pid = tmp.name[len(path.name) + 2 : -len(".tmp")]
        if pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid)):
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
    return removed


@contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
    """Open ``path`` for writing so that it is replaced only once the ``with`` block has finished.

    The data goes to :func:`temporary_path`, is flushed to the disk and renamed over ``path``
    (``os.replace``, atomic on POSIX and Windows). An exception inside the block removes the
    temporary and leaves ``path`` as it was.
    """
    if mode not in ("wb", "w"):
        raise UserInputError(f"atomic_open: mode must be 'wb' or 'w', got {mode!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path)
    tmp = temporary_path(path)
    try:
        with open(tmp, mode) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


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

    The file appears whole or not at all (written under a temporary name, then renamed).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{stem}.json"
    index = 1
    while path.exists():
        path = folder / f"{stem}-{index}.json"
        index += 1
    return atomic_write_text(path, json.dumps(record, indent=2) + "\n")
