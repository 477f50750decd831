"""How far the built-in scenes' readings reach, relative to each scene's own: where ``model.far_ratio`` comes from.

    PYTHONPATH=src python scripts/scene_depth_ratios.py [--scenes 400] [--split train] -- [train.py overrides ...]

Composes the config ``train.py`` would with the overrides, draws the first ``--scenes`` samples of the
split and prints, over all their readings, the quantiles of each reading divided by its scene's lower
quartile reading (what :func:`htmnet.models.sensor_merge.far_readings` compares with ``far_ratio``)
and by its scene's median (the network's scale), the same for each scene's farthest reading, and the
readings in metres. Scenes without a reading are counted and left out.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from htmnet.app.resolvers import register_resolvers
from htmnet.models.sensor_merge import FAR_REFERENCE_QUANTILE, lower_quantile

REPO_ROOT = Path(__file__).resolve().parents[1]
QUANTILES = (0.99, 0.999, 0.9999)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=400)
    parser.add_argument("--split", default="train", choices=["train", "val", "test"])
    parser.add_argument("overrides", nargs="*", help="train.py overrides")
    args = parser.parse_args()
    register_resolvers()
    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["paths.output_dir=null", *args.overrides])
    dataset = instantiate(cfg.data).build_dataset(args.split)
    by_reference = {"lower quartile": FAR_REFERENCE_QUANTILE, "median": 0.5}
    ratios = {name: [] for name in by_reference}
    farthest = {name: [] for name in by_reference}
    readings, empty = [], 0
    for index in range(min(args.scenes, len(dataset))):
        depth = dataset[index]["depth"][0].numpy()
        valid = depth[depth > 0]
        if valid.size == 0:
            empty += 1
            continue
        readings.append(valid)
        for name, quantile in by_reference.items():
            reference = lower_quantile(valid, quantile)
            ratios[name].append(valid / reference)
            farthest[name].append(valid.max() / reference)
    print(f"{len(readings)} scenes of {args.split} ({empty} without a reading); quantiles {list(QUANTILES)}")
    for name in by_reference:
        print(f"reading / the scene's {name}: {np.quantile(np.concatenate(ratios[name]), QUANTILES).round(2)}; "
              f"the scene's farthest: {np.quantile(farthest[name], QUANTILES).round(2)}")
    print(f"readings, m: {np.quantile(np.concatenate(readings), QUANTILES).round(2)}")


if __name__ == "__main__":
    main()
