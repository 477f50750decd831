"""The paper's result and ablation tables, rebuilt from a sweep folder: ``table.md`` and ``table.tex``.

A sweep (``python train.py --multirun sweep=NAME``, files in ``sweeps/``) writes one folder per job
with ``.hydra/overrides.yaml``, ``metrics.json`` (:func:`htmnet.app.pipeline.write_metrics_json`), an
optional ``bench.json`` (:mod:`htmnet.perf.benchmark`) and the ``status.json`` of
:class:`htmnet.sweeps.callback.SweepTables`. This module reads whatever is there — a finished sweep
or one still running, stopped or partly failed — and renders one table per sweep in the paper's
column layout:

- rows named as the paper names them (:data:`LAYOUTS`), one per variant; a variant is a job's
  overrides minus ``seed``, and its cells are mean ± sample standard deviation over its seeds;
- best value per column in bold (lowest RMSE/REL/MAE, highest deltas and throughput), compared
  at the printed precision so that ties are all bold, as in the paper;
- every job that failed or has not finished gets its own row, marked ``failed`` (with the
  error's first line) or ``unfinished``; jobs the sweep still has to start are listed too
  (from ``multirun.yaml``), so nothing is silently dropped;
- the paper's own numbers for the same table follow in ``table.md`` for comparison.
"""
from __future__ import annotations

import json
import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException
from omegaconf import OmegaConf

from htmnet.core.files import atomic_write_text
from htmnet.perf.benchmark import BENCH_FILE, read_bench_json
from htmnet.core.errors import UserInputError

STATUS_FILE = "status.json"
METRICS_FILE = "metrics.json"
TABLE_MARKDOWN = "table.md"
TABLE_LATEX = "table.tex"
COMPLETED, FAILED, RUNNING = "COMPLETED", "FAILED", "RUNNING"
RESUME_KEY = "sweep.resume"  # resumes a sweep (htmnet.sweeps.resume); not part of what a job is
_PARSER = OverridesParser.create()


@dataclass(frozen=True)
class Column:
    """One numeric column: where its value comes from, how it is printed, which way is better."""

    key: str
    markdown: str
    latex: str
    decimals: int | None  # None: three significant figures (throughput spans 0.5 to 300 img/s)
    better: str | None  # "min", "max", or None (never bold)

    def digits(self, value: float) -> int:
        """Decimals printed for ``value``."""
        if self.decimals is not None:
            return self.decimals
        return max(0, 2 - math.floor(math.log10(abs(value)))) if value else 0

    def round(self, value: float) -> float:
        """``value`` at the printed precision."""
        return round(value, self.digits(value))

    def format(self, value: float, like: float | None = None) -> str:
        """``value`` as printed; ``like``: with the decimals of that value (a std beside its mean)."""
        return f"{value:.{self.digits(value if like is None else like)}f}"


METRIC_COLUMNS = (
    Column("rmse", "RMSE ↓", r"\textbf{RMSE} $\downarrow$", 3, "min"),
    Column("rel", "REL ↓", r"\textbf{REL} $\downarrow$", 3, "min"),
    Column("mae", "MAE ↓", r"\textbf{MAE} $\downarrow$", 3, "min"),
    Column("delta_1.05", "δ1.05 ↑", r"$\boldsymbol{\delta_{1.05}}$ $\uparrow$", 2, "max"),
    Column("delta_1.10", "δ1.10 ↑", r"$\boldsymbol{\delta_{1.10}}$ $\uparrow$", 2, "max"),
    Column("delta_1.25", "δ1.25 ↑", r"$\boldsymbol{\delta_{1.25}}$ $\uparrow$", 2, "max"),
)
PARAMS_COLUMN = Column("params_m", "Param(M)", r"\textbf{Param(M)}", 2, None)
THROUGHPUT_COLUMN = Column("throughput", "Throughput(img/s) ↑", r"\textbf{Throughput(img/s)} $\uparrow$", None, "max")
CHECK = "✓"


