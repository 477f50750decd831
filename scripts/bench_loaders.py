"""Frames per second of the real-dataset loaders, against what training consumes.

ClearGrasp runs on the real sample frames in shared/data (real-val d435 at 1280x720 and
synthetic-val at 1920x1080); TransCG and STD run on frames written to a temporary folder in
their exact layouts at 1280x720 (tests/helpers/fixtures.py). Each loader is timed in one process
(``dataset[i]``, files read and decoded, resized to the working size, tensors built), with and
without the train-time augmentation, and compared with the consumption of a training step.

    python -m scripts.bench_loaders [--image-size 240 320] [--frames 40]   (from the repository root)
"""
from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from htmnet.data.cleargrasp import ClearGraspDataset
from htmnet.data.real import FrameDataset
from htmnet.data.std import STDDataset
from htmnet.data.transcg import TransCGDataset
from htmnet.data.transforms import Augmentation, transcg_augmentation
from tests.helpers.fixtures import write_std, write_transcg

REPO_ROOT = Path(__file__).resolve().parents[1]

TRAINING_CONSUMPTION = {
    "training step at 240x320, batch 8, 2 CPU cores (python bench.py, README)": 0.97,
    "training step, one GPU (paper's setting)": 300.0,
}


def frames_per_second(dataset: FrameDataset, frames: int) -> float:
    dataset[0]
    start = time.perf_counter()
    for i in range(frames):
        dataset[i % len(dataset)]
    return frames / (time.perf_counter() - start)


def build_loaders(
    shared: Path, scratch: Path, image_size: tuple[int, int]
) -> dict[str, Callable[[Augmentation | None], FrameDataset]]:
    """Constructors ``augment -> dataset`` of each benchmarked loader."""
    loaders = {}
    sample = shared / "cleargrasp-sample"
    if sample.is_dir():
        loaders["ClearGrasp real-val (real files, 1280x720)"] = lambda augment: ClearGraspDataset(
            sample, "real-val", image_size=image_size, augment=augment)
        loaders["ClearGrasp synthetic-val (real files, 1920x1080)"] = lambda augment: ClearGraspDataset(
            sample, "synthetic-val", image_size=image_size, augment=augment)
    else:
        print(f"ClearGrasp sample frames not found at {sample} (set HTMNET_SHARED_DATA); skipping ClearGrasp")
    intrinsics = {"D435": np.array([[927.17, 0, 651.32], [0, 927.37, 349.62], [0, 0, 1]]),
                  "L515": np.array([[902.403, 0, 650.961], [0, 902.803, 365.441], [0, 0, 1]])}
    scenes = {1: ("train", "cluttered", [0, 1, 2], [0, 1, 2]), 2: ("test", "isolated", [0], [0])}
    transcg = write_transcg(scratch / "transcg", scenes, intrinsics, hw=(720, 1280))
    loaders["TransCG (fixture, 1280x720 uint16 PNG)"] = lambda augment: TransCGDataset(
        transcg.root, "train", image_size=image_size, augment=augment)
    write_std(scratch / "std", {"STD-CatKnown": ["train_0"]}, frames_per_scene=4, hw=(720, 1280), gt_hw=(360, 640))
    loaders["STD (fixture, 1280x720, gt 640x360, EXR)"] = lambda augment: STDDataset(
        scratch / "std", "catknown-train", image_size=image_size, augment=augment)
    return loaders


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--image-size", type=int, nargs=2, default=(240, 320), metavar=("H", "W"))
    parser.add_argument("--frames", type=int, default=40, help="frames timed per loader and setting")
    parser.add_argument("--shared-data", type=Path,
                        default=Path(os.environ.get("HTMNET_SHARED_DATA", REPO_ROOT.parent / "shared" / "data")))
    args = parser.parse_args()
    torch.manual_seed(0)
    image_size = tuple(args.image_size)
    print(f"loader throughput at {image_size[0]}x{image_size[1]}, one process, torch threads {torch.get_num_threads()}")
    with tempfile.TemporaryDirectory() as scratch:
        loaders = build_loaders(args.shared_data, Path(scratch), image_size)
        results = {}
        for name, make in loaders.items():
            results[name] = (frames_per_second(make(None), args.frames),
                             frames_per_second(make(transcg_augmentation()), args.frames))
    width = max(len(name) for name in results)
    print(f"{'loader':<{width}}  {'plain f/s':>9}  {'augmented f/s':>13}  {'ms/frame (aug)':>14}")
    for name, (plain, augmented) in results.items():
        print(f"{name:<{width}}  {plain:9.1f}  {augmented:13.1f}  {1000 / augmented:14.1f}")
    print("\nconsumption of training, for comparison:")
    slowest = min(augmented for _, augmented in results.values())
    for name, rate in TRAINING_CONSUMPTION.items():
        workers = math.ceil(rate / slowest)
        print(f"  {name}: ~{rate:g} img/s -> {workers} loader process(es) at the slowest loader's augmented rate"
              f" ({slowest:.1f} f/s each)")


if __name__ == "__main__":
    main()
