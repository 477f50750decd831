"""A sweep folder's jobs: what each one is (its overrides), how far it got, what it measured.

A sweep (``python train.py --multirun sweep=NAME``, files in ``sweeps/``) writes one folder per job
with ``.hydra/overrides.yaml``, ``metrics.json`` (:func:`htmnet.app.pipeline.write_metrics_json`), an
optional ``bench.json`` (:mod:`htmnet.perf.benchmark`) and the ``status.json`` of
:class:`htmnet.sweeps.callback.SweepTables`; its ``multirun.yaml`` says which jobs the sweep
makes. This module reads whatever is there — a finished sweep or one still running, stopped or
partly failed — into :class:`Job` records, the jobs still to start included.

The jobs are expanded as Hydra's basic sweeper expands them, through Hydra's public override
parser (:func:`expand_overrides`).
"""
from __future__ import annotations

import itertools
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException
from omegaconf import OmegaConf

from htmnet.core.errors import UserInputError
from htmnet.perf.report import BENCH_FILE, read_bench_json
from htmnet.sweeps.layout import METRIC_COLUMNS, PARAMS_COLUMN, THROUGHPUT_COLUMN, sweep_names

STATUS_FILE = "status.json"
METRICS_FILE = "metrics.json"
COMPLETED, FAILED, RUNNING = "COMPLETED", "FAILED", "RUNNING"
RESUME_KEY = "sweep.resume"  # resumes a sweep (htmnet.sweeps.resume); not part of what a job is
BASIC_SWEEPER = "BasicSweeper"  # the class name of hydra.sweeper._target_ in multirun.yaml (Hydra's default sweeper)
_PARSER = OverridesParser.create()


@dataclass
class Job:
    """One sweep point as found on disk (or still to be started)."""

    overrides: list[str]
    state: str  # "completed" | "failed" | "unfinished"
    note: str = ""
    folder: Path | None = None
    number: int | None = None
    seed: Any = None
    data: str | None = None
    values: dict[str, float] = field(default_factory=dict)
    bench: dict[str, Any] | None = None


def parse_override(override: str) -> tuple[str, str]:
    """``(key, value text)`` of one command-line override (``+``/``++``/``~`` prefixes dropped)."""
    return _PARSER.parse_override(override).key_or_group, override.split("=", 1)[1] if "=" in override else ""


def without_resume(overrides: Sequence[str]) -> list[str]:
    """A job's overrides without ``sweep.resume=...``: the same job, resumed or not."""
    return [str(o) for o in overrides if str(o).lstrip("+~").split("=", 1)[0] != RESUME_KEY]


def _load_yaml(path: Path) -> Any:
    try:
        return OmegaConf.load(path)
    except Exception as error:  # yaml and OmegaConf raise several types for a damaged file
        raise UserInputError(f"{path}: cannot read it ({error}); the sweep folder is damaged") from error


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise UserInputError(f"{path}: not valid JSON ({error}); delete it or rerun that job") from error


def read_job_status(folder: Path) -> dict[str, Any] | None:
    """The ``status.json`` the sweep callback wrote into a job folder, or None."""
    path = folder / STATUS_FILE
    return _read_json(path) if path.is_file() else None


def _read_results(job: Job, folder: Path) -> None:
    """Fill a completed job's values from its ``metrics.json`` (and ``bench.json``)."""
    metrics_path = folder / METRICS_FILE
    record = _read_json(metrics_path)
    missing = [c.key for c in METRIC_COLUMNS if c.key not in record.get("metrics", {})]
    if missing or "params_m" not in record:
        raise UserInputError(
            f"{metrics_path}: lacks {missing or ['params_m']}; not a metrics.json of htmnet.app.pipeline"
        )
    job.state = "completed"
    job.values = {column.key: float(record["metrics"][column.key]) for column in METRIC_COLUMNS}
    job.values[PARAMS_COLUMN.key] = float(record["params_m"])
    job.seed = record.get("seed", job.seed)
    bench_path = folder / BENCH_FILE
    if bench_path.is_file():
        job.bench = read_bench_json(bench_path)
        job.values[THROUGHPUT_COLUMN.key] = float(job.bench["inference"]["images_per_s"])


def read_job(folder: Path) -> Job:
    """A job folder's overrides, state and results."""
    overrides = without_resume(_load_yaml(folder / ".hydra" / "overrides.yaml"))
    hydra_file = folder / ".hydra" / "hydra.yaml"
    hydra_cfg = _load_yaml(hydra_file).hydra if hydra_file.is_file() else None
    config_file = folder / ".hydra" / "config.yaml"
    job = Job(overrides=overrides, state="unfinished", folder=folder)
    if hydra_cfg is not None:
        job.number = OmegaConf.select(hydra_cfg, "job.num")
        job.data = OmegaConf.select(hydra_cfg, "runtime.choices.data")
    if config_file.is_file():
        job.seed = OmegaConf.select(_load_yaml(config_file), "seed", throw_on_resolution_failure=False)
    status = read_job_status(folder)
    if status is not None and status.get("status") == FAILED:
        job.state, job.note = "failed", status.get("error") or "no error message recorded"
    elif status is not None and status.get("status") == RUNNING:
        job.note = f"running, or stopped before it finished (since {status.get('time', '?')})"
    elif not (folder / METRICS_FILE).is_file():
        job.note = f"finished without {METRICS_FILE}" if status is not None else f"no {METRICS_FILE} yet"
    else:
        _read_results(job, folder)
    return job


