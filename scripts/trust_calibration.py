"""How well a checkpoint's trust is calibrated: reliability tables and a reliability-diagram PNG.

    PYTHONPATH=src python scripts/trust_calibration.py CKPT [--shared ../shared/data]
        [--synthetic 64] [--bins 10] [--out docs/figures/trust_calibration.png]

The trust ``t`` of a reading (``DepthCompleter.complete(..., return_trust=True)``) is meant as
the probability that the reading is right: within ``loss.trust_tolerance * z^2`` (default 1 cm
at 1 m, :func:`htmnet.train.losses.trust_target`) of the ground truth. This bins the judged
readings (inside the trained depth range, with ground truth) by ``t`` and prints, per bin, the
readings, their mean trust and the share right, with the expected calibration error, for
three sources: ``--synthetic`` test frames of the built-in scenes (drawn with the checkpoint's
stored data settings, the test split's seeds), the shared ClearGrasp D435 frames and the shared
ClearPose L515 frame, each at native resolution (:mod:`htmnet.app.trust_calibration`).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from hydra.utils import instantiate

from htmnet.app.real_eval import dataset_frames, shared_frames
from htmnet.app.trust_calibration import format_reliability, frame_trust, reliability, reliability_diagram
from htmnet.infer.completer import DepthCompleter
from htmnet.train.losses import DepthCompletionLoss

REPO = Path(__file__).resolve().parents[1]


def pooled_reliability(completer: DepthCompleter, tolerance: float, frames, bins: int):
    """The reliability of the judged readings of all ``(name, rgb, raw, gt, mask)`` frames together."""
    trusts, rights = [], []
    for _, rgb, raw, gt, _ in frames:
        trust, right, judged = frame_trust(completer, tolerance, rgb, raw, gt)
        trusts.append(trust[judged])
        rights.append(right[judged])
    return reliability(np.concatenate(trusts), np.concatenate(rights), bins)


def synthetic_test(completer: DepthCompleter, count: int):
    """``count`` frames of the built-in scenes' test split: drawn as the checkpoint's training data
    was (its stored ``data`` settings) when it was trained on them, else with the default ones."""
    data = completer.trained_data or {}
    if not str(data.get("_target_", "")).endswith("SyntheticDataModule"):
        data = {"_target_": "htmnet.data.synthetic.SyntheticDataModule", "image_size": list(completer.image_size),
                "depth_min": completer.depth_min, "depth_max": completer.depth_max}
    return instantiate({**data, "num_test": count, "num_workers": 0}).dataset("test")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("ckpt", type=Path)
    parser.add_argument("--shared", type=Path, default=REPO.parent / "shared" / "data")
    parser.add_argument("--synthetic", type=int, default=64, help="synthetic test frames (0: none)")
    parser.add_argument("--bins", type=int, default=10)
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "figures" / "trust_calibration.png")
    args = parser.parse_args(argv)
    completer = DepthCompleter.from_checkpoint(args.ckpt)
    if not hasattr(completer.net, "completion_and_trust"):
        parser.error(f"{args.ckpt}: its network ({type(completer.net).__name__}) has no trust to calibrate; "
                     "use a checkpoint of the default model=sensor_merge")
    tolerance = DepthCompletionLoss().trust_tolerance
    sources = {}
    if args.synthetic > 0:
        sources[f"synthetic ({args.synthetic} test frames)"] = list(
            dataset_frames(synthetic_test(completer, args.synthetic))
        )
    real = shared_frames(args.shared)
    for prefix, label in (("cleargrasp/", "ClearGrasp D435"), ("clearpose/", "ClearPose L515")):
        frames = [frame for frame in real if frame[0].startswith(prefix)]
        if frames:
            sources[f"{label} ({len(frames)} frame{'s' * (len(frames) > 1)})"] = frames
    tables = {name: pooled_reliability(completer, tolerance, frames, args.bins) for name, frames in sources.items()}
    for name, table in tables.items():
        print(format_reliability(name, table) + "\n")
    path = reliability_diagram(
        tables,
        args.out,
        f"trust calibration of {args.ckpt.name} "
        f"(right: within {tolerance * 100:g} cm x (z / 1 m)^2, at least 1 mm, of the ground truth)",
    )
    print(f"reliability diagram written to {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
