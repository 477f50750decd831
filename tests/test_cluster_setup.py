"""What train.py's Trainer is built with (the atomic checkpoint writer, the preemption handler, SLURM's
auto-requeue inside a SLURM job) and that ``hydra/launcher=slurm`` composes into a valid sbatch job."""
from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from lightning.fabric.plugins.environments import LightningEnvironment, SLURMEnvironment
from omegaconf import OmegaConf

from htmnet.app.pipeline import build_trainer
from htmnet.train.checkpointing import AtomicCheckpointIO
from htmnet.train.preemption import PreemptionCheckpoint
from tests.helpers import REPO_ROOT, TINY_RUN

SLURM_JOB = {"SLURM_JOB_ID": "4242", "SLURM_JOB_NAME": "train", "SLURM_NTASKS": "1", "SLURM_NODELIST": "localhost",
             "SLURM_PROCID": "0", "SLURM_LOCALID": "0", "SLURM_NODEID": "0"}


def compose_config(*overrides: str, hydra: bool = False):
    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        return compose(config_name="train", overrides=list(overrides), return_hydra_config=hydra)


def test_the_trainer_writes_through_the_atomic_checkpoint_io_and_handles_preemption(tmp_path: Path, monkeypatch):
    for name in SLURM_JOB:
        monkeypatch.delenv(name, raising=False)
    cfg = compose_config(*TINY_RUN, "logger=none")
    cfg.paths.output_dir = str(tmp_path)
    trainer = build_trainer(cfg)
    assert type(trainer.strategy.checkpoint_io) is AtomicCheckpointIO
    assert type(trainer._accelerator_connector.cluster_environment) is LightningEnvironment
    [preemption] = [callback for callback in trainer.callbacks if isinstance(callback, PreemptionCheckpoint)]
    assert preemption.path == tmp_path / "checkpoints" / "last.ckpt"
    assert preemption.path == Path(trainer.checkpoint_callbacks[-1].dirpath) / "last.ckpt"  # the file resumes read


def test_in_a_slurm_job_the_trainer_requeues_on_sigusr1(tmp_path: Path, monkeypatch):
    for name, value in SLURM_JOB.items():
        monkeypatch.setenv(name, value)
    cfg = compose_config(*TINY_RUN, "logger=none")
    cfg.paths.output_dir = str(tmp_path)
    environment = build_trainer(cfg)._accelerator_connector.cluster_environment
    assert type(environment) is SLURMEnvironment
    assert environment.auto_requeue and environment.requeue_signal == signal.SIGUSR1


def test_hydra_launcher_slurm_composes_into_an_sbatch_job(tmp_path: Path, monkeypatch):
    submitit = pytest.importorskip("submitit")
    (tmp_path / "bin").mkdir()
    (tmp_path / "bin" / "srun").write_text("#!/bin/sh\n")  # submitit's executor wants a SLURM client on PATH
    (tmp_path / "bin" / "srun").chmod(0o755)
    monkeypatch.setenv("PATH", f"{tmp_path / 'bin'}:{os.environ['PATH']}")
    from hydra.utils import get_class
    from hydra_plugins.hydra_submitit_launcher.config import BaseQueueConf

    cfg = compose_config("debug=smoke", "hydra/launcher=slurm",
                         "hydra.launcher.partition=gpu", "hydra.launcher.timeout_min=90", hydra=True)
    launcher = cfg.hydra.launcher
    assert get_class(launcher._target_).__name__ == "SlurmLauncher"
    # what SlurmLauncher.launch does with these settings, up to the sbatch file it would submit
    params = OmegaConf.to_container(launcher, resolve=False)
    params.pop("_target_")
    params.pop("submitit_folder")
    executor = submitit.AutoExecutor(
        cluster="slurm", folder=tmp_path, slurm_max_num_timeout=params.pop("max_num_timeout")
    )
    base = set(OmegaConf.structured(BaseQueueConf).keys())
    executor.update_parameters(**{key if key in base else f"slurm_{key}": value for key, value in params.items()})
    sbatch = executor._executor._make_submission_file_text("python train.py", "0")
    for line in (
        "#SBATCH --partition=gpu",
        "#SBATCH --time=90",
        "#SBATCH --gpus-per-node=1",
        "#SBATCH --mem=64GB",
        "#SBATCH --cpus-per-task=8",
    ):
        assert line in sbatch, sbatch