def expand_overrides(arguments: Sequence[str]) -> list[list[str]]:
    """The jobs Hydra's basic sweeper makes of ``arguments`` (sweep params first, then the command line).

    A later override of a key replaces an earlier one at the earlier one's place; the jobs are the
    product of every key's values, in order. Raises ``HydraException`` for what it cannot parse,
    and for sweeps the basic sweeper does not run (intervals).
    """
    values: dict[str, list[str]] = {}
    for override in _PARSER.parse_overrides(list(arguments)):
        key = override.get_key_element()
        if not override.is_sweep_override():
            values[key] = [f"{key}={override.get_value_element_as_str()}"]
        elif override.is_discrete_sweep():
            values[key] = [f"{key}={value}" for value in override.sweep_string_iterator()]
        else:
            raise HydraException(f"the basic sweeper does not sweep {key} ({override.value_type.name})")
    return [list(job) for job in itertools.product(*values.values())]


def sweep_overrides(config: Any, source: str | Path = "the sweep config") -> list[list[str]]:
    """Every job's overrides (without ``sweep.resume``) as the basic sweeper expands a multirun config.

    ``config`` is a job's config with its ``hydra`` node, or a ``multirun.yaml``; empty when
    another sweeper than the basic one runs it. ``source`` names it in errors.
    """
    if str(OmegaConf.select(config, "hydra.sweeper._target_")).rsplit(".", 1)[-1] != BASIC_SWEEPER:
        return []
    params = OmegaConf.select(config, "hydra.sweeper.params") or {}
    arguments = [f"{key}={value}" for key, value in params.items()]
    arguments += [str(o) for o in OmegaConf.select(config, "hydra.overrides.task") or []]
    try:
        jobs = expand_overrides(arguments)
    except HydraException as error:
        raise UserInputError(f"{source}: cannot expand its sweep ({error})") from error
    return [without_resume(job) for job in jobs]


def _multirun_config(folder: Path) -> Any | None:
    path = folder / "multirun.yaml"
    return _load_yaml(path) if path.is_file() else None


def expected_overrides(folder: Path) -> list[list[str]]:
    """Every job's overrides as the basic sweeper expands them from ``multirun.yaml`` (in job order).

    Empty when the folder has no ``multirun.yaml`` or another sweeper wrote it.
    """
    config = _multirun_config(folder)
    return [] if config is None else sweep_overrides(config, folder / "multirun.yaml")


def collect_jobs(folder: str | Path) -> list[Job]:
    """All jobs of a sweep folder: those with a job folder, then those not started yet."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"sweep folder not found: {folder} (pass the folder that holds multirun.yaml)")
    found = [read_job(path.parent.parent) for path in sorted(folder.glob("**/.hydra/overrides.yaml"))]
    if not found and not (folder / "multirun.yaml").is_file():
        raise FileNotFoundError(
            f"{folder}: neither multirun.yaml nor job folders with .hydra/overrides.yaml; is it a sweep folder?"
        )
    expected = expected_overrides(folder)
    on_disk = {tuple(job.overrides) for job in found}
    pending = [Job(overrides=o, state="unfinished", note="not started", number=i)
               for i, o in enumerate(expected) if tuple(o) not in on_disk]
    order = {tuple(o): i for i, o in enumerate(expected)}
    found.sort(key=lambda job: (order.get(tuple(job.overrides), len(order)),
                                job.number if job.number is not None else -1, str(job.folder)))
    return found + pending


def detect_sweep(folder: str | Path) -> str:
    """The name of the sweep (``sweep=NAME``) that wrote ``folder``."""
    folder = Path(folder)
    config = _multirun_config(folder)
    sources = [config] if config is not None else []
    sources += [_load_yaml(path) for path in sorted(folder.glob("*/.hydra/hydra.yaml"))[:1]]
    for source in sources:
        name = OmegaConf.select(source, "hydra.runtime.choices.sweep")
        if name is not None:
            return str(name)
        for override in OmegaConf.select(source, "hydra.overrides.task") or []:
            key, value = parse_override(str(override))
            if key == "sweep":
                return value
    raise UserInputError(f"cannot tell which sweep wrote {folder}: pass --sweep NAME ({', '.join(sweep_names())})")
