"""Hydra callback of the sweeps in ``sweeps/``: a ``status.json`` per job and tables always current.

Hydra's basic sweeper re-raises a failed job's exception once its batch is done, so
``on_multirun_end`` does not run after a failure; everything a partial sweep needs is therefore
written in ``on_job_end``: the job's ``status.json`` (COMPLETED, or FAILED with the error's first
line and the traceback) and the sweep's ``table.md`` / ``table.tex`` re-rendered
(:func:`htmnet.sweeps.tables.write_tables`, in the layout of the ``table`` node beside the callback
in the sweep's file, :mod:`htmnet.sweeps.layout`). ``on_job_start`` marks the job RUNNING, so a job that was
killed shows as unfinished rather than missing. The callback runs where the job runs (a joblib
worker, a SLURM node), and only on rank 0 of a multi-process job.

A job that ends with ``sys.exit`` (``htmnet.app.cli.run_cli`` does so for user errors) stops the
whole sweep before any callback runs; its row then stays ``unfinished``.

With ``sweep.resume=<sweep folder>`` the callback checks, as the sweep starts, that the command
expands to the jobs that folder ran, leaves the status of completed jobs alone and moves a failed
job's earlier attempt aside (:mod:`htmnet.sweeps.resume`).
"""
from __future__ import annotations

import json
import logging
import platform
import sys
import traceback
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from hydra.core.utils import JobReturn, JobStatus
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from lightning.pytorch.utilities import rank_zero_only
from omegaconf import DictConfig, OmegaConf

from htmnet.core.errors import UserInputError
from htmnet.core.files import DiskFullError, atomic_write_text
from htmnet.sweeps.jobs import COMPLETED, FAILED, RUNNING, STATUS_FILE
from htmnet.sweeps.layout import TableLayout, check_job_network, layout_from_config
from htmnet.sweeps.resume import archive_failed_attempt, check_same_sweep, is_completed, resume_folder
from htmnet.sweeps.tables import SweepTable, render_markdown, write_tables

log = logging.getLogger("htmnet")


def error_summary(error: BaseException) -> str:
    """``Type: first line`` of an exception, and of its root cause when it wraps one."""

    def line(exc: BaseException) -> str:
        first = next((text.strip() for text in str(exc).splitlines() if text.strip()), "")
        return f"{type(exc).__name__}: {first}" if first else type(exc).__name__

    root = error
    while root.__cause__ is not None or (root.__context__ is not None and not root.__suppress_context__):
        root = root.__cause__ or root.__context__
    return line(error) if root is error else f"{line(error)} <- {line(root)}"


def write_job_status(folder: str | Path, status: str, **fields: Any) -> Path:
    """Write (replace) ``folder/status.json`` with ``status``, a UTC time stamp, the host and ``fields``."""
    path = Path(folder) / STATUS_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    record = {"status": status, "time": datetime.now(timezone.utc).isoformat(timespec="seconds"),
              "host": platform.node(), **fields}
    return atomic_write_text(path, json.dumps(record, indent=2, default=str) + "\n")


class SweepTables(Callback):
    """Keeps a sweep's job states and tables on disk while it runs.

    Args:
        sweep: the sweep's name (``fusion``, ``bfm_depth``, ``modules``, ``main``); None detects
            it from the sweep folder.
        table: the table layout (the sweep file's ``table`` node, :func:`~htmnet.sweeps.layout.layout_from_config`);
            None reads it from ``sweeps/<sweep>.yaml``.
    """

    def __init__(self, sweep: str | None = None, table: DictConfig | dict[str, Any] | None = None) -> None:
        if table is not None and sweep is None:
            raise UserInputError("SweepTables: a table layout needs the name of its sweep (sweep: NAME beside table:)")
        self.sweep = sweep
        self.layout: TableLayout | None = None if table is None else layout_from_config(sweep, table)

    @staticmethod
    def _active(config: DictConfig) -> bool:
        return config.hydra.mode == RunMode.MULTIRUN and rank_zero_only.rank == 0

    def _render(self, sweep_dir: str) -> SweepTable | None:
        """Write the sweep's tables; a damaged job folder is logged, never fails the job itself."""
        try:
            table, paths = write_tables(sweep_dir, self.sweep, self.layout)
        except (OSError, ValueError) as error:
            log.error("could not render the sweep's tables in %s: %s", sweep_dir, error)
            return None
        log.info("sweep tables updated: %s and %s", paths["markdown"], paths["latex"])
        return table

    @staticmethod
    def _stop_on_error(check: Callable[[], None]) -> None:
        """Run ``check``; a refusal ends the sweep with one line and exit status 2 (Hydra turns an
        exception of a callback into a warning and goes on)."""
        try:
            check()
        except (UserInputError, ValueError) as error:
            print(f"error: {error}", file=sys.stderr)
            sys.exit(2)

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        self._stop_on_error(lambda: check_same_sweep(config))

    def on_job_start(self, config: DictConfig, **kwargs: Any) -> None:
        if not self._active(config):
            return
        if self.layout is not None:
            self._stop_on_error(lambda: check_job_network(self.layout, config))
        folder = Path(config.hydra.runtime.output_dir)
        if resume_folder(config) is not None:
            if is_completed(folder):
                return  # the job skips itself (htmnet.sweeps.resume.job_resume_point); its record stays
            archive_failed_attempt(folder)
        write_job_status(folder, RUNNING, job_num=config.hydra.job.num,
                         overrides=OmegaConf.to_container(config.hydra.overrides.task))

    def on_job_end(self, config: DictConfig, job_return: JobReturn, **kwargs: Any) -> None:
        if not self._active(config):
            return
        fields: dict[str, Any] = {"job_num": config.hydra.job.num,
                                  "overrides": OmegaConf.to_container(config.hydra.overrides.task)}
        if job_return.status == JobStatus.COMPLETED:
            status = COMPLETED
            fields["return_value"] = job_return.return_value
        else:
            status = FAILED
            # the field itself: the `return_value` property re-raises the error (and prints it again)
            error = job_return._return_value
            fields["error"] = error_summary(error) if isinstance(error, BaseException) else str(error)
            # a full disk leaves the job's last.ckpt whole: sweep.resume= trains on from it
            fields["resumable"] = isinstance(error, DiskFullError)
            if isinstance(error, BaseException):
                fields["traceback"] = "".join(traceback.format_exception(error))
        write_job_status(config.hydra.runtime.output_dir, status, **fields)
        self._render(str(config.hydra.sweep.dir))

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        table = self._render(str(config.hydra.sweep.dir))
        if table is not None:
            print(render_markdown(table))
