"""Peak memory of ``predict.py`` on a folder of frames: does it stream, or grow with the folder?

``python scripts/bench_predict_memory.py --ckpt CKPT [--frames 50 500] [--size 120 160] [--batch-size 4]``

Writes ``N`` frames (an RGB PNG and a uint16 depth PNG each, ``--size`` H W pixels) into a
temporary folder for every ``N`` of ``--frames``, runs ``predict.py`` on the folder in a fresh
process each time and prints that process's peak resident memory (``ru_maxrss``) and its wall
time. Streaming means the peak stays flat as ``N`` grows. ``CKPT`` is any ``train.py``
checkpoint, e.g. ``outputs/train/<run>/checkpoints/last.ckpt`` of ``python train.py debug=smoke``.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]


def write_frames(folder: Path, count: int, size: tuple[int, int]) -> None:
    rng = np.random.default_rng(0)
    folder.mkdir(parents=True)
    for number in range(count):
        cv2.imwrite(str(folder / f"{number:05d}-rgb.png"), rng.integers(0, 256, (*size, 3), dtype=np.uint8))
        cv2.imwrite(str(folder / f"{number:05d}-depth.png"), rng.integers(400, 1400, size).astype(np.uint16))


def peak_rss_of_predict(ckpt: Path, folder: Path, out_dir: Path, batch_size: int) -> tuple[float, float]:
    """(peak RSS in MiB, seconds) of one ``predict.py`` process on ``folder``."""
    code = (
        "import resource, runpy, sys\n"
        "try:\n"
        f"    runpy.run_path({str(REPO_ROOT / 'predict.py')!r}, run_name='__main__')\n"
        "finally:\n"
        "    print('PEAK_RSS_KIB', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)\n"
    )
    arguments = [f"ckpt_path={ckpt}", f"rgb={folder / '*-rgb.png'}", f"depth={folder / '*-depth.png'}",
                 f"out_dir={out_dir}", f"batch_size={batch_size}"]
    start = time.perf_counter()
    result = subprocess.run([sys.executable, "-c", code, *arguments], cwd=REPO_ROOT, capture_output=True, text=True,
                            env={**os.environ, "PYTHONWARNINGS": "ignore"})
    seconds = time.perf_counter() - start
    peak = next((line.split()[1] for line in result.stderr.splitlines() if line.startswith("PEAK_RSS_KIB")), None)
    if result.returncode != 0 or peak is None:
        sys.exit(f"predict.py failed on {folder}:\n{result.stderr[-2000:]}")
    return int(peak) / 1024, seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ckpt", type=Path, required=True, help="a .ckpt written by train.py")
    parser.add_argument("--frames", type=int, nargs="+", default=[50, 500], help="folder sizes to measure")
    parser.add_argument("--size", type=int, nargs=2, default=[120, 160], metavar=("H", "W"), help="frame size")
    parser.add_argument("--batch-size", type=int, default=4)
    args = parser.parse_args()
    print(f"predict.py, {args.size[1]}x{args.size[0]} frames, batch_size={args.batch_size}, "
          f"{os.cpu_count()} CPU cores; peak RSS of the predict process")
    print("| frames | peak RSS (MiB) | time (s) | ms / frame |\n|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for count in args.frames:
            folder = Path(tmp) / f"frames{count}"
            write_frames(folder, count, tuple(args.size))
            peak, seconds = peak_rss_of_predict(args.ckpt, folder, Path(tmp) / f"out{count}", args.batch_size)
            print(f"| {count} | {peak:.0f} | {seconds:.1f} | {1000 * seconds / count:.0f} |", flush=True)


if __name__ == "__main__":
    main()
