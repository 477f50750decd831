"""Faults that the reliability tests inject into real ``train.py`` runs (the repository root on PYTHONPATH).

``+callbacks.poison._target_=tests.helpers.injection.PoisonBatch +callbacks.poison.at_step=N`` makes the
ground truth of the batch at optimiser step N 1e30 m inside its loss mask (its square overflows
float32; the loss drops non-finite ground truth itself), so that the loss
of that step, and only that step, is not finite.
"""
from __future__ import annotations

import lightning as L


class PoisonBatch(L.Callback):
    """Sets ``depth_gt`` to 1e30 on the loss-mask pixels of the training batch of global step ``at_step``."""

    def __init__(self, at_step: int) -> None:
        self.at_step = int(at_step)

    def on_train_batch_start(self, trainer: L.Trainer, pl_module: L.LightningModule, batch, batch_idx: int) -> None:
        if trainer.global_step == self.at_step:
            batch["depth_gt"][batch["loss_mask"]] = 1e30
