"""The scaling study: what more training steps buy on the shared real frames and the synthetic test split.

    PYTHONPATH=src python scripts/scaling_study.py RUN_DIR [RUN_DIR ...] [--shared DIR]
                                                   [--png docs/scaling.png] [--json docs/scaling.json]

Each ``RUN_DIR`` is a ``train.py`` run folder (``hydra.run.dir=``) or one of its checkpoints (an
epoch's ``.ckpt``: a point of a run's way, without test metrics). A finished run (its
``metrics.json``) gives one point: the checkpoint it tested (the best by val/rmse), its optimisation
steps (the checkpoint's ``global_step``), the synthetic test RMSE, and the real-frame figures of that
checkpoint — mean object-mask RMSE and MAE and the kept-reading RMSE over the shared real frames at
native resolution, as ``scripts/real_frames.py`` prints them (:mod:`htmnet.app.real_eval`). A run
still training gives its ``last.ckpt`` as a point marked "mid-run" (real frames only; its
learning-rate schedule has not finished). The figures go to ``--json`` (a checkpoint already scored
there, same file and modification time, is not scored again; the points there of runs not given
this time are kept, so the study grows over sessions whose run folders are gone) with each run's
command-line overrides, and the plot against steps to ``--png``.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import torch
import yaml

from htmnet.app.real_eval import evaluate_frames, mean_figures, shared_frames
from htmnet.infer.completer import DepthCompleter
from htmnet.models.checkpoint import read_checkpoint

REPO = Path(__file__).resolve().parents[1]
REAL_FIGURES = {"rmse": "real frames: object RMSE", "mae": "real frames: object MAE",
                "kept_rmse": "real frames: kept-reading RMSE"}
"""The real-frame figures plotted (htmnet.app.real_eval.frame_figures) and their legend labels."""


def run_checkpoint(run_dir: Path) -> tuple[Path | None, dict | None]:
    """The checkpoint a run folder's point is of and its ``metrics.json`` (None while it trains);
    a ``.ckpt`` given instead of a folder is its own point, without test metrics."""
    if run_dir.suffix == ".ckpt":
        return run_dir, None
    metrics_path = run_dir / "metrics.json"
    if metrics_path.is_file():
        metrics = json.loads(metrics_path.read_text())
        checkpoint = Path(metrics["checkpoint"]) if metrics.get("checkpoint") else None
        if checkpoint is not None and not checkpoint.is_absolute():
            checkpoint = run_dir / checkpoint
        return checkpoint, metrics
    last = run_dir / "checkpoints" / "last.ckpt"
    return (last if last.is_file() else None), None


def score_point(run_dir: Path, frames: list, cached: dict[str, dict]) -> dict | None:
    """One point of the study for ``run_dir`` (None when it has no checkpoint yet)."""
    checkpoint, metrics = run_checkpoint(run_dir)
    if checkpoint is None or not checkpoint.is_file():
        return None
    folder = checkpoint.parent.parent if checkpoint.parent.name == "checkpoints" else run_dir
    # no machine paths in the JSON; a point scored mid-run is scored again once its run has tested it
    key = f"{folder.name}/{checkpoint.name}@{checkpoint.stat().st_mtime:.0f}{'+tested' if metrics else ''}"
    if key in cached:
        return cached[key]
    stored = read_checkpoint(checkpoint)
    config = stored["hyper_parameters"]["config"]
    started = folder / ".hydra" / "config.yaml"
    overrides_file = folder / ".hydra" / "overrides.yaml"
    overrides = yaml.safe_load(overrides_file.read_text()) if overrides_file.is_file() else None
    # a resumed run's .hydra/ is written again when it resumes: its wall clock is not known from the files;
    # its ckpt_path (a machine path) is kept out of the JSON
    resumed = any(str(o).startswith("ckpt_path=") for o in overrides or [])
    overrides = None if overrides is None else [o for o in overrides if not str(o).startswith("ckpt_path=")]
    point = {
        "key": key,
        "run": run_dir.name if run_dir.is_dir() else f"{folder.name}/{checkpoint.stem}",
        "overrides": overrides,
        "resumed": resumed,
        "checkpoint": checkpoint.name,
        "finished": metrics is not None,
        "steps": int(stored["global_step"]),
        "image_size": list(config["data"]["image_size"]),
        "num_train": config["data"].get("num_train"),
        "object_gate": bool(config["model"].get("object_gate", False)),
        "hours": (checkpoint.stat().st_mtime - started.stat().st_mtime) / 3600
        if started.is_file() and not resumed else None,
        "synthetic_test_rmse": metrics["metrics"]["rmse"] if metrics else None,
        "real": mean_figures(evaluate_frames(DepthCompleter.from_checkpoint(checkpoint), frames)),
        "frames": len(frames),
    }
    del stored
    return point


SCALE_OVERRIDES = ("data.num_train=", "experiment=", "hydra.run.dir=")
"""The overrides that only scale the default job (more scenes, so more steps) or place its run."""


def recipe_changes(point: dict) -> list[str]:
    """The point's overrides that change the default job's recipe, beyond scaling it."""
    return [o for o in point.get("overrides") or [] if not o.startswith(SCALE_OVERRIDES)]


def plot(points: list[dict], png: Path) -> None:
    """Real-frame figures and the synthetic test RMSE (mm) against steps, log-scaled steps: the
    default job's recipe joined by lines (solid: with the object gate, the default since
    2026-12-23; dotted, hollow: the runs before it), runs that change it as separate labelled markers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(9, 4.4), dpi=110)
    points = sorted(points, key=lambda p: p["steps"])
    scaled = [p for p in points if not recipe_changes(p) and p.get("object_gate", False)]
    before_gate = [p for p in points if not recipe_changes(p) and not p.get("object_gate", False)]
    changed = [p for p in points if recipe_changes(p)]
    finished = [p for p in scaled if p["synthetic_test_rmse"] is not None]
    finished_before_gate = [p for p in before_gate if p["synthetic_test_rmse"] is not None]
    for figure_name, label in REAL_FIGURES.items():
        line, = axis.plot([p["steps"] for p in scaled], [1000 * p["real"]["model"][figure_name] for p in scaled],
                          "o-", label=label)
        axis.plot([p["steps"] for p in before_gate], [1000 * p["real"]["model"][figure_name] for p in before_gate],
                  "o:", color=line.get_color(), markerfacecolor="none")
        axis.plot([p["steps"] for p in changed], [1000 * p["real"]["model"][figure_name] for p in changed], "x",
                  color=line.get_color(), markersize=8)
    test_line, = axis.plot([p["steps"] for p in finished], [1000 * p["synthetic_test_rmse"] for p in finished],
                           "s--", label="synthetic test RMSE")
    axis.plot([p["steps"] for p in finished_before_gate],
              [1000 * p["synthetic_test_rmse"] for p in finished_before_gate], "s:",
              color=test_line.get_color(), markerfacecolor="none", label="dotted, hollow: before the object gate")
    changed_tested = [p for p in changed if p["synthetic_test_rmse"] is not None]
    axis.plot([p["steps"] for p in changed_tested], [1000 * p["synthetic_test_rmse"] for p in changed_tested], "x",
              color=test_line.get_color(), markersize=8)
    for p in scaled + changed:  # each run by its name (its recipe changes: the table) at its object RMSE
        axis.annotate(p["run"], (p["steps"], 1000 * p["real"]["model"]["rmse"]), textcoords="offset points",
                      xytext=(4, -9), fontsize=6, color="dimgrey")
    if points:
        inpaint = points[0]["real"]["inpaint"]["rmse"]
        axis.axhline(1000 * inpaint, color="grey", linestyle=":", label="real frames: inpaint baseline RMSE")
    for p in points:
        if not p["finished"]:
            axis.annotate("mid-run", (p["steps"], 1000 * p["real"]["model"]["rmse"]), textcoords="offset points",
                          xytext=(4, 6), fontsize=7)
    axis.set_xscale("log")
    axis.set_xlabel("optimisation steps (batch 8)")
    axis.set_ylabel("error (mm)")
    axis.set_title(
        f"HTMNet default job: error against steps ({points[0]['frames'] if points else 0} shared real frames)",
        fontsize=9,
    )
    axis.grid(True, which="both", alpha=0.3)
    axis.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    figure.tight_layout()
    figure.savefig(png)


