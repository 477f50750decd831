"""Evaluation on real frames at their native resolution: ``python eval.py ... native=true``.

``eval.py`` on its own tests a network the way it was trained, on maps resized to the working
size. A user's camera frame is not resized: :class:`htmnet.infer.completer.DepthCompleter` (what
``predict.py`` runs) prepares it, completes it and brings the result back to the frame's own
resolution. This module scores exactly that output, frame by frame, beside the two references
every real frame has:

* ``raw``: the sensor reading as it is (holes stay 0 and count as errors);
* ``inpaint``: OpenCV inpainting (Telea, radius 5, in millimetres) of the holes and of the
  ground-truth object mask (:class:`htmnet.models.InpaintBaseline`), given both;
* ``model``: the checkpoint's completion, given the RGB and the raw reading only.

For a network that merges the readings back by a trust (``model=sensor_merge``),
``evaluate_frames(..., split=True)`` adds two rows that tell the completion's share of the
``model`` error from the trust's: ``completion``, the network's completion alone (a trust of 0
everywhere), and ``best select``, per pixel the reading or the completion, whichever the ground
truth says is nearer (:func:`best_select_output`): the output of a perfect trust under the
``select`` merge. Where ``best select`` misses a bar, no trust reaches it with this completion and
that merge.

The figures (:func:`frame_figures`) are RMSE, MAE and REL over the object-mask pixels with valid
ground truth, and three of the kept readings, the sensor's valid readings off the objects (what
a completion should leave as they are): ``kept_rmse``, their RMSE against the ground truth (the
``raw`` row's is the sensor's own), ``kept_change``, the RMSE of the output against the reading
itself, and ``kept_1cm``, the share of them the output returns within 1 cm of the reading. Each
is computed per frame at native resolution; the ``mean`` row averages the frames. The readings
are read as the sensor gave them, at any depth: the loader's depth range is opened for this.

No shared frame shows mildly transparent objects (plastic containers, thick glass), which a stereo
camera reads on most of their pixels a few centimetres behind the surface instead of losing them.
:func:`plastic_frames` makes a stand-in from the D435 frames: their object readings redrawn by the
built-in scenes' model of such an object (:func:`read_as_plastic`), the colour image and the rest
of the frame as they are. It checks that a model corrects readings that exist on an object
without lifting it off them; it does not show a model plastic's look. Nor does any show a room
metres behind the table: :func:`far_wall_frames` puts a wall there in place of what lies above
the objects.
"""
from __future__ import annotations

import logging
import math
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, open_dict

from htmnet.core.errors import UserInputError
from htmnet.core.files import write_new_json
from htmnet.data.io import read_depth_png, read_label_map, read_rgb
from htmnet.data.synthetic.sensor import random_field
from htmnet.models.baselines import InpaintBaseline

log = logging.getLogger("htmnet")

FIGURES = ("rmse", "mae", "rel", "kept_rmse", "kept_change", "kept_1cm")
KEPT_TOLERANCE_M = 0.01
"""``kept_1cm``'s tolerance: a kept reading returned within this many metres of itself counts as kept."""
KEPT_SHARE_BAR = 0.95
"""Issue 22's bar on ``kept_1cm``: the least share of a frame's readings off the objects kept within the tolerance."""


def frame_figures(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray, raw: np.ndarray) -> dict[str, float]:
    """RMSE / MAE / REL of ``pred`` on ``mask`` pixels with ``gt > 0``; on the kept readings (off
    ``mask``, ``raw > 0``): ``kept_rmse`` against ``gt`` (where ``gt > 0``), ``kept_change``, the
    RMSE of ``pred - raw``, and ``kept_1cm``, the share with ``|pred - raw| <=``
    :data:`KEPT_TOLERANCE_M`. Metres (the share in [0, 1]); NaN where a region is empty."""
    on_object = mask & (gt > 0)
    readings = ~mask & (raw > 0)
    kept = readings & (gt > 0)
    error = pred.astype(np.float64) - gt
    change = pred[readings].astype(np.float64) - raw[readings]
    figures = dict.fromkeys(FIGURES, math.nan)
    if on_object.any():
        figures["rmse"] = float(np.sqrt(np.mean(error[on_object] ** 2)))
        figures["mae"] = float(np.mean(np.abs(error[on_object])))
        figures["rel"] = float(np.mean(np.abs(error[on_object]) / gt[on_object]))
    if kept.any():
        figures["kept_rmse"] = float(np.sqrt(np.mean(error[kept] ** 2)))
    if readings.any():
        figures["kept_change"] = float(np.sqrt(np.mean(change ** 2)))
        figures["kept_1cm"] = float(np.mean(np.abs(change) <= KEPT_TOLERANCE_M))
    return figures


