"""Train a depth-completion model: ``python train.py [GROUP=OPTION] [KEY=VALUE] ...``.

Defaults train HTMNet on the built-in synthetic data; see conf/train.yaml and the README.
"""
import hydra
from omegaconf import DictConfig

from htmnet.app.cli import run_cli, run_entry_point
from htmnet.app.pipeline import stopped_outside_training, train


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> float | None:
    return run_cli(train, cfg)


if __name__ == "__main__":
    run_entry_point(main, stop_standing=stopped_outside_training)
