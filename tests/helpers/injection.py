"""Faults that the reliability tests inject into real ``train.py`` runs (the repository root on PYTHONPATH).

``+callbacks.poison._target_=tests.helpers.injection.PoisonBatch +callbacks.poison.at_step=N`` makes the
ground truth of the batch at optimiser step N 1e30 m inside its loss mask (its square overflows
float32; the loss drops non-finite ground truth itself), so that the loss
of that step, and only that step, is not finite. ``tests.helpers.injection.SignalAtStep`` sends a real
signal to the run at a chosen step, ``SignalAtTestEnd`` as its test ends, ``WaitForFile`` holds it at a step and
``HoldWhileBuilt`` in its start-up, ``PoisonGradient`` makes one gradient NaN.
"""
from __future__ import annotations

import os
import time

import lightning as L
from hydra.core.hydra_config import HydraConfig


class PoisonBatch(L.Callback):
    """Sets ``depth_gt`` to 1e30 on the loss-mask pixels of the training batch of global step ``at_step``."""

    def __init__(self, at_step: int) -> None:
        self.at_step = int(at_step)

    def on_train_batch_start(self, trainer: L.Trainer, pl_module: L.LightningModule, batch, batch_idx: int) -> None:
        if trainer.global_step == self.at_step:
            batch["depth_gt"][batch["loss_mask"]] = 1e30


class SignalAtStep(L.Callback):
    """Sends the real signal ``signum`` to its own process as the training batch of global step ``at_step`` starts
    (the kernel delivers it; the process's handlers run as for a scheduler's signal)."""

    def __init__(self, at_step: int, signum: int) -> None:
        self.at_step, self.signum = int(at_step), int(signum)

    def on_train_batch_start(self, trainer: L.Trainer, pl_module: L.LightningModule, batch, batch_idx: int) -> None:
        if trainer.global_step == self.at_step:
            os.kill(os.getpid(), self.signum)


class WaitForFile(L.Callback):
    """Holds the run at the start of global step ``at_step`` until ``path`` exists (at most ``timeout`` s):
    a run that is certainly still working while a test starts a second process beside it, or signals it.
    With ``announce``, the file created when it starts to wait (not when ``path`` is there already); with
    ``job``, only the sweep's job of that number holds."""

    def __init__(self, at_step: int, path: str, timeout: float = 300, announce: str | None = None,
                 job: int | None = None) -> None:
        self.at_step, self.path, self.timeout = int(at_step), path, float(timeout)
        self.announce, self.job = announce, job

    def on_train_batch_start(self, trainer: L.Trainer, pl_module: L.LightningModule, batch, batch_idx: int) -> None:
        if trainer.global_step != self.at_step or os.path.exists(self.path):
            return
        if self.job is not None and HydraConfig.get().job.num != self.job:
            return
        if self.announce is not None:
            open(self.announce, "x").close()
        deadline = time.monotonic() + self.timeout
        while not os.path.exists(self.path) and time.monotonic() < deadline:
            time.sleep(0.1)


class HoldWhileBuilt(L.Callback):
    """Holds the run's start-up while Hydra builds it (in ``build_trainer``, after the data and the network),
    having created the file ``announce``, for at most ``timeout`` s: a run that is certainly starting up."""

    def __init__(self, announce: str, timeout: float = 300) -> None:
        open(announce, "x").close()
        deadline = time.monotonic() + float(timeout)
        while time.monotonic() < deadline:
            time.sleep(0.1)


class SignalAtTestEnd(L.Callback):
    """Sends the real signal ``signum`` to its own process as the test after training ends, its results complete."""

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)

    def on_test_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        os.kill(os.getpid(), self.signum)


class PoisonGradient(L.Callback):
    """Makes the gradient of the parameter ``name`` NaN after the backward pass of global step ``at_step``
    (the loss stays finite: only the non-finite-gradient stop can catch it)."""

    def __init__(self, at_step: int, name: str) -> None:
        self.at_step, self.name = int(at_step), name

    def on_after_backward(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.global_step == self.at_step:
            dict(pl_module.named_parameters())[self.name].grad.fill_(float("nan"))
