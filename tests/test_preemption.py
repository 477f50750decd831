"""Killed, preempted and resumed runs: the resume repeats nothing and ends bit for bit where the
uninterrupted run ends (weights and optimiser state), and a preempted run says where it stands.

The signals are real: ``SIGKILL`` from the test, ``SIGTERM`` / ``SIGUSR1`` sent by the run to
itself at a chosen step (:class:`tests.helpers.injection.SignalAtStep`). A resume that ignored
``ckpt_path`` and trained again from scratch would end with the same weights (training is
deterministic), so each test also checks that the resumed run logged no step before the one it
resumed from, and the same losses as the uninterrupted run at the steps it did log.
"""
from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import torch

from tests.helpers import REPO_ROOT, TINY_RUN, subprocess_env
from tests.helpers.pipeline import run_script
from tests.helpers.resume import assert_same_state, kill_when, logged_losses

pytestmark = pytest.mark.slow
ENV = subprocess_env(
    PYTHONWARNINGS="ignore", PYTHONPATH=os.pathsep.join([str(REPO_ROOT), os.environ.get("PYTHONPATH", "")])
)
STEPS = 6  # TINY_RUN: 2 epochs x 3 steps


def train(*overrides: str, env: dict[str, str] = ENV, **popen: Any) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(REPO_ROOT / "train.py"), *TINY_RUN, *overrides], cwd=REPO_ROOT, env=env, text=True, **popen
    )


def train_in_process(monkeypatch, capsys, *overrides: str) -> subprocess.CompletedProcess:
    """:func:`train`'s run through train.py's entry point in this process (:func:`tests.helpers.pipeline.run_script`):
    the resumes, and the runs that stop by themselves; the runs a signal stops are their own processes."""
    return run_script(monkeypatch, capsys, "train.py", *TINY_RUN, *overrides)


