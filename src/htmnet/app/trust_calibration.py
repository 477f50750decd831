"""Is the trust a probability? The calibration of a checkpoint's trust in the sensor's readings.

A network with a trust (the default job's :class:`htmnet.models.SensorMergeNet`) gives every
reading a trust ``t`` in [0, 1] (``DepthCompleter.complete(..., return_trust=True)``,
``predict.py``'s ``<stem>_trust.png``). It is trained as the probability that the reading is
right: within the sensor's noise of the true surface, ``max(tolerance * z^2, 1 mm)``
(:func:`htmnet.train.losses.trust_target`, ``loss.trust_tolerance``: 1 cm at 1 m). Calibrated
means: of the readings given ``t`` near 0.8, 80% are right.

* :func:`frame_trust`: one frame's trust at native resolution and, on its judged readings
  (inside the trained range, with ground truth), whether each is right;
* :func:`reliability`: the judged readings binned by trust, each bin's count, mean trust and
  share right, and the expected calibration error (the count-weighted mean of
  ``|share right - mean trust|``);
* :func:`format_reliability` (a Markdown table) and :func:`reliability_diagram` (a PNG: share
  right against mean trust per bin, the diagonal is perfect calibration).

``scripts/trust_calibration.py`` runs them on synthetic test frames and the shared real frames.
"""
from __future__ import annotations

import dataclasses
import importlib.util
import io
from pathlib import Path

import numpy as np
import torch

from htmnet.core.errors import UserInputError
from htmnet.core.files import atomic_write_bytes
from htmnet.data.preprocess import valid_depth
from htmnet.train.losses import trust_target


@dataclasses.dataclass(frozen=True)
class Reliability:
    """Judged readings binned by their trust: bin ``i`` holds ``edges[i] <= t < edges[i + 1]``
    (the last bin includes 1). ``mean_trust`` and ``share_right`` are NaN in an empty bin."""

    edges: np.ndarray
    count: np.ndarray
    mean_trust: np.ndarray
    share_right: np.ndarray

    @property
    def expected_calibration_error(self) -> float:
        """``sum_i count_i * |share_right_i - mean_trust_i| / sum_i count_i`` (NaN without readings)."""
        filled = self.count > 0
        if not filled.any():
            return float("nan")
        gap = np.abs(self.share_right[filled] - self.mean_trust[filled])
        return float(np.sum(self.count[filled] * gap) / self.count[filled].sum())


def reliability(trust: np.ndarray, right: np.ndarray, bins: int = 10) -> Reliability:
    """Bin the readings' ``trust`` (any shape, values in [0, 1]) into ``bins`` equal bins, with
    ``right`` (bool, same shape) saying which readings were right."""
    trust = np.asarray(trust, dtype=np.float64).ravel()
    right = np.asarray(right, dtype=bool).ravel()
    if trust.shape != right.shape:
        raise ValueError(f"reliability: trust has {trust.size} values but right has {right.size}")
    index = np.clip((trust * bins).astype(np.int64), 0, bins - 1)
    count = np.bincount(index, minlength=bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_trust = np.bincount(index, weights=trust, minlength=bins) / count
        share_right = np.bincount(index, weights=right.astype(np.float64), minlength=bins) / count
    return Reliability(np.linspace(0.0, 1.0, bins + 1), count, mean_trust, share_right)


def frame_trust(completer, tolerance: float, rgb: np.ndarray, raw: np.ndarray, gt: np.ndarray):
    """``(trust, right, judged)`` of one frame at its native size, or ``None`` for a network
    without a trust. ``judged``: readings inside the checkpoint's trained range with ground truth
    (``gt >= 1 cm``); ``right``: those within the sensor's noise of it (``tolerance`` at 1 m)."""
    trust = completer.complete(rgb, raw, return_trust=True).trust
    if trust is None:
        return None
    reading = np.where(valid_depth(raw, completer.depth_min, completer.depth_max), raw, np.float32(0))
    gt_t = torch.from_numpy(np.ascontiguousarray(gt, dtype=np.float32))[None, None]
    right, judged = (m[0, 0].numpy() for m in trust_target(torch.from_numpy(reading)[None, None], gt_t,
                                                            torch.isfinite(gt_t) & (gt_t >= 0.01), tolerance))
    return trust, right, judged


def format_reliability(name: str, table: Reliability) -> str:
    """A Markdown table of ``table``'s filled bins, headed by ``name`` and its calibration error."""
    lines = [f"{name}: {int(table.count.sum())} judged readings, expected calibration error "
             f"{table.expected_calibration_error:.3f}",
             "| trust bin | readings | mean trust | share right |", "|---|---|---|---|"]
    for i in np.flatnonzero(table.count):
        lines.append(f"| {table.edges[i]:.1f}-{table.edges[i + 1]:.1f} | {table.count[i]} | "
                     f"{table.mean_trust[i]:.3f} | {table.share_right[i]:.3f} |")
    return "\n".join(lines)


def reliability_diagram(tables: dict[str, Reliability], path: str | Path, title: str = "") -> Path:
    """Write a reliability diagram PNG: one panel per table, the share of right readings per trust
    bin as bars over the diagonal, the readings per bin (log scale) below."""
    if importlib.util.find_spec("matplotlib") is None:
        raise UserInputError(
            "the reliability diagram needs matplotlib: pip install -e \".[figures]\" (dev includes it)"
        )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(
        2,
        len(tables),
        figsize=(3.6 * len(tables), 5.2),
        squeeze=False,
        gridspec_kw={"height_ratios": [3, 1]},
        sharex=True,
    )
    for column, (name, table) in enumerate(tables.items()):
        width = np.diff(table.edges)
        centres = table.edges[:-1] + width / 2
        top, bottom = axes[0, column], axes[1, column]
        top.bar(centres, np.nan_to_num(table.share_right), width=width * 0.9, color="tab:blue", label="share right")
        top.plot([0, 1], [0, 1], "k--", linewidth=1, label="calibrated")
        top.plot(table.mean_trust, table.share_right, "o", color="tab:orange", markersize=4, label="mean trust")
        top.set(xlim=(0, 1), ylim=(0, 1), title=f"{name}\nECE {table.expected_calibration_error:.3f}")
        bottom.bar(centres, np.maximum(table.count, 0.5), width=width * 0.9, color="tab:gray", log=True)
        bottom.set(xlabel="trust t", ylim=(0.5, None))
        if column == 0:
            top.set_ylabel("share of readings right")
            bottom.set_ylabel("readings")
            top.legend(loc="upper left", fontsize=7)
    if title:
        figure.suptitle(title, fontsize=9)
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110)
    plt.close(figure)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, buffer.getvalue())
    return path
