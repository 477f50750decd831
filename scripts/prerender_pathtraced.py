"""Fill the path tracer's image cache for a training run before it starts.

    PYTHONPATH=src python scripts/prerender_pathtraced.py [--processes 2] [--splits train val test] -- \
        experiment=synthetic_long data.colour_renderer=pathtraced [train.py overrides ...]

(the ``--`` ends ``--splits``' list, which would otherwise take the overrides for splits).

Composes the config ``train.py`` would with the same overrides, builds its synthetic data module
and renders every sample of the chosen splits in ``--processes`` processes: each path-traced
image lands in ``data.colour_cache`` (one file per scene, written atomically), so the run then
reads them instead of tracing them between its steps. Samples already cached are skipped at
the cost of a file read. Prints the scenes per second.
"""
from __future__ import annotations

import argparse
import multiprocessing
import sys
import time
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from htmnet.app.resolvers import register_resolvers
from htmnet.data.synthetic import SyntheticDataModule

REPO_ROOT = Path(__file__).resolve().parents[1]
_DATASET = None


def _start(datamodule: SyntheticDataModule, split: str) -> None:
    global _DATASET
    _DATASET = datamodule.build_dataset(split)


def _render(index: int) -> int:
    _DATASET[index]
    return index


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--processes", type=int, default=2)
    parser.add_argument("--splits", nargs="+", default=["train", "val", "test"], choices=["train", "val", "test"])
    parser.add_argument("overrides", nargs="*", help="train.py overrides (data.colour_renderer=pathtraced among them)")
    args = parser.parse_args()
    register_resolvers()
    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["paths.output_dir=null", *args.overrides])
    datamodule = instantiate(cfg.data)
    if not isinstance(datamodule, SyntheticDataModule) or datamodule.colour_options["colour_renderer"] != "pathtraced":
        sys.exit("prerender_pathtraced.py: the config must have data=synthetic and data.colour_renderer=pathtraced")
    print(f"cache: {Path(datamodule.colour_options['colour_cache']).expanduser()}", flush=True)
    context = multiprocessing.get_context("spawn")
    for split in args.splits:
        count = datamodule.num_samples[split]
        start = time.perf_counter()
        with context.Pool(args.processes, initializer=_start, initargs=(datamodule, split)) as pool:
            for done, _ in enumerate(pool.imap_unordered(_render, range(count), chunksize=4), 1):
                if done % 64 == 0 or done == count:
                    seconds = time.perf_counter() - start
                    print(f"{split}: {done}/{count} scenes, {done / seconds:.2f} scenes/s", flush=True)


if __name__ == "__main__":
    main()