@dataclass(frozen=True)
class PaperTable:
    """The paper's numbers for one table: a caption and rows of (label cells, column values)."""

    caption: str
    rows: tuple[tuple[tuple[str, ...], tuple[float | None, ...]], ...]


@dataclass(frozen=True)
class TableLayout:
    """How one sweep becomes the paper's table.

    ``row_key`` is the override whose value names a row; ``labels`` maps its values to the label
    cells, in the paper's row order. ``paper`` holds the paper's numbers per dataset (the job's
    ``data`` choice).
    """

    sweep: str
    title: str
    row_key: str
    label_headers: tuple[str, ...]
    labels: dict[str, tuple[str, ...]]
    columns: tuple[Column, ...]
    paper: dict[str, PaperTable]


_TAB1 = PaperTable(
    'Tab. 1 "Performance comparison of different methods on TransCG dataset"',
    (
        (("CG",), (0.054, 0.083, 0.037, 50.48, 68.68, 95.28)),
        (("DFNet",), (0.018, 0.027, 0.012, 83.76, 95.67, 99.71)),
        (("LIDF",), (0.019, 0.034, 0.015, 78.22, 94.26, 99.80)),
        (("TCRNet",), (0.017, 0.020, 0.010, 88.96, 96.94, 99.87)),
        (("TranspareNet",), (0.026, 0.023, 0.013, 88.45, 96.25, 99.42)),
        (("FDCT",), (0.015, 0.022, 0.010, 88.18, 97.15, 99.81)),
        (("TODE-Trans",), (0.013, 0.019, 0.008, 90.43, 97.39, 99.81)),
        (("DualTransNet",), (0.012, 0.018, 0.008, 92.37, 97.98, 99.81)),
        (("TDCNet",), (0.012, 0.017, 0.008, 92.25, 97.86, 99.84)),
        (("HTMNet (ours)",), (0.012, 0.018, 0.008, 92.40, 98.17, 99.87)),
    ),
)
_TAB2 = PaperTable(
    'Tab. 2 "Comparison of different methods on real-world ClearGrasp dataset"',
    (
        (("CG",), (0.037, 0.049, 0.027, 74.30, 88.47, 96.27)),
        (("DFNet",), (0.026, 0.037, 0.020, 76.69, 92.26, 99.09)),
        (("FDCT",), (0.028, 0.038, 0.021, 76.45, 93.36, 98.95)),
        (("TDCNet",), (0.022, 0.031, 0.017, 82.26, 95.83, 99.85)),
        (("DITR",), (0.019, 0.030, 0.012, 85.11, 94.20, 98.92)),
        (("HTMNet (ours)",), (0.020, 0.026, 0.015, 86.32, 96.32, 99.67)),
    ),
)
_TAB3_STD = PaperTable(
    'Tab. 3 "Comparison of different methods on real-world STD dataset"',
    (
        (("DFNet",), (0.025, 0.026, 0.016, 87.60, 95.92, 99.05)),
        (("FDCT",), (0.024, 0.026, 0.015, 88.17, 96.68, 99.35)),
        (("TODE-Trans",), (0.021, 0.022, 0.013, 90.31, 97.39, 99.69)),
        (("HTMNet (ours)",), (0.019, 0.021, 0.013, 91.26, 97.53, 99.72)),
    ),
)

