"""Evaluate a checkpoint or a baseline: ``python eval.py data=cleargrasp data.root=PATH ckpt_path=CKPT``.

Prints the paper's table row (RMSE, REL, MAE, d1.05, d1.10, d1.25) and writes metrics.json.
Baselines need no checkpoint: ``python eval.py model=inpaint`` or ``model=raw_depth``.
"""
import hydra
from omegaconf import DictConfig

from htmnet.pipeline import evaluate, run_cli, run_entry_point


@hydra.main(version_base="1.3", config_path="conf", config_name="eval")
def main(cfg: DictConfig) -> float | None:
    return run_cli(evaluate, cfg)


if __name__ == "__main__":
    run_entry_point(main)
