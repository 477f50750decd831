"""Killed runs resume to the same result, checkpoints are never half-written, NaN losses stop the run.

The kills are real: ``SIGKILL`` to a ``train.py`` subprocess at a random optimiser step, and to a
process in the middle of writing a checkpoint.
"""
from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import torch

from conftest import REPO_ROOT
from htmnet.atomic import atomic_open, atomic_write_text, temporary_path
from htmnet.checkpointing import read_checkpoint
from htmnet.data.resumable import EpochShuffleSampler, ResumableDataLoader
from htmnet.errors import UserInputError

# the environment of the shared smoke run (conftest.smoke_run): same threads, so the same float sums
ENV = {**os.environ, "OMP_NUM_THREADS": "2", "PYTHONWARNINGS": "ignore", "PYTHONUNBUFFERED": "1"}
# a smaller run where no comparison with the shared smoke run is needed
TINY = ["debug=smoke", "data.image_size=[16,16]", "trainer.limit_val_batches=1", "trainer.limit_test_batches=1",
        "logger=none", "callbacks.validation_images=null"]


def train(*overrides: str, env: dict | None = None, timeout: int = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO_ROOT / "train.py"), *overrides], cwd=REPO_ROOT,
                          env=env or ENV, capture_output=True, text=True, timeout=timeout)


def kill_when(process: subprocess.Popen, checkpoint: Path, step: int, timeout: float = 600) -> int:
    """SIGKILL ``process`` as soon as ``checkpoint`` holds global step ``step`` or later; returns that step."""
    deadline, seen, held = time.monotonic() + timeout, None, -1
    while process.poll() is None and time.monotonic() < deadline:
        if checkpoint.is_file() and checkpoint.stat().st_mtime_ns != seen:
            seen = checkpoint.stat().st_mtime_ns
            held = torch.load(checkpoint, map_location="cpu", weights_only=False)["global_step"]
            if held >= step:
                process.send_signal(signal.SIGKILL)
                break
        time.sleep(0.05)
    process.wait(timeout=60)
    assert process.returncode == -signal.SIGKILL, f"the run ended by itself (rc {process.returncode}) before step {step}"
    return held


# ---------------------------------------------------------------- atomic files

def test_atomic_open_replaces_only_a_whole_file(tmp_path: Path):
    path = atomic_write_text(tmp_path / "status.json", "old")
    with pytest.raises(RuntimeError, match="disk full"):
        with atomic_open(path, "w") as handle:
            handle.write("half of the new")
            raise RuntimeError("disk full")
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["status.json"]  # the temporary is gone
    # a temporary left by a killed process (no such pid) is removed by the next write of that file
    stale = tmp_path / ".status.json.999999999.tmp"
    stale.write_text("half")
    atomic_write_text(path, "new")
    assert path.read_text() == "new" and not stale.exists()
    assert temporary_path(path).name == f".status.json.{os.getpid()}.tmp"


def test_sigkill_while_writing_a_checkpoint_keeps_the_previous_one(tmp_path: Path):
    """A process writes last.ckpt through the Trainer's checkpoint plugin, then starts a second
    write that stalls half-way (a slow disk); SIGKILL then leaves the first checkpoint whole."""
    last = tmp_path / "last.ckpt"
    script = textwrap.dedent(f"""
        import sys, time, torch
        from htmnet.checkpointing import AtomicCheckpointIO
        io = AtomicCheckpointIO()
        io.save_checkpoint({{"global_step": 1, "weights": torch.ones(1000)}}, {str(last)!r})
        real_save = torch.save
        def stalled_save(obj, handle):
            handle.write(b"PK half a zip archive")
            handle.flush()
            print("writing", flush=True)
            time.sleep(600)
        torch.save = stalled_save
        io.save_checkpoint({{"global_step": 2, "weights": torch.zeros(1000)}}, {str(last)!r})
    """)
    process = subprocess.Popen([sys.executable, "-c", script], cwd=REPO_ROOT, env={**ENV, "PYTHONPATH": "src"},
                               stdout=subprocess.PIPE, text=True)
    assert process.stdout.readline().strip() == "writing"
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=60)
    kept = torch.load(last, weights_only=False)
    assert kept["global_step"] == 1 and torch.equal(kept["weights"], torch.ones(1000))
    assert (tmp_path / f".last.ckpt.{process.pid}.tmp").read_bytes() == b"PK half a zip archive"


def test_truncated_and_foreign_checkpoints_are_one_line_errors(smoke_checkpoint: Path, tmp_path: Path):
    truncated = tmp_path / "truncated.ckpt"
    truncated.write_bytes(smoke_checkpoint.read_bytes()[: 1 << 20])
    foreign = tmp_path / "foreign.ckpt"
    torch.save({"state_dict": {"w": torch.zeros(2)}}, foreign)
    weights_only = tmp_path / "weights.ckpt"
    full = torch.load(smoke_checkpoint, map_location="cpu", weights_only=False)
    torch.save({k: v for k, v in full.items() if k in ("state_dict", "hyper_parameters")}, weights_only)
    for path, expected in ((truncated, "cannot read this checkpoint"), (foreign, "is not an htmnet checkpoint")):
        with pytest.raises(UserInputError, match=expected) as error:
            read_checkpoint(path)
        assert str(path) in str(error.value) and "\n" not in str(error.value)
    assert read_checkpoint(weights_only)["state_dict"]
    with pytest.raises(UserInputError, match="no training state"):
        read_checkpoint(weights_only, resumable=True)