LAYOUTS: dict[str, TableLayout] = {
    "fusion": TableLayout(
        sweep="fusion",
        title="Layer-wise fusion vs. bottleneck fusion",
        row_key="fusion",
        label_headers=("Model",),
        labels={"layerwise": ("LWF",), "bottleneck": ("BF",), "none": ("no fusion",)},
        columns=METRIC_COLUMNS + (PARAMS_COLUMN, THROUGHPUT_COLUMN),
        paper={"transcg": PaperTable(
            'ablation table "Performance comparison of different fusion methods on TransCG dataset" '
            "(RTX 4090, 320x240); the no-fusion row is the MSFM-only row of the modules table, "
            "which gives no size or speed",
            (
                (("LWF",), (0.012, 0.018, 0.008, 92.51, 97.94, 99.85, 8.57, 230)),
                (("BF",), (0.012, 0.018, 0.008, 92.40, 98.17, 99.87, 11.31, 286)),
                (("no fusion",), (0.012, 0.018, 0.008, 92.35, 98.14, 99.89, None, None)),
            ),
        )},
    ),
    "bfm_depth": TableLayout(
        sweep="bfm_depth",
        title="Number of fusion blocks (bfm.depth), bottleneck and layer-wise",
        row_key="sweep/bfm_depth_variant",
        label_headers=("Fusion", "Num."),
        labels={
            "none": ("no fusion", "0"),
            "bf2": ("BF", "2"),
            "bf4": ("BF", "4"),
            "bf6": ("BF", "6"),
            "lwf2": ("LWF", "2"),
            "lwf4": ("LWF", "4"),
            "lwf6": ("LWF", "6"),
        },
        columns=METRIC_COLUMNS,
        paper={"transcg": PaperTable(
            'ablation table "Performance comparison of different number of bottleneck fusion modules on TransCG dataset"; '
            "LWF (one block per stage) and no fusion from the fusion-methods and modules tables; the paper has no "
            "LWF with 2 or 6 blocks",
            (
                (("no fusion", "0"), (0.012, 0.018, 0.008, 92.35, 98.14, 99.89)),
                (("BF", "2"), (0.012, 0.018, 0.008, 92.21, 97.85, 99.89)),
                (("BF", "4"), (0.012, 0.018, 0.008, 92.40, 98.17, 99.87)),
                (("BF", "6"), (0.012, 0.018, 0.008, 92.34, 98.04, 99.89)),
                (("LWF", "4"), (0.012, 0.018, 0.008, 92.51, 97.94, 99.85)),
            ),
        )},
    ),
    "modules": TableLayout(
        sweep="modules",
        title="The role of each module",
        row_key="sweep/modules_variant",
        label_headers=("MSFM", "BFM"),
        labels={"neither": ("", ""), "msfm_only": (CHECK, ""), "msfm_bfm": (CHECK, CHECK)},
        columns=METRIC_COLUMNS,
        paper={"transcg": PaperTable(
            'ablation table "The role of different modules on TransCG dataset"',
            (
                (("", ""), (0.013, 0.018, 0.008, 91.82, 97.74, 99.86)),
                ((CHECK, ""), (0.012, 0.018, 0.008, 92.35, 98.14, 99.89)),
                ((CHECK, CHECK), (0.012, 0.018, 0.008, 92.40, 98.17, 99.87)),
            ),
        )},
    ),
    "main": TableLayout(
        sweep="main",
        title="HTMNet against the baselines",
        row_key="sweep/main_variant",
        label_headers=("Method",),
        labels={
            "raw_depth": ("Raw depth",),
            "inpaint": ("OpenCV inpainting",),
            "tdcnet_like": ("TDCNet-like (no fusion)",),
            "htmnet": ("HTMNet (ours)",),
        },
        columns=METRIC_COLUMNS,
        paper={"transcg": _TAB1, "cleargrasp": _TAB2, "std": _TAB3_STD},
    ),
}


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


@dataclass
class Row:
    """One printed row: label cells, (mean, std) per column, the seeds behind it, a status."""

    label: tuple[str, ...]
    values: dict[str, tuple[float, float | None]]
    seeds: list[Any]
    state: str
    note: str = ""


@dataclass
class SweepTable:
    """A sweep's table, ready to render."""

    layout: TableLayout
    folder: Path
    rows: list[Row]
    jobs: list[Job]
    data: str | None