def format_points(points: list[dict]) -> str:
    """Markdown table of the points, figures in millimetres."""
    lines = [
        "| run | object gate | recipe changes | steps | size | scenes | hours | real RMSE | real MAE | kept RMSE | "
        "kept within 1 cm | synthetic test RMSE |",
        "|---|---|---|---:|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for p in sorted(points, key=lambda p: p["steps"]):
        real = p["real"]["model"]
        test = "pending" if p["synthetic_test_rmse"] is None else f"{1000 * p['synthetic_test_rmse']:.1f}"
        hours = "-" if p["hours"] is None else f"{p['hours']:.2f}"
        lines.append(
            f"| {p['run']}{'' if p['finished'] else ' (mid-run)'} | {'yes' if p.get('object_gate') else 'no'} | "
            f"{' '.join(recipe_changes(p)) or '-'} | "
            f"{p['steps']} | {p['image_size'][0]}x{p['image_size'][1]} | {p['num_train']} | {hours} | "
            f"{1000 * real['rmse']:.1f} | {1000 * real['mae']:.1f} | {1000 * real['kept_rmse']:.1f} | "
            f"{100 * real['kept_1cm']:.1f}% | {test} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="train.py run folders or .ckpt files")
    parser.add_argument(
        "--shared", type=Path, default=Path(os.environ.get("HTMNET_SHARED_DATA", REPO.parent / "shared" / "data"))
    )
    parser.add_argument("--png", type=Path, default=REPO / "docs" / "scaling.png")
    parser.add_argument("--json", type=Path, default=REPO / "docs" / "scaling.json")
    args = parser.parse_args(argv)
    frames = shared_frames(args.shared)
    if not frames:
        print(f"error: no shared real frames under {args.shared} (set --shared or HTMNET_SHARED_DATA)", file=sys.stderr)
        return 2
    cached = {p["key"]: p for p in json.loads(args.json.read_text())["points"]} if args.json.is_file() else {}
    torch.set_grad_enabled(False)
    scored = {run: score_point(run, frames, cached) for run in args.runs}
    given = {point["run"] for point in scored.values() if point is not None}
    # run folders need not outlive a session: the points of runs not given this time are kept
    points = [point for point in cached.values() if point["run"] not in given]
    points += [point for point in scored.values() if point is not None]
    pending = [run.name for run, point in scored.items() if point is None]
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"points": points, "pending": pending}, indent=1) + "\n")
    plot(points, args.png)
    print(format_points(points))
    if pending:
        print(f"pending (no checkpoint yet): {', '.join(pending)}")
    print(f"written: {args.json}, {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
