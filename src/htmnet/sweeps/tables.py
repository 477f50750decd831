"""The paper's result and ablation tables, rebuilt from a sweep folder: ``table.md`` and ``table.tex``.

The jobs come from :mod:`htmnet.sweeps.jobs` (a finished sweep, or one still running, stopped or
partly failed), the layout from the sweep's own file (:mod:`htmnet.sweeps.layout`). One table per
sweep, in the paper's column layout:

- rows named as the layout names them, one per variant; a variant is a job's overrides minus
  ``seed``, and its cells are mean ± sample standard deviation over its seeds;
- best value per column in bold (lowest RMSE/REL/MAE, highest deltas and throughput), compared
  at the printed precision so that ties are all bold, as in the paper;
- every job that failed or has not finished gets its own row, marked ``failed`` (with the
  error's first line) or ``unfinished``; jobs the sweep still has to start are listed too
  (from ``multirun.yaml``), so nothing is silently dropped;
- the paper's own numbers for the same table follow in ``table.md`` for comparison.
"""
from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from htmnet.core.files import atomic_write_text
from htmnet.sweeps.jobs import Job, collect_jobs, detect_sweep, parse_override
from htmnet.sweeps.layout import CHECK, THROUGHPUT_COLUMN, Column, PaperTable, TableLayout, load_layout

TABLE_MARKDOWN = "table.md"
TABLE_LATEX = "table.tex"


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


def _mean_std(values: Sequence[float]) -> tuple[float, float | None]:
    return statistics.fmean(values), statistics.stdev(values) if len(values) > 1 else None


def _variant(overrides: Sequence[str]) -> tuple[str, ...]:
    return tuple(o for o in overrides if parse_override(o)[0] != "seed")


def build_rows(layout: TableLayout, jobs: Sequence[Job]) -> list[Row]:
    """Group jobs into the layout's rows: one aggregated row per variant, one row per unfinished job."""
    groups: dict[tuple[str, ...], list[Job]] = {}
    for job in jobs:
        groups.setdefault(_variant(job.overrides), []).append(job)

    def row_value(variant: tuple[str, ...]) -> str | None:
        return next((value for key, value in map(parse_override, variant) if key == layout.row_key), None)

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
    ordered = sorted(
        groups, key=lambda v: (known.index(row_value(v)) if row_value(v) in known else len(known), labels[v])
    )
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


def build_table(folder: str | Path, sweep: str | None = None, layout: TableLayout | None = None) -> SweepTable:
    """Read a sweep folder into its table.

    ``layout``: the table's layout (default: that of ``sweeps/<sweep>.yaml``, the sweep detected
    from the folder when ``sweep`` is not given).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"sweep folder not found: {folder} (pass the folder that holds multirun.yaml)")
    if layout is None:
        layout = load_layout(sweep or detect_sweep(folder))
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
        rf"    \caption{{{latex_escape(layout.title)} (sweep {latex_escape(layout.sweep)}, "
        rf"data {latex_escape(str(table.data))})}}",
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


def write_tables(folder: str | Path, sweep: str | None = None,
                 layout: TableLayout | None = None) -> tuple[SweepTable, dict[str, Path]]:
    """Render a sweep folder's ``table.md`` and ``table.tex`` into it; returns the table and the paths.

    ``sweep`` and ``layout`` as for :func:`build_table`.
    """
    table = build_table(folder, sweep, layout)
    paths = {"markdown": table.folder / TABLE_MARKDOWN, "latex": table.folder / TABLE_LATEX}
    atomic_write_text(paths["markdown"], render_markdown(table))
    atomic_write_text(paths["latex"], render_latex(table))
    return table, paths