def _parse(override: str) -> tuple[str, str]:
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
    metrics_path = folder / METRICS_FILE
    if status is not None and status.get("status") == FAILED:
        job.state, job.note = "failed", status.get("error") or "no error message recorded"
    elif status is not None and status.get("status") == RUNNING:
        job.note = f"running, or stopped before it finished (since {status.get('time', '?')})"
    elif not metrics_path.is_file():
        job.note = f"finished without {METRICS_FILE}" if status is not None else f"no {METRICS_FILE} yet"
    else:
        record = _read_json(metrics_path)
        missing = [c.key for c in METRIC_COLUMNS if c.key not in record.get("metrics", {})]
        if missing or "params_m" not in record:
            raise UserInputError(f"{metrics_path}: lacks {missing or ['params_m']}; not a metrics.json of htmnet.app.pipeline")
        job.state = "completed"
        job.values = {column.key: float(record["metrics"][column.key]) for column in METRIC_COLUMNS}
        job.values[PARAMS_COLUMN.key] = float(record["params_m"])
        job.seed = record.get("seed", job.seed)
        bench_path = folder / BENCH_FILE
        if bench_path.is_file():
            job.bench = read_bench_json(bench_path)
            job.values[THROUGHPUT_COLUMN.key] = float(job.bench["inference"]["images_per_s"])
    return job


def _multirun_config(folder: Path) -> Any | None:
    path = folder / "multirun.yaml"
    return _load_yaml(path) if path.is_file() else None


def sweep_overrides(config: Any, source: str | Path = "the sweep config") -> list[list[str]]:
    """Every job's overrides (without ``sweep.resume``) as the basic sweeper expands a multirun config.

    ``config`` is a job's config with its ``hydra`` node, or a ``multirun.yaml``; empty when
    another sweeper than the basic one runs it. ``source`` names it in errors.
    """
    if OmegaConf.select(config, "hydra.sweeper._target_") != f"{BasicSweeper.__module__}.BasicSweeper":
        return []
    params = OmegaConf.select(config, "hydra.sweeper.params") or {}
    arguments = [f"{key}={value}" for key, value in params.items()]
    arguments += [str(o) for o in OmegaConf.select(config, "hydra.overrides.task") or []]
    try:
        batches = BasicSweeper.split_arguments(_PARSER.parse_overrides(arguments), None)
    except HydraException as error:
        raise UserInputError(f"{source}: cannot expand its sweep ({error})") from error
    return [without_resume(job) for batch in batches for job in batch]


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
        raise FileNotFoundError(f"{folder}: neither multirun.yaml nor job folders with .hydra/overrides.yaml; is it a sweep folder?")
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
            key, value = _parse(str(override))
            if key == "sweep":
                return value
    raise UserInputError(f"cannot tell which sweep wrote {folder}: pass --sweep NAME ({', '.join(LAYOUTS)})")


def _mean_std(values: Sequence[float]) -> tuple[float, float | None]:
    return statistics.fmean(values), statistics.stdev(values) if len(values) > 1 else None


def _variant(overrides: Sequence[str]) -> tuple[str, ...]:
    return tuple(o for o in overrides if _parse(o)[0] != "seed")


def build_rows(layout: TableLayout, jobs: Sequence[Job]) -> list[Row]:
    """Group jobs into the layout's rows: one aggregated row per variant, one row per unfinished job."""
    groups: dict[tuple[str, ...], list[Job]] = {}
    for job in jobs:
        groups.setdefault(_variant(job.overrides), []).append(job)

    def row_value(variant: tuple[str, ...]) -> str | None:
        return next((value for key, value in map(_parse, variant) if key == layout.row_key), None)

    labels: dict[tuple[str, ...], tuple[str, ...]] = {}
    for variant in groups:
        value = row_value(variant)
        if value is None:
            labels[variant] = (", ".join(variant) or "(no overrides)",) + ("",) * (len(layout.label_headers) - 1)
        else:
            labels[variant] = layout.labels.get(value, (value,) + ("",) * (len(layout.label_headers) - 1))
    by_label: dict[tuple[str, ...], list[tuple[str, ...]]] = {}
    for variant, label in labels.items():
        by_label.setdefault(label, []).append(variant)
    for label, variants in by_label.items():
        if len(variants) > 1:
            shared = set.intersection(*(set(v) for v in variants))
            for variant in variants:
                extra = ", ".join(o for o in variant if o not in shared)
                labels[variant] = (f"{label[0]} ({extra})",) + label[1:]

    known = list(layout.labels)
    ordered = sorted(groups, key=lambda v: (known.index(row_value(v)) if row_value(v) in known else len(known), labels[v]))
    rows = []
    for variant in ordered:
        members = groups[variant]
        done = [job for job in members if job.state == "completed"]
        if done:
            keys = [c.key for c in layout.columns if all(c.key in job.values for job in done)]
            rows.append(Row(labels[variant], {k: _mean_std([job.values[k] for job in done]) for k in keys},
                            [job.seed for job in done], "completed"))
        for job in members:
            if job.state != "completed":
                rows.append(Row(labels[variant], {}, [job.seed] if job.seed is not None else [], job.state, job.note))
    return rows


