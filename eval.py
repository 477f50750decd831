"""Evaluate a checkpoint or a baseline: ``python eval.py data=cleargrasp data.root=PATH ckpt_path=CKPT``.

Prints the paper's table row (RMSE, REL, MAE, d1.05, d1.10, d1.25) and writes metrics.json.
Baselines need no checkpoint: ``python eval.py model=inpaint`` or ``model=raw_depth``.

``native=true`` scores real frames the way ``predict.py`` completes them, at each frame's native
resolution, with raw / inpaint / model rows per frame (:mod:`htmnet.app.real_eval`), e.g.
``python eval.py data=cleargrasp data.root=../shared/data/cleargrasp-sample data.split=real-val
ckpt_path=CKPT native=true``; it writes real_frames.json. ``split=true`` adds, for a network with a
trust, the rows of its completion alone and of a perfect trust (``best select``).
"""
import hydra
from omegaconf import DictConfig

from htmnet.app.cli import run_cli, run_entry_point
from htmnet.app.pipeline import evaluate
from htmnet.app.real_eval import evaluate_native


@hydra.main(version_base="1.3", config_path="conf", config_name="eval")
def main(cfg: DictConfig) -> float | None:
    return run_cli(evaluate_native if cfg.native else evaluate, cfg)


if __name__ == "__main__":
    run_entry_point(main)