def assert_resumed_like_the_uninterrupted_run(resumed: Path, reference: Path, from_step: int) -> None:
    final = torch.load(resumed / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    expected = torch.load(reference / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    assert final["global_step"] == STEPS
    for key in ("state_dict", "optimizer_states", "lr_schedulers"):
        assert_same_state(final[key], expected[key], key)
    full_log = logged_losses(reference)
    assert sorted(full_log) == list(range(STEPS))
    assert logged_losses(resumed) == {step: loss for step, loss in full_log.items() if step >= from_step}


def test_sigkill_at_a_seeded_step_then_resume_ends_bitwise_like_the_uninterrupted_run(tiny_run: Path, tmp_path: Path,
                                                                                     monkeypatch, capsys):
    step = random.Random(25).randint(1, STEPS - 1)  # seeded: a failure names a step that reproduces
    killed, resumed = tmp_path / "killed", tmp_path / "resumed"
    last = killed / "checkpoints" / "last.ckpt"
    held = kill_when(train(f"hydra.run.dir={killed}", stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL), last, step)
    assert held < STEPS and not (killed / "metrics.json").exists()
    result = train_in_process(monkeypatch, capsys, f"ckpt_path={last}", f"hydra.run.dir={resumed}")
    assert result.returncode == 0, result.stderr[-3000:]
    assert_resumed_like_the_uninterrupted_run(resumed, tiny_run, from_step=held)


def fake_slurm_job(tmp_path: Path) -> dict[str, str]:
    """The environment of a one-task SLURM job (job 4242), with an ``scontrol`` on PATH that logs its arguments."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    scontrol = bin_dir / "scontrol"
    scontrol.write_text(f"#!/bin/sh\necho \"$@\" >> {tmp_path / 'scontrol.log'}\n")
    scontrol.chmod(0o755)
    return {
        "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}",
        "SLURM_JOB_ID": "4242",
        "SLURM_JOB_NAME": "train",
        "SLURM_NTASKS": "1",
        "SLURM_NODELIST": "localhost",
        "SLURM_PROCID": "0",
        "SLURM_LOCALID": "0",
        "SLURM_NODEID": "0",
    }


@pytest.mark.parametrize(
    ("signum", "at_step", "saved_step", "slurm"),
    [
        (signal.SIGTERM, 1, 2, False),  # mid-epoch: the step in progress finishes and is saved
        # SLURM's warning signal on the epoch's last batch: its validation runs, the epoch checkpoint is the saved
        # state; Lightning's SLURMEnvironment requeues the job, which resumes in its folder from that state
        (signal.SIGUSR1, 2, 3, True),
    ],
)
def test_preempting_signal_saves_the_current_step_exits_non_zero_and_resumes_bitwise(
    tiny_run: Path, tmp_path: Path, signum: int, at_step: int, saved_step: int, slurm: bool, monkeypatch, capsys
):
    preempted, resumed = tmp_path / "preempted", tmp_path / "resumed"
    last = preempted / "checkpoints" / "last.ckpt"
    job = fake_slurm_job(tmp_path) if slurm else {}
    process = train(
        f"hydra.run.dir={preempted}",
        "callbacks.last_checkpoint.every_n_train_steps=null",
        "+callbacks.signal._target_=tests.helpers.injection.SignalAtStep",
        f"+callbacks.signal.at_step={at_step}",
        f"+callbacks.signal.signum={int(signum)}",
        env={**ENV, **job},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    _, stderr = process.communicate(timeout=600)
    assert process.returncode == 128 + signum, stderr[-3000:]
    assert "Traceback" not in stderr
    assert stderr.strip().splitlines()[-1] == (
        f"stopped: training stopped by {signal.Signals(signum).name} at step {saved_step}; its whole state is saved "
        f"in {last}: resume with ckpt_path={last}"
    )
    assert torch.load(last, map_location="cpu", weights_only=True)["global_step"] == saved_step
    assert not (preempted / "metrics.json").exists()
    assert [path.name for path in last.parent.iterdir() if path.name.startswith(".")] == []  # no temporary left

    if slurm:  # requeued by Lightning; SLURM restarts the same command in the same folder
        assert (tmp_path / "scontrol.log").read_text() == "requeue 4242\n"
        process = train(
            f"hydra.run.dir={preempted}",
            env={**ENV, **job, "SLURM_RESTART_COUNT": "1"},
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        _, stderr = process.communicate(timeout=600)
        status = process.returncode
        resumed = preempted
    else:
        result = train_in_process(monkeypatch, capsys, f"ckpt_path={last}", f"hydra.run.dir={resumed}")
        status, stderr = result.returncode, result.stderr
    assert status == 0, stderr[-3000:]
    assert_resumed_like_the_uninterrupted_run(resumed, tiny_run, from_step=saved_step)


def test_a_non_finite_gradient_stops_the_run_before_the_optimiser_step(tmp_path: Path, monkeypatch, capsys):
    result = train_in_process(
        monkeypatch,
        capsys,
        f"hydra.run.dir={tmp_path}",
        "logger=none",
        "+callbacks.poison._target_=tests.helpers.injection.PoisonGradient",
        "+callbacks.poison.at_step=4",
        "+callbacks.poison.name=net.decoder.head.3.weight",
    )
    assert result.returncode == 2, result.stderr[-3000:]
    assert "Traceback" not in result.stderr
    assert result.stderr.strip().splitlines()[-1] == (
        "error: the gradient of net.decoder.head.3.weight is not finite at step 4 (epoch 1); the run stops before the "
        "optimiser step and the last checkpoint before it is kept: lower optimizer.lr or set trainer.gradient_clip_val"
    )
    last = torch.load(tmp_path / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    assert last["global_step"] == 4 and all(
        value.isfinite().all() for value in last["state_dict"].values() if value.is_floating_point()
    )
    assert not (tmp_path / "metrics.json").exists()


def test_ctrl_c_during_training_ends_the_run_with_its_checkpoints_whole(tmp_path: Path):
    process = train(
        f"hydra.run.dir={tmp_path}",
        "logger=none",
        "+callbacks.signal._target_=tests.helpers.injection.SignalAtStep",
        "+callbacks.signal.at_step=4",
        f"+callbacks.signal.signum={int(signal.SIGINT)}",
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    _, stderr = process.communicate(timeout=600)
    assert process.returncode == 1, stderr[-3000:]  # Lightning's graceful shutdown, never a success
    assert "Traceback" not in stderr and "Detected KeyboardInterrupt" in stderr
    last = torch.load(tmp_path / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    assert last["global_step"] in (4, 5)  # the last step saved before the interrupt, whole
    assert [path.name for path in (tmp_path / "checkpoints").iterdir() if path.name.startswith(".")] == []
    assert not (tmp_path / "metrics.json").exists()
