"""How a sweep becomes the paper's table: columns, row labels, the paper's numbers.

A table's layout lives next to the sweep that produces it, in ``sweeps/<name>.yaml``, as the
``table`` node of its :class:`~htmnet.sweeps.callback.SweepTables` callback
(``hydra.callbacks.sweep_tables.table``), so that a new table is one new sweep file::

    table:
      title: Layer-wise fusion vs. bottleneck fusion
      row_key: fusion                # the override whose value names a row
      label_headers: [Model]
      columns: [rmse, rel, mae, delta_1.05, delta_1.10, delta_1.25, params_m, throughput]
      rows:                          # in the paper's order: the network each row builds, its label cells
        layerwise: {variant: lwf4, label: [LWF]}
      paper:                         # per dataset (the jobs' data= choice): the paper's numbers
        transcg:
          caption: ...
          rows:
            - {label: [LWF], values: [0.012, 0.018, 0.008, 92.51, 97.94, 99.85, 8.57, 230]}

``variant`` names the network in :data:`htmnet.models.variants.VARIANTS`, the one registry of the
paper's networks: every job is checked against its row's variant as it starts
(:func:`check_job_network`), and a test builds both and compares them. A paper value of ``null``
is a cell the paper does not give.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from htmnet.core.errors import UserInputError
from htmnet.models.variants import VARIANTS

SWEEPS_DIR = Path(__file__).resolve().parents[3] / "sweeps"
LAYOUT_KEY = "hydra.callbacks.sweep_tables.table"  # where a sweep file holds its table layout
CHECK = "✓"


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
COLUMNS = {column.key: column for column in (*METRIC_COLUMNS, PARAMS_COLUMN, THROUGHPUT_COLUMN)}


@dataclass(frozen=True)
class PaperTable:
    """The paper's numbers for one table: a caption and rows of (label cells, column values)."""

    caption: str
    rows: tuple[tuple[tuple[str, ...], tuple[float | None, ...]], ...]


@dataclass(frozen=True)
class TableLayout:
    """How one sweep becomes the paper's table.

    ``row_key`` is the override whose value names a row; ``labels`` maps its values to the label
    cells, in the paper's row order, and ``variants`` to the network each builds
    (:data:`htmnet.models.variants.VARIANTS`). ``paper`` holds the paper's numbers per dataset
    (the job's ``data`` choice).
    """

    sweep: str
    title: str
    row_key: str
    label_headers: tuple[str, ...]
    labels: dict[str, tuple[str, ...]]
    variants: dict[str, str]
    columns: tuple[Column, ...]
    paper: dict[str, PaperTable]


def _cells(source: str, where: str, cells: Any, count: int) -> tuple[str, ...]:
    if not isinstance(cells, (list, tuple)) or len(cells) != count:
        raise UserInputError(
            f"{source}: {where} needs {count} label cell(s) (one per label_headers entry), got {cells!r}"
        )
    return tuple(str(cell) for cell in cells)


def _paper_table(source: str, dataset: str, node: dict[str, Any], headers: int, columns: int) -> PaperTable:
    rows = []
    for index, row in enumerate(node.get("rows") or []):
        where = f"paper.{dataset}.rows[{index}]"
        values = row.get("values") if isinstance(row, dict) else None
        if not isinstance(values, list) or len(values) != columns:
            raise UserInputError(
                f"{source}: {where}.values needs {columns} numbers or nulls (one per column), got {values!r}"
            )
        rows.append((_cells(source, f"{where}.label", row.get("label"), headers),
                     tuple(None if value is None else float(value) for value in values)))
    return PaperTable(str(node.get("caption", "")), tuple(rows))


