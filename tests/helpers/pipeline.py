"""Run train.py's and eval.py's tasks inside the test process: the config composed as the entry
script composes it, the task called directly (no interpreter start-up, no subprocess)."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

from tests.helpers import REPO_ROOT


def compose_config(config_name: str, overrides: Sequence[str], output_dir: Path) -> DictConfig:
    """The config ``python <config_name>.py *overrides`` runs with, writing to ``output_dir``.

    ``paths.*`` point at the checkout and ``output_dir`` instead of Hydra's runtime folders,
    which exist only inside ``@hydra.main``.
    """
    with initialize_config_dir(version_base="1.3", config_dir=str(REPO_ROOT / "conf")):
        return compose(
            config_name, overrides=[*overrides, f"paths.root_dir={REPO_ROOT}", f"paths.output_dir={output_dir}"]
        )