def dataset_frames(dataset) -> Iterator[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """``(name, rgb uint8, raw, gt, mask)`` of every sample of a native-size dataset."""
    for index in range(len(dataset)):
        sample = dataset[index]
        rgb = (sample["rgb"].permute(1, 2, 0).numpy() * 255.0).round().astype(np.uint8)
        yield sample["name"], rgb, sample["depth"][0].numpy(), sample["depth_gt"][0].numpy(), sample["mask"][0].numpy()


def clearpose_folder_frames(root: str | Path) -> Iterator[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """The frames of a folder in ClearPose's layout read without its ``metadata.mat`` (which
    the shared sample lacks; native evaluation needs no intrinsics): ``set*/scene*/NNNNNN-*.png``,
    depth in millimetres, the object mask = label > 0."""
    for color in sorted(Path(root).glob("set*/scene*/*-color.png")):
        stem = str(color)[: -len("-color.png")]
        raw = read_depth_png(stem + "-depth.png", 1000.0)
        gt = read_depth_png(stem + "-depth_true.png", 1000.0)
        yield (f"{color.parent.parent.name}/{color.parent.name}/{color.name[:6]}", read_rgb(color), raw, gt,
               read_label_map(stem + "-label.png") > 0)


def shared_frames(shared: str | Path) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """The shared real frames with ground truth under ``shared`` (``../shared/data``): the
    ClearGrasp real-val D435 frames (``cleargrasp/...``, through the ClearGrasp loader, every
    reading kept) and the ClearPose L515 frame (``clearpose/...``); a missing sample is left out."""
    from htmnet.data.cleargrasp import ClearGraspDataset

    shared = Path(shared)
    frames = []
    if (shared / "cleargrasp-sample").is_dir():
        dataset = ClearGraspDataset(shared / "cleargrasp-sample", "real-val", image_size=None, depth_min=0.0,
                                    depth_max=math.inf)
        frames += [("cleargrasp/" + frame[0], *frame[1:]) for frame in dataset_frames(dataset)]
    if (shared / "clearpose-sample").is_dir():
        frames += [
            ("clearpose/" + frame[0], *frame[1:]) for frame in clearpose_folder_frames(shared / "clearpose-sample")
        ]
    return frames


PLASTIC_READ_BEHIND_M = (0.005, 0.03)
"""How far behind its surface a stereo pair reads a mildly transparent object (uniform per object), as
the built-in scenes draw it (``data.mild_transparent_prob``; ``shared/spec/sim-to-real.md``)."""
PLASTIC_MISSING = (0.12, 0.6)
"""The share of such an object's pixels with no reading (uniform per object), as the built-in scenes draw it."""
PLASTIC_NOISE_AT_1M = (0.0015, 0.005)
"""The reading's noise sigma at 1 m, metres, growing with depth squared (the built-in scenes' ``depth_noise_mm``)."""


def read_as_plastic(raw: np.ndarray, gt: np.ndarray, mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``raw`` (H, W) metres with its readings on ``mask`` redrawn as a stereo pair reads a mildly
    transparent object there, by the built-in scenes' model (:mod:`htmnet.data.synthetic.sensor`):
    per connected piece of the mask, a distance ``b`` (:data:`PLASTIC_READ_BEHIND_M`) and a share
    of holes (:data:`PLASTIC_MISSING`); each pixel reads ``gt + b * (0.6 + 0.8 f)``, ``f`` a field
    smooth over an eighth of the width, plus noise ``sigma z^2`` (one sigma per frame,
    :data:`PLASTIC_NOISE_AT_1M`) rounded to the millimetre, except where a second smooth field
    lies under the piece's share of holes, and where ``gt`` has no depth. Off the mask the
    frame's readings are returned as they are. Float32."""
    height, width = raw.shape
    pieces, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    behind = rng.uniform(*PLASTIC_READ_BEHIND_M, pieces).astype(np.float32)
    missing = rng.uniform(*PLASTIC_MISSING, pieces).astype(np.float32)
    through = random_field(rng, height, width, max(2, width // 8))
    holes = random_field(rng, height, width, max(2, width * 12 // 128)) < missing[labels]
    sigma = rng.uniform(*PLASTIC_NOISE_AT_1M)
    sensed = gt + behind[labels] * (0.6 + 0.8 * through)
    sensed = np.round((sensed + sigma * sensed ** 2 * rng.standard_normal(sensed.shape)) * 1000.0) / 1000.0
    on_object = mask.astype(bool)
    read = on_object & ~holes & (gt > 0)
    return np.where(on_object, np.where(read, sensed, 0.0), raw).astype(np.float32)


def plastic_frames(frames, seed: int = 0) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """The stereo (D435, ``cleargrasp/...``) frames of ``frames`` with their object readings as
    :func:`read_as_plastic` draws them, named ``<name>+plastic``; the same draws for the same
    ``seed`` and frame order."""
    stereo = [frame for frame in frames if frame[0].startswith("cleargrasp/")]
    return [(f"{name}+plastic", rgb, read_as_plastic(raw, gt, mask, np.random.default_rng([seed, index])), gt, mask)
            for index, (name, rgb, raw, gt, mask) in enumerate(stereo)]


def far_wall_frames(frames, distance_m: float, margin: float = 0.02):
    """``frames`` with a wall ``distance_m`` away in place of what lies above their objects: the
    readings and the ground truth off the object mask, in the rows above its top row less
    ``margin`` of the height, set to ``distance_m`` (holes stay holes); named ``<name>+wall<D>m``.
    A stand-in for a frame whose room lies metres behind the table, which no shared frame has."""
    walled = []
    for name, rgb, raw, gt, mask in frames:
        rows = np.flatnonzero(mask.any(axis=1))
        top = max(0, int(rows[0] - margin * mask.shape[0])) if rows.size else mask.shape[0]
        wall = np.zeros(mask.shape, bool)
        wall[:top] = ~mask[:top].astype(bool)
        depth = np.float32(distance_m)
        walled.append((f"{name}+wall{distance_m:g}m", rgb, np.where(wall & (raw > 0), depth, raw).astype(np.float32),
                       np.where(wall & (gt > 0), depth, gt).astype(np.float32), mask))
    return walled


def best_select_output(completion: np.ndarray, raw: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Per pixel the reading (``raw > 0``) or the ``completion``, whichever lies nearer ``gt``
    (the reading on a tie, and where there is no ground truth to judge it, ``gt <= 0``); the
    completion in the holes. Metres, float32."""
    read = raw > 0
    nearer = np.abs(raw - gt) <= np.abs(completion - gt)
    return np.where(read & (nearer | ~(gt > 0)), raw, completion).astype(np.float32)


def evaluate_frames(completer, frames, inpaint: InpaintBaseline | None = None, split: bool = False,
                    holes_filled: bool = False) -> list[dict]:
    """One record per ``(name, rgb, raw, gt, mask)`` frame: name, size and the figures of each
    method (``model`` only with a ``completer``; with ``split`` and a completer whose network has a
    trust, also ``completion`` and ``best select``, see the module docstring; with ``holes_filled``,
    also ``holes filled``: the inpainting of the reading's holes alone, every reading kept, the
    reference of frames whose object readings are close to right, such as :func:`plastic_frames`)."""
    inpaint = inpaint or InpaintBaseline("telea", 5)
    records = []
    for name, rgb, raw, gt, mask in frames:
        depth_t = torch.from_numpy(raw)[None, None]
        mask_t = torch.from_numpy(mask)[None, None]
        no_rgb = torch.zeros(1, 3, *raw.shape)
        outputs = {"raw": raw, "inpaint": inpaint(no_rgb, depth_t, mask_t)[0, 0].numpy()}
        if holes_filled:
            outputs["holes filled"] = inpaint(no_rgb, depth_t)[0, 0].numpy()
        if completer is not None:
            completed = completer.complete(rgb, raw, return_trust=True)
            outputs["model"] = completed.depth
            if split and completed.completion is not None:
                outputs["completion"] = completed.completion
                outputs["best select"] = best_select_output(completed.completion, raw, gt)
        records.append(
            {
                "name": name,
                "size": list(raw.shape),
                "figures": {method: frame_figures(pred, gt, mask, raw) for method, pred in outputs.items()},
            }
        )
    return records


def mean_figures(records: list[dict]) -> dict[str, dict[str, float]]:
    """The per-frame figures averaged over the frames (NaN entries left out)."""
    methods = records[0]["figures"].keys()
    means = {}
    for method in methods:
        values = {name: [r["figures"][method][name] for r in records] for name in FIGURES}
        means[method] = {
            name: float(np.nanmean(v)) if not all(map(math.isnan, v)) else math.nan for name, v in values.items()
        }
    return means


def format_table(records: list[dict]) -> str:
    """Markdown table: one row per frame and method, then the means; figures in metres, the
    share of kept readings within 1 cm in percent."""
    lines = [
        "| frame | method | RMSE | MAE | REL | kept RMSE | kept change | kept within 1 cm |",
        "|---|---|---|---|---|---|---|---|",
    ]
    rows = [(r["name"], r["figures"]) for r in records] + [("mean", mean_figures(records))]
    for name, figures in rows:
        for method, values in figures.items():
            cells = " | ".join(f"{values[f]:.1%}" if f == "kept_1cm" else f"{values[f]:.4f}" for f in FIGURES)
            lines.append(f"| {name} | {method} | {cells} |")
    return "\n".join(lines)


def kept_bar_met(records: list[dict], method: str = "model") -> bool:
    """Whether ``method`` keeps the readings off the objects on every frame as issue 22 asks: at least
    95% of them within :data:`KEPT_TOLERANCE_M` of the reading, and their RMSE against the ground truth
    no more than :data:`KEPT_TOLERANCE_M` above the raw reading's (frames without such readings pass)."""
    for record in records:
        figures, raw = record["figures"][method], record["figures"]["raw"]
        if figures["kept_1cm"] < KEPT_SHARE_BAR or figures["kept_rmse"] > raw["kept_rmse"] + KEPT_TOLERANCE_M:
            return False
    return True


def format_runs_table(records_by_run: dict[str, list[dict]], method: str = "model") -> str:
    """Markdown table comparing several checkpoints (seeds of one recipe, or recipes) on the same frames:
    per run the mean object RMSE / MAE in mm, each frame's object RMSE / MAE in m, the least share of
    readings kept within 1 cm and whether every frame meets the kept bar (:func:`kept_bar_met`); then
    the mean over the runs and, with two or more, the range (the least and the largest value of each)."""
    names = [record["name"] for record in next(iter(records_by_run.values()))]
    lines = ["| run | mean RMSE / MAE (mm) | " + " | ".join(names) + " | least kept within 1 cm | kept bar |",
             "|---|---|" + "---|" * len(names) + "---|---|"]
    table = {}
    for run, records in records_by_run.items():
        if [record["name"] for record in records] != names:
            raise UserInputError(f"format_runs_table: {run} was scored on other frames than the first run")
        means = mean_figures(records)[method]
        table[run] = (
            [1000 * means["rmse"], 1000 * means["mae"]]
            + [record["figures"][method][f] for record in records for f in ("rmse", "mae")]
            + [min(record["figures"][method]["kept_1cm"] for record in records)]
        )
        bar = "met" if kept_bar_met(records, method) else "missed"
        lines.append(f"| {run} | " + _runs_cells(table[run]) + f" | {bar} |")
    values = np.array(list(table.values()))
    summaries = {f"mean of {len(table)}": values.mean(axis=0)}
    if len(table) > 1:
        summaries["least"], summaries["largest"] = values.min(axis=0), values.max(axis=0)
    for label, row in summaries.items():
        lines.append(f"| {label} | " + _runs_cells(row) + " | |")
    return "\n".join(lines)


def _runs_cells(row) -> str:
    """The cells of one row of :func:`format_runs_table` from its flat list of values."""
    frames = [f"{row[i]:.4f} / {row[i + 1]:.4f}" for i in range(2, len(row) - 1, 2)]
    return " | ".join([f"{row[0]:.1f} / {row[1]:.1f}", *frames, f"{row[-1]:.1%}"])


def evaluate_native(cfg: DictConfig) -> dict[str, float]:
    """``eval.py native=true``: the rows above for ``data``'s test split (with ``split=true`` also
    ``completion`` and ``best select``); writes ``real_frames.json``.

    File datasets are read at each frame's native size (``data.image_size`` is ignored); the
    built-in scenes at their rendered size. Without ``ckpt_path`` only raw and inpaint are scored.
    """
    from htmnet.infer.completer import DepthCompleter

    if "root" in cfg.data:  # a dataset of files: every frame at its own size, its readings at any depth
        with open_dict(cfg):
            cfg.data.image_size = None
            cfg.data.depth_min = 0.0
            cfg.data.depth_max = math.inf
    dataset = instantiate(cfg.data).dataset("test")
    if len(dataset) == 0:
        raise UserInputError("data: the test split has no frame; check data.root and data.split")
    completer = None
    if cfg.ckpt_path is not None:
        completer = DepthCompleter.from_checkpoint(cfg.ckpt_path, device=cfg.get("device", "cpu"),
                                                   merge=cfg.get("merge"))
    records = evaluate_frames(completer, dataset_frames(dataset), split=bool(cfg.get("split", False)))
    print(format_table(records))
    means = mean_figures(records)
    record = {
        "task": cfg.task_name,
        "data": cfg.data.get("_target_", "").rsplit(".", 1)[-1],
        "split": cfg.data.get("split"),
        "checkpoint": None if cfg.ckpt_path is None else str(cfg.ckpt_path),
        "frames": records,
        "mean": means,
    }
    path = write_new_json(Path(cfg.paths.output_dir), "real_frames", record)
    log.info("native-resolution figures written to %s", path)
    return means["model" if completer is not None else "inpaint"]
