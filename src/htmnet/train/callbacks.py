"""Lightning callbacks of htmnet."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import lightning as L
import numpy as np
from lightning.pytorch.loggers import TensorBoardLogger, WandbLogger

from htmnet.core.visualize import depth_panel


class ValidationImageLogger(L.Callback):
    """Pictures of the first validation batch each epoch: rgb | raw | prediction | ground truth | error.

    The rows are written as ``images/val/epoch{E}.png`` in the run folder and, where the run has
    a TensorBoard or W&B logger, logged there too.

    Args:
        num_images: how many frames of the first validation batch to show.
    """

    def __init__(self, num_images: int = 4) -> None:
        self.num_images = int(num_images)

    def on_validation_batch_end(
        self, trainer: L.Trainer, pl_module: L.LightningModule, outputs: Any, batch: Any, batch_idx: int,
        dataloader_idx: int = 0,
    ) -> None:
        if batch_idx != 0 or trainer.sanity_checking or not trainer.is_global_zero or not outputs:
            return
        count = min(self.num_images, batch["rgb"].shape[0])
        rgb = (batch["rgb"][:count].permute(0, 2, 3, 1).float().cpu().numpy() * 255).round().astype(np.uint8)
        raw = batch["depth"][:count, 0].float().cpu().numpy()
        gt = batch["depth_gt"][:count, 0].float().cpu().numpy()
        pred = outputs["pred"][:count, 0].float().cpu().numpy()
        picture = np.concatenate([depth_panel(rgb[i], raw[i], pred[i], gt[i]) for i in range(count)], axis=0)

        folder = Path(trainer.default_root_dir) / "images" / "val"
        folder.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(folder / f"epoch{trainer.current_epoch:03d}.png"), picture[..., ::-1])
        for logger in trainer.loggers:
            if isinstance(logger, TensorBoardLogger):
                logger.experiment.add_image("val/prediction", picture, trainer.global_step, dataformats="HWC")
            elif isinstance(logger, WandbLogger):
                logger.log_image("val/prediction", [picture], step=trainer.global_step)
