"""Resuming a killed sweep: the sweep's own command again, plus ``sweep.resume=<its sweep folder>``.

``hydra.sweep.dir`` then points at that folder (the ``htmnet.sweep_dir`` resolver of
``conf/hydra/default.yaml``), so every job lands in its old job folder, and each job picks up
where it stood, judged by the ``status.json`` of :class:`htmnet.sweeps.callback.SweepTables`:

* ``COMPLETED`` (or, without a status file, a ``metrics.json``): skipped; the job returns the
  metrics it recorded and its folder is left as it was;
* unfinished (``RUNNING``: killed, or never started): trained on from its
  ``checkpoints/last.ckpt`` when there is one (exactly, see :mod:`htmnet.train.checkpointing`), else
  from the start;
* ``FAILED``: started again from scratch; the failed attempt's ``status.json``, checkpoints and
  result files are moved to ``failed-<n>/`` in the job folder first, so nothing is lost. A job
  that failed for a full disk (``"resumable": true`` in its status) is unfinished instead: its
  ``last.ckpt`` is whole, and it trains on from there.

The tables are re-rendered after every job as in any sweep. The override itself is left out of
the job lists the tables compare (:func:`htmnet.sweeps.jobs.without_resume`), so a resumed sweep
renders the same table as an uninterrupted one.
"""
from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from htmnet.core.errors import UserInputError
from htmnet.sweeps.jobs import (
    COMPLETED,
    FAILED,
    METRICS_FILE,
    RESUME_KEY,
    expected_overrides,
    read_job_status,
    sweep_overrides,
)

log = logging.getLogger("htmnet")

ATTEMPT_FILES = ("status.json", "checkpoints", "metrics*.json", "bench*.json")


def sweep_dir(default: str, *, _root_: DictConfig) -> str:
    """``${htmnet.sweep_dir:DEFAULT}`` (:mod:`htmnet.app.resolvers`): the ``sweep.resume`` folder when one
    is given, else DEFAULT."""
    resume = OmegaConf.select(_root_, RESUME_KEY, default=None)
    return str(resume) if resume else default


def resume_folder(config: DictConfig) -> Path | None:
    """The sweep folder ``sweep.resume`` names, or None."""
    value = OmegaConf.select(config, RESUME_KEY, default=None)
    return Path(value) if value else None


def is_completed(folder: Path) -> bool:
    """Whether the job of ``folder`` finished: status COMPLETED, or no status file but a metrics.json."""
    status = read_job_status(folder)
    if status is not None:
        return status.get("status") == COMPLETED
    return (folder / METRICS_FILE).is_file()


def archive_failed_attempt(folder: Path) -> Path | None:
    """Move a FAILED job's status, checkpoints and results to ``folder/failed-<n>/``; returns that folder.
    A job that failed with its last.ckpt whole (``resumable``: a full disk) is left as it is, to resume."""
    status = read_job_status(folder)
    if status is None or status.get("status") != FAILED or status.get("resumable"):
        return None
    number = 1
    while (folder / f"failed-{number}").exists():
        number += 1
    archive = folder / f"failed-{number}"
    archive.mkdir()
    for pattern in ATTEMPT_FILES:
        for path in sorted(folder.glob(pattern)):
            shutil.move(str(path), str(archive / path.name))
    log.info("job folder %s: the failed attempt's files moved to %s; starting the job again", folder, archive)
    return archive


def check_same_sweep(config: DictConfig) -> None:
    """Refuse to resume a sweep folder that is none, or with a command that expands to other jobs than it ran.

    Called as the sweep starts, before Hydra writes the folder's ``multirun.yaml`` anew.
    """
    folder = resume_folder(config)
    if folder is None:
        return
    if not (folder / "multirun.yaml").is_file():
        raise UserInputError(
            f"sweep.resume={folder}: no multirun.yaml there; pass the folder of the sweep to resume "
            "(outputs/<task>/multirun/<time>, printed when the sweep started)"
        )
    before = expected_overrides(folder)
    now = sweep_overrides(config)
    if before and now and before != now:
        raise UserInputError(
            f"sweep.resume={folder}: that sweep ran {len(before)} jobs ({' '.join(before[0])}, ...) but this command "
            f"expands to {len(now)} ({' '.join(now[0])}, ...); resume it with the overrides it was started with"
        )


def job_resume_point(config: DictConfig, output_dir: str | Path) -> tuple[dict[str, float] | None, str | None]:
    """Where a job of a resumed sweep starts: ``(recorded test metrics, None)`` for a finished job,
    ``(None, its last.ckpt)`` for one to train on, ``(None, None)`` to run from the start."""
    if resume_folder(config) is None:
        return None, None
    folder = Path(output_dir)
    if is_completed(folder):
        metrics = folder / METRICS_FILE
        record = json.loads(metrics.read_text()) if metrics.is_file() else {}
        log.info("%s: job already completed (status.json); skipped, its metrics.json kept", folder)
        return dict(record.get("metrics", {})), None
    last = folder / "checkpoints" / "last.ckpt"
    if last.is_file():
        log.info("%s: resuming the unfinished job from %s", folder, last)
        return None, str(last)
    return None, None