def layout_from_config(sweep: str, node: DictConfig | dict[str, Any], source: str | None = None) -> TableLayout:
    """The :class:`TableLayout` a sweep file's ``table`` node describes; ``source`` names it in errors."""
    source = source or f"the table of sweep {sweep}"
    table = OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else dict(node)
    missing = [key for key in ("title", "row_key", "label_headers", "columns", "rows") if key not in table]
    if missing:
        raise UserInputError(f"{source}: the table node lacks {', '.join(missing)} (see htmnet.sweeps.layout)")
    unknown = [key for key in table["columns"] if key not in COLUMNS]
    if unknown:
        raise UserInputError(f"{source}: unknown column(s) {unknown}; choose from {', '.join(COLUMNS)}")
    headers = tuple(str(header) for header in table["label_headers"])
    labels, variants = {}, {}
    for value, row in table["rows"].items():
        if not isinstance(row, dict) or row.get("variant") not in VARIANTS:
            raise UserInputError(f"{source}: rows.{value}.variant must name one of {', '.join(VARIANTS)} "
                                 f"(htmnet.models.variants), got {row!r}")
        labels[str(value)] = _cells(source, f"rows.{value}.label", row.get("label"), len(headers))
        variants[str(value)] = row["variant"]
    paper = {str(dataset): _paper_table(source, str(dataset), paper_node, len(headers), len(table["columns"]))
             for dataset, paper_node in (table.get("paper") or {}).items()}
    return TableLayout(sweep, str(table["title"]), str(table["row_key"]), headers, labels, variants,
                       tuple(COLUMNS[key] for key in table["columns"]), paper)


def load_layout(sweep: str, sweeps_dir: Path = SWEEPS_DIR) -> TableLayout:
    """The table layout of ``sweeps/<sweep>.yaml``."""
    path = Path(sweeps_dir) / f"{sweep}.yaml"
    if not path.is_file():
        names = ", ".join(sweep_names(sweeps_dir)) or f"none in {sweeps_dir}"
        raise UserInputError(f"no table layout for sweep {sweep!r}: choose one of {names} (--sweep NAME)")
    try:
        node = OmegaConf.select(OmegaConf.load(path), LAYOUT_KEY)
    except Exception as error:  # yaml and OmegaConf raise several types for a damaged file
        raise UserInputError(f"{path}: cannot read it ({error})") from error
    if node is None:
        raise UserInputError(f"{path}: no table layout ({LAYOUT_KEY}); add one to render its table")
    return layout_from_config(sweep, node, str(path))


def sweep_names(sweeps_dir: Path = SWEEPS_DIR) -> list[str]:
    """The sweeps of ``sweeps/``: one per ``<name>.yaml``."""
    return sorted(path.stem for path in Path(sweeps_dir).glob("*.yaml"))


def sweep_layouts(sweeps_dir: Path = SWEEPS_DIR) -> dict[str, TableLayout]:
    """Every sweep's table layout, by sweep name."""
    return {name: load_layout(name, sweeps_dir) for name in sweep_names(sweeps_dir)}


def check_job_network(layout: TableLayout, config: DictConfig) -> None:
    """Refuse a sweep job whose config chooses another network than the variant its table row names.

    The row is the job's value of ``layout.row_key`` (a config group's choice, e.g.
    ``sweep/bfm_depth_variant=bf2``, or a key); the job's ``model``, ``fusion`` and ``decoder``
    choices and ``bfm.depth`` must be what :meth:`~htmnet.models.variants.Variant.config_choices`
    says. A row the layout does not name is left to the table, which shows it as it is.

    Raises:
        UserInputError: the row file (``sweeps/``) and :data:`~htmnet.models.variants.VARIANTS` disagree.
    """
    choices = config.hydra.runtime.choices
    value = str(choices[layout.row_key] if layout.row_key in choices else OmegaConf.select(config, layout.row_key))
    if value not in layout.variants:
        return
    name = layout.variants[value]
    job = {key: choices.get(key) if key in choices else OmegaConf.select(config, key)
           for key in VARIANTS[name].config_choices()}
    wrong = [f"{key}={job[key]}" for key, allowed in VARIANTS[name].config_choices().items() if job[key] not in allowed]
    if wrong:
        raise UserInputError(
            f"sweep {layout.sweep}: the row {layout.row_key}={value} is variant {name} ({VARIANTS[name].name}) in "
            f"htmnet.models.variants, but the job chooses {', '.join(wrong)}; make the row's file in sweeps/ "
            "and the variant agree"
        )
