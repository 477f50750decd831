"""Throughput of the built-in synthetic dataset: samples/s, one process and a 2-worker loader.

    python scripts/bench_synthetic.py [--samples 200] [--repeats 3] [--sizes 96x128 128x160 240x320]

Each figure is the best of ``--repeats`` runs (the least disturbed by other processes). The
single-process run is also given per CPU-second of this process, which a busy machine disturbs
less than the wall clock.
"""
from __future__ import annotations

import argparse
import time

import torch
from torch.utils.data import DataLoader

from htmnet.data.synthetic import SyntheticTabletopDataset


def samples_per_second(dataset: SyntheticTabletopDataset, count: int) -> tuple[float, float]:
    """(wall-clock, CPU-time) samples per second of ``count`` samples in this process."""
    start, start_cpu = time.perf_counter(), time.process_time()
    for index in range(count):
        dataset[index]
    return count / (time.perf_counter() - start), count / (time.process_time() - start_cpu)


def loader_samples_per_second(dataset: SyntheticTabletopDataset, workers: int, batch_size: int) -> float:
    loader = DataLoader(dataset, batch_size=batch_size, num_workers=workers)
    batches = iter(loader)
    next(batches)  # worker start-up is not part of the steady state
    start = time.perf_counter()
    count = sum(batch["rgb"].shape[0] for batch in batches)
    return count / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=200, help="samples timed per size and run")
    parser.add_argument("--repeats", type=int, default=3, help="runs per figure; the best is printed")
    parser.add_argument("--sizes", nargs="+", default=["96x128", "128x160", "240x320"], help="HxW working sizes")
    parser.add_argument("--workers", type=int, default=2, help="DataLoader workers of the loader run")
    parser.add_argument("--batch-size", type=int, default=8)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"{'size':>9}  {'1 process':>12}  {'1 process (CPU)':>16}  {f'{args.workers}-worker loader':>18}")
    for size in args.sizes:
        height, width = (int(s) for s in size.lower().split("x"))
        dataset = SyntheticTabletopDataset(args.samples + args.batch_size, (height, width), split="train")
        dataset[0]
        runs = [samples_per_second(dataset, args.samples) for _ in range(args.repeats)]
        single, single_cpu = max(r[0] for r in runs), max(r[1] for r in runs)
        loader = max(loader_samples_per_second(dataset, args.workers, args.batch_size) for _ in range(args.repeats))
        print(f"{size:>9}  {single:9.1f}/s  {single_cpu:13.1f}/s  {loader:15.1f}/s")


if __name__ == "__main__":
    main()