def build_table(folder: str | Path, sweep: str | None = None) -> SweepTable:
    """Read a sweep folder into its table (``sweep`` detected from the folder when not given)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"sweep folder not found: {folder} (pass the folder that holds multirun.yaml)")
    name = sweep or detect_sweep(folder)
    if name not in LAYOUTS:
        raise UserInputError(f"no table layout for sweep {name!r}: choose one of {', '.join(LAYOUTS)} (--sweep NAME)")
    layout = LAYOUTS[name]
    jobs = collect_jobs(folder)
    data = next((job.data for job in jobs if job.data is not None), None)
    return SweepTable(layout, folder, build_rows(layout, jobs), jobs, data)


def _best(rows: Sequence[Row], column: Column) -> float | None:
    """The best printed value of ``column`` among completed rows (None: nothing to bold)."""
    values = [column.round(row.values[column.key][0]) for row in rows
              if row.state == "completed" and column.key in row.values]
    if column.better is None or len(values) < 2:
        return None
    return min(values) if column.better == "min" else max(values)


def _cell(row: Row, column: Column, best: float | None, latex: bool) -> str:
    if column.key not in row.values:
        return "--" if latex else "—"
    mean, std = row.values[column.key]
    text = column.format(mean)
    is_best = best is not None and math.isclose(column.round(mean), best)
    if latex:
        text = rf"\mathbf{{{text}}}" if is_best else text
        return f"${text}$" if std is None else rf"${text} \pm {column.format(std, like=mean)}$"
    text = f"**{text}**" if is_best else text
    return text if std is None else f"{text} ± {column.format(std, like=mean)}"


def _status(row: Row) -> str:
    return "" if row.state == "completed" else f"{row.state}: {row.note}" if row.note else row.state


def _seeds(row: Row) -> str:
    return ", ".join(str(seed) for seed in row.seeds)


def _paper_rows(layout: TableLayout, paper: PaperTable) -> list[Row]:
    return [
        Row(label, {c.key: (v, None) for c, v in zip(layout.columns, values) if v is not None}, [], "completed")
        for label, values in paper.rows
    ]


def _paper_for(table: SweepTable) -> tuple[PaperTable, str]:
    """The paper's table for this sweep's dataset, and a note when the datasets differ."""
    paper = table.layout.paper
    if table.data in paper:
        return paper[table.data], ""
    first = next(iter(paper))
    return paper[first], (f"The paper's numbers are on {first}; this sweep ran on data={table.data}, "
                          "so only the ordering of the rows compares.")


def _markdown_table(layout: TableLayout, rows: Sequence[Row], with_runs: bool) -> list[str]:
    headers = list(layout.label_headers) + [c.markdown for c in layout.columns]
    headers += ["Seeds", "Status"] if with_runs else []
    best = {c.key: _best(rows, c) for c in layout.columns}
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    for row in rows:
        cells = list(row.label) + [_cell(row, c, best[c.key], latex=False) for c in layout.columns]
        cells += [_seeds(row), _status(row).replace("|", "/")] if with_runs else []
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _bench_note(jobs: Sequence[Job]) -> str:
    setups = sorted({
        f"{b['device_name']}, {b['precision']}, batch {b['batch_size']}, {b['image_size'][1]}x{b['image_size'][0]}"
        for b in (job.bench for job in jobs) if b is not None
    })
    return ("Param(M) from metrics.json; throughput = inference images/s from bench.json (" + "; ".join(setups) + ")."
            if setups else "Param(M) from metrics.json; no bench.json found (set bench.enabled=true for throughput).")


def render_markdown(table: SweepTable) -> str:
    """``table.md``: the sweep's table, how it was made, and the paper's numbers beside it."""
    layout = table.layout
    counts = {state: sum(job.state == state for job in table.jobs) for state in ("completed", "failed", "unfinished")}
    lines = [
        f"# {layout.title} (sweep `{layout.sweep}`)",
        "",
        f"Sweep folder: `{table.folder}` — data: `{table.data}` — jobs: {counts['completed']} completed, "
        f"{counts['failed']} failed, {counts['unfinished']} unfinished.",
        "",
        *_markdown_table(layout, table.rows, with_runs=True),
        "",
        "Cells: mean ± sample standard deviation over the seeds listed (one seed: the value). "
        "RMSE and MAE in metres, REL a ratio, δ in percent. Bold: best per column at the printed precision.",
    ]
    if THROUGHPUT_COLUMN in layout.columns:
        lines.append(_bench_note(table.jobs))
    paper, note = _paper_for(table)
    lines += ["", f"## The paper's numbers: {paper.caption}", ""]
    lines += [note, ""] if note else []
    lines += _markdown_table(layout, _paper_rows(layout, paper), with_runs=False)
    return "\n".join(lines) + "\n"


_LATEX_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
                  "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}


def latex_escape(text: str) -> str:
    """``text`` with LaTeX's special characters escaped; the check mark becomes ``$\\surd$``."""
    escaped = "".join(_LATEX_SPECIAL.get(char, char) for char in text)
    return escaped.replace(CHECK, r"$\surd$")