# ---------------------------------------------------------------- exact resume

def test_epoch_order_depends_on_seed_and_epoch_only_and_resumes_mid_epoch():
    dataset = list(range(10))
    loader = ResumableDataLoader(dataset, sampler=EpochShuffleSampler(10, seed=7), batch_size=3)
    loader.sampler.set_epoch(2)
    epoch2 = [batch.tolist() for batch in loader]
    assert sorted(sum(epoch2, [])) == dataset and [len(b) for b in epoch2] == [3, 3, 3, 1]
    assert sum(epoch2, []) == EpochShuffleSampler(10, seed=7).order(2).tolist()
    assert sum(epoch2, []) != EpochShuffleSampler(10, seed=7).order(3).tolist()
    assert sum(epoch2, []) != EpochShuffleSampler(10, seed=8).order(2).tolist()

    # a checkpoint after two batches of epoch 2; a new process resumes from its state
    partial = iter(loader)
    first_two = [next(partial).tolist(), next(partial).tolist()]
    state = loader.state_dict()
    assert state == {"epoch": 2, "batches_served": 2}
    resumed = ResumableDataLoader(dataset, sampler=EpochShuffleSampler(10, seed=7), batch_size=3)
    resumed.load_state_dict(state)
    resumed.sampler.set_epoch(2)  # what Lightning calls as the resumed epoch starts
    rest = [batch.tolist() for batch in resumed]
    assert first_two + rest == epoch2
    assert resumed.state_dict() == {"epoch": 2, "batches_served": 4}
    resumed.sampler.set_epoch(3)  # the next epoch is whole again
    assert len(list(resumed)) == 4


@pytest.mark.slow
def test_sigkill_at_a_random_step_then_resume_ends_like_the_uninterrupted_run(smoke_run: Path, tmp_path: Path):
    """debug=smoke trains 2 epochs x 3 steps. The run is killed once its last.ckpt (written every
    step) reaches a random step, mid-epoch or not, and resumed with ckpt_path=: its test metrics
    equal those of the uninterrupted smoke run bit for bit."""
    step = random.Random().randint(1, 5)
    killed, resumed = tmp_path / "killed", tmp_path / "resumed"
    common = ["debug=smoke", "callbacks.last_checkpoint.every_n_train_steps=1"]
    process = subprocess.Popen([sys.executable, str(REPO_ROOT / "train.py"), *common, f"hydra.run.dir={killed}"],
                               cwd=REPO_ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    held = kill_when(process, killed / "checkpoints" / "last.ckpt", step)
    assert not (killed / "metrics.json").exists()
    result = train(*common, f"ckpt_path={killed / 'checkpoints' / 'last.ckpt'}", f"hydra.run.dir={resumed}")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "not resumable" not in result.stderr
    expected = json.loads((smoke_run / "metrics.json").read_text())["metrics"]
    got = json.loads((resumed / "metrics.json").read_text())["metrics"]
    assert got == expected, f"killed at step {held} (target {step}): {got} != {expected}"
    final = torch.load(resumed / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    assert final["global_step"] == 6 and final["epoch"] == 1


def test_resume_refuses_a_checkpoint_of_another_network(smoke_checkpoint: Path, tmp_path: Path):
    result = train(*TINY, "bfm.depth=2", f"ckpt_path={smoke_checkpoint}", f"hydra.run.dir={tmp_path}")
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1] == (
        f"error: {smoke_checkpoint} was trained with another network (its stored model config differs from this "
        "run's): resume with the same model / encoder / fusion / decoder / bfm settings as the run that wrote it")
    assert not (tmp_path / "checkpoints").exists()


# ---------------------------------------------------------------- non-finite loss

def test_non_finite_loss_stops_the_run_and_keeps_the_last_good_checkpoint(tmp_path: Path):
    env = {**ENV, "PYTHONPATH": os.pathsep.join([str(REPO_ROOT / "tests"), ENV.get("PYTHONPATH", "")])}
    result = train(*TINY, "callbacks.last_checkpoint.every_n_train_steps=1", "+callbacks.poison._target_=injection.PoisonBatch",
                   "+callbacks.poison.at_step=4", f"hydra.run.dir={tmp_path}", env=env)
    assert result.returncode == 2, result.stderr[-3000:]
    assert "Traceback" not in result.stderr
    line = result.stderr.strip().splitlines()[-1]
    assert line.startswith("error: training loss term '") and " at step 4 (epoch 1, batch 1); the run stops" in line
    term = line.split("'")[1]
    assert term != "loss"  # the term of eq. 9 that went non-finite, not only the total
    last = torch.load(tmp_path / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    assert last["global_step"] == 4  # the state after step 3, the last good one
    assert all(torch.isfinite(v).all() for v in last["state_dict"].values() if v.is_floating_point())
    assert not (tmp_path / "metrics.json").exists()
