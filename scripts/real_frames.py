"""A checkpoint on every shared real frame, at native resolution: the README's real-frame table.

    PYTHONPATH=src python scripts/real_frames.py CKPT [--shared ../shared/data]

Scores the ClearGrasp real-val D435 frames (through the ClearGrasp loader, as
``eval.py data=cleargrasp ... native=true`` does) and the ClearPose L515 frame (read without the
``metadata.mat`` the sample lacks) with :mod:`htmnet.app.real_eval`: raw / inpaint / model rows per
frame and their means. For the camera frames without ground truth it prints how much the
completion changes the valid readings.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from htmnet.data.cleargrasp import ClearGraspDataset
from htmnet.data.io import read_depth_png, read_rgb
from htmnet.infer.completer import DepthCompleter
from htmnet.app.real_eval import clearpose_folder_frames, dataset_frames, evaluate_frames, format_table

REPO = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("ckpt", type=Path)
    parser.add_argument("--shared", type=Path, default=REPO.parent / "shared" / "data")
    args = parser.parse_args(argv)
    completer = DepthCompleter.from_checkpoint(args.ckpt)
    frames = []
    if (args.shared / "cleargrasp-sample").is_dir():
        dataset = ClearGraspDataset(args.shared / "cleargrasp-sample", "real-val", image_size=None)
        frames += [("cleargrasp/" + frame[0], *frame[1:]) for frame in dataset_frames(dataset)]
    if (args.shared / "clearpose-sample").is_dir():
        frames += [("clearpose/" + frame[0], *frame[1:]) for frame in clearpose_folder_frames(args.shared / "clearpose-sample")]
    print(format_table(evaluate_frames(completer, frames)))
    camera = args.shared / "camera-frames"
    for folder in sorted(p for p in camera.iterdir() if (p / "raw_depth.png").is_file()) if camera.is_dir() else []:
        raw = read_depth_png(folder / "raw_depth.png", 1000.0)
        out = completer.complete(read_rgb(next(folder.glob("rgb.*"))), raw)
        read = raw > 0
        change = 1000 * np.abs(out[read] - raw[read])
        print(f"{folder.name}: valid readings ({read.mean():.1%} of the pixels, {raw[read].min():.2f}-"
              f"{raw[read].max():.2f} m) changed by median {np.median(change):.1f} mm, 95th percentile "
              f"{np.percentile(change, 95):.1f} mm; completion {out.min():.2f}-{out.max():.2f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
