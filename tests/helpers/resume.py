"""Checks of killed and resumed runs: the moment to kill or signal a run, the losses it logged, states equal bit for
bit."""
from __future__ import annotations

import csv
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch


def saved_step(checkpoint: Path) -> int:
    """The global step a checkpoint holds."""
    return torch.load(checkpoint, map_location="cpu", weights_only=True)["global_step"]


def wait_until(ready: Callable[[], bool], process: subprocess.Popen, timeout: float = 600) -> None:
    """Return as soon as ``ready()`` holds, ``process`` still running (the moment to signal it)."""
    deadline = time.monotonic() + timeout
    while not ready() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert process.poll() is None, f"the run ended (rc {process.returncode}) before the moment to signal it"
    assert ready(), "the moment to signal the run never came"


def wait_for_step(process: subprocess.Popen, checkpoint: Path, step: int, timeout: float = 600) -> None:
    """Return as soon as ``checkpoint`` holds global step ``step`` or later, written while ``process`` runs."""
    deadline, seen = time.monotonic() + timeout, None
    while process.poll() is None and time.monotonic() < deadline:
        if checkpoint.is_file() and checkpoint.stat().st_mtime_ns != seen:
            seen = checkpoint.stat().st_mtime_ns
            if saved_step(checkpoint) >= step:
                return
        time.sleep(0.05)
    raise AssertionError(f"the run ended (rc {process.poll()}) or timed out before {checkpoint} held step {step}")


def kill_when(process: subprocess.Popen, checkpoint: Path, step: int, timeout: float = 600) -> int:
    """SIGKILL ``process`` as soon as ``checkpoint`` holds global step ``step`` or later; returns the step the
    checkpoint holds once the process is dead.

    The process is stopped (SIGSTOP) the moment a new checkpoint appears and only continued once it
    is read: a tiny run writes a checkpoint a step, and on a loaded machine it would otherwise write
    the next ones, to its last, between the look and the kill.
    """
    deadline, seen = time.monotonic() + timeout, None
    while process.poll() is None and time.monotonic() < deadline:
        if checkpoint.is_file() and checkpoint.stat().st_mtime_ns != seen:
            process.send_signal(signal.SIGSTOP)
            seen = checkpoint.stat().st_mtime_ns
            if saved_step(checkpoint) >= step:
                process.send_signal(signal.SIGKILL)
                process.wait(timeout=60)
                return saved_step(checkpoint)
            process.send_signal(signal.SIGCONT)
        time.sleep(0.05)
    raise AssertionError(f"the run ended (rc {process.poll()}) or timed out before {checkpoint} held step {step}")


def logged_losses(run_dir: Path) -> dict[int, str]:
    """``{step: train/loss_step}`` of a run's CSV log (Lightning's step index, 0 = the first optimiser step)."""
    with open(run_dir / "csv" / "metrics.csv") as handle:
        return {int(row["step"]): row["train/loss_step"] for row in csv.DictReader(handle) if row["train/loss_step"]}


def assert_same_state(got: Any, expected: Any, where: str = "") -> None:
    """Nested dicts / lists of tensors and numbers, equal bit for bit."""
    assert type(got) is type(expected), where
    if isinstance(expected, torch.Tensor):
        assert got.dtype == expected.dtype and torch.equal(got, expected), where
    elif isinstance(expected, dict):
        assert got.keys() == expected.keys(), where
        for key in expected:
            assert_same_state(got[key], expected[key], f"{where}/{key}")
    elif isinstance(expected, (list, tuple)):
        assert len(got) == len(expected), where
        for index, (a, b) in enumerate(zip(got, expected)):
            assert_same_state(a, b, f"{where}[{index}]")
    else:
        assert got == expected, where