def render_latex(table: SweepTable) -> str:
    """``table.tex``: a booktabs table in the paper's layout (failed/unfinished rows span the numbers)."""
    layout = table.layout
    rows = table.rows
    best = {c.key: _best(rows, c) for c in layout.columns}
    alignment = "c" * len(layout.label_headers) if len(layout.label_headers) > 1 else "l"
    headers = [rf"\textbf{{{latex_escape(h)}}}" for h in layout.label_headers] + [c.latex for c in layout.columns]
    lines = [
        r"\begin{table}[htbp]",
        r"    \centering",
        rf"    \caption{{{latex_escape(layout.title)} (sweep {latex_escape(layout.sweep)}, data {latex_escape(str(table.data))})}}",
        rf"    \label{{tab:sweep_{layout.sweep}}}",
        r"    \resizebox{\columnwidth}{!}{",
        rf"    \begin{{tabular}}{{{alignment}{'c' * len(layout.columns)}}}",
        r"    \toprule",
        "    " + " & ".join(headers) + r" \\",
        r"    \midrule",
    ]
    for row in rows:
        label = [latex_escape(cell) for cell in row.label]
        if row.state == "completed":
            cells = label + [_cell(row, c, best[c.key], latex=True) for c in layout.columns]
        else:
            cells = label + [rf"\multicolumn{{{len(layout.columns)}}}{{l}}{{\emph{{{latex_escape(_status(row))}}}}}"]
        lines.append("    " + " & ".join(cells) + r" \\")
    lines += [r"    \bottomrule", r"    \end{tabular}}", r"\end{table}"]
    return "\n".join(lines) + "\n"


def write_tables(folder: str | Path, sweep: str | None = None) -> tuple[SweepTable, dict[str, Path]]:
    """Render a sweep folder's ``table.md`` and ``table.tex`` into it; returns the table and the paths."""
    table = build_table(folder, sweep)
    paths = {"markdown": table.folder / TABLE_MARKDOWN, "latex": table.folder / TABLE_LATEX}
    atomic_write_text(paths["markdown"], render_markdown(table))
    atomic_write_text(paths["latex"], render_latex(table))
    return table, paths
