"""The LightningModule: composes a depth-completion network with its loss, metrics and optimiser.

The network is any ``nn.Module`` with ``forward(rgb, depth, mask=None) -> depth`` — HTMNet
(encoder -> fusion -> decoder, see :mod:`htmnet.models`) or a parameter-free baseline. This module
owns what training adds around it: the loss (paper eq. 9, :mod:`htmnet.train.losses`), the six metrics
(:mod:`htmnet.train.metrics`), AdamW + MultiStepLR (parameter groups: :func:`parameter_groups`), and
the resolved config, stored in every checkpoint
so that :func:`htmnet.models.checkpoint.load_network` (and :meth:`DepthCompletionModule.from_checkpoint`)
rebuilds the exact network without Hydra's config folder.
"""
from __future__ import annotations

import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import lightning as L
import torch
from torch import nn

from htmnet.core.autocast import exact_fp32
from htmnet.core.errors import TrainingDivergedError, UserInputError
from htmnet.models.checkpoint import load_network
from htmnet.models.parameters import count_parameters
from htmnet.models.sensor_merge import MergedDepth, output_depth
from htmnet.train.metrics import DepthMetrics, NoEvaluatedPixelsError

METRIC_NAMES = ("rmse", "rel", "mae", "delta_1.05", "delta_1.10", "delta_1.25")


def _factory_settings(group: str, factory: Callable) -> str:
    """``group.key=value, ...`` of a Hydra partial (its config values), for error messages."""
    keywords = getattr(factory, "keywords", {}) or {}
    return ", ".join(f"{group}.{key}={value!r}" for key, value in keywords.items()) or f"the {group}.* settings"


def parameter_groups(module: nn.Module) -> list[dict[str, Any]]:
    """The optimiser's parameter groups: parameters flagged ``_no_weight_decay`` get none.

    mamba_ssm's convention (``mamba_simple.Mamba`` flags ``A_log`` and ``D``; its users build
    the optimiser so that flagged parameters are not decayed): decaying ``A_log`` pulls every
    state's decay rate ``A = -exp(A_log)`` towards -1 and ``D`` towards 0. The other parameters
    keep the optimiser's own ``weight_decay``, as TDCNet's ``AdamW(model.parameters())``.
    Parameters without ``requires_grad`` are left out; an empty group is not returned.
    """
    trainable = [p for p in module.parameters() if p.requires_grad]
    decay = [p for p in trainable if not getattr(p, "_no_weight_decay", False)]
    no_decay = [p for p in trainable if getattr(p, "_no_weight_decay", False)]
    groups = [{"params": decay}] if decay else []
    return groups + ([{"params": no_decay, "weight_decay": 0.0}] if no_decay else [])


class DepthCompletionModule(L.LightningModule):
    """Training, validation and test of one depth-completion network.

    Args:
        net: the network, ``forward(rgb, depth, mask=None) -> (B,1,H,W)`` depth in metres.
        loss: the training loss, ``forward(pred, gt, loss_mask, intrinsics) -> dict`` with a
            differentiable ``loss`` entry (:class:`htmnet.train.losses.DepthCompletionLoss`). May be
            ``None`` for a network that is only evaluated.
        optimizer: a factory ``params -> torch.optim.Optimizer`` (Hydra ``_partial_``).
        scheduler: a factory ``optimizer -> LRScheduler`` stepped once per epoch, or ``None``.
        metrics_protocol: ``"tdcnet"`` or ``"transcg"`` (see :class:`htmnet.train.metrics.DepthMetrics`).
        depth_min, depth_max: the valid ground-truth range of the metrics, metres.
        config: the resolved run config (a plain dict); saved in checkpoints so the network can
            be rebuilt from its ``model`` entry.
        channels_last: keep the network's 4-D weights and its input images in channels-last
            memory format (NHWC), which the CPU's and cuDNN's convolution kernels run faster
            (README, Speed levers). Checkpoints are unaffected: a state dict is loaded by value.
    """

    def __init__(
        self,
        net: nn.Module,
        loss: nn.Module | None = None,
        optimizer: Callable[[Iterable[nn.Parameter]], torch.optim.Optimizer] | None = None,
        scheduler: Callable[[torch.optim.Optimizer], Any] | None = None,
        metrics_protocol: str = "tdcnet",
        depth_min: float = 0.3,
        depth_max: float = 1.5,
        config: dict | None = None,
        channels_last: bool = False,
    ) -> None:
        super().__init__()
        self.net = net.to(memory_format=torch.channels_last) if channels_last else net
        self.memory_format = torch.channels_last if channels_last else torch.contiguous_format
        self.loss_fn = loss
        self.optimizer_factory = optimizer
        self.scheduler_factory = scheduler
        self.save_hyperparameters(ignore=["net", "loss", "optimizer", "scheduler"])
        self.val_metrics = DepthMetrics(protocol=metrics_protocol, depth_min=depth_min, depth_max=depth_max)
        self.test_metrics = DepthMetrics(protocol=metrics_protocol, depth_min=depth_min, depth_max=depth_max)
        self.test_results: dict[str, float] = {}

    @property
    def has_trainable_parameters(self) -> bool:
        return count_parameters(self.net, trainable_only=True) > 0

    def forward(
        self, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor | None = None
    ) -> torch.Tensor | MergedDepth:
        return self.net(rgb, depth, mask)

    def _predict(self, batch: dict[str, Any]) -> torch.Tensor | MergedDepth:
        rgb, depth, mask = (batch[key].contiguous(memory_format=self.memory_format) for key in ("rgb", "depth", "mask"))
        return self(rgb, depth, mask)

    def _loss(self, output: torch.Tensor | MergedDepth, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        if self.loss_fn is None:
            raise UserInputError("this model was built without a loss: set `loss=` to train or validate it")
        trust = (
            {}
            if not isinstance(output, MergedDepth)
            else {  # a network that keeps readings by a trust
                "trust_logit": output.trust_logit,
                "reading": batch["depth"],
                "completion": output.completion,
                **({} if output.object_logit is None else {"object_logit": output.object_logit,
                                                           "object_mask": batch["mask"]}),
            }
        )
        return self.loss_fn(output_depth(output), batch["depth_gt"], batch["loss_mask"], batch["intrinsics"], **trust)

    def _log_losses(self, stage: str, parts: dict[str, torch.Tensor], batch_size: int) -> None:
        on_step = stage == "train"
        for name, value in parts.items():
            self.log(
                f"{stage}/{name}",
                value,
                on_step=on_step,
                on_epoch=True,
                batch_size=batch_size,
                prog_bar=name == "loss",
                sync_dist=not on_step,
            )

    def training_step(self, batch: dict[str, Any], batch_idx: int) -> torch.Tensor:
        pred = self._predict(batch)
        parts = self._loss(pred, batch)
        self._record_finite_losses(parts, batch_idx)
        self._log_losses("train", parts, batch["rgb"].shape[0])
        return parts["loss"]

    def _where(self, batch_idx: int | None = None) -> str:
        batch = "" if batch_idx is None else f", batch {batch_idx}"
        return f"step {self.global_step} (epoch {self.current_epoch}{batch})"

    def _record_finite_losses(self, parts: dict[str, torch.Tensor], batch_idx: int) -> None:
        """Keep, on the device, whether every loss term of this batch is finite (no host sync here:
        :meth:`on_before_optimizer_step` reads it together with the gradients' check)."""
        finite = torch.isfinite(torch.stack([value.detach().float().reshape(()) for value in parts.values()])).all()
        pending = getattr(self, "_finite_losses", None)
        self._finite_losses = finite if pending is None else pending & finite
        self._loss_parts, self._loss_batch_idx = {name: value.detach() for name, value in parts.items()}, batch_idx

    def on_before_optimizer_step(self, optimizer: torch.optim.Optimizer) -> None:
        """Stop before an optimiser step with a non-finite loss or gradients would write NaN into the weights.

        One host sync per optimiser step: the loss terms' flag (:meth:`_record_finite_losses`) and
        the gradients' total norm are tested together; only a failing step looks for the term (eq.
        9's terms first, the total last) or the parameter to name. The last checkpoint before it is
        kept (checkpoints are written after the optimiser step). Under fp16 mixed precision the
        gradient scaler skips such steps by design: there nothing is synced and the skipped steps
        are counted on the device and logged (``train/skipped_steps``, and a warning at the end).
        """
        finite_losses, self._finite_losses = getattr(self, "_finite_losses", None), None
        grads = [p.grad for p in self.parameters() if p.grad is not None]
        finite_grads = torch.isfinite(torch.nn.utils.get_total_norm(grads)) if grads else None
        if getattr(self.trainer.precision_plugin, "scaler", None) is not None:
            if finite_grads is not None:
                skipped = getattr(self, "_skipped_steps", None)
                self._skipped_steps = (~finite_grads).long() + (0 if skipped is None else skipped)
                self.log(
                    "train/skipped_steps", self._skipped_steps.float(), on_step=True, on_epoch=False, reduce_fx="max"
                )
            return
        checks = [flag for flag in (finite_losses, finite_grads) if flag is not None]
        if not checks or bool(torch.stack(checks).all()):
            return
        if finite_losses is not None and not bool(finite_losses):
            parts = self._loss_parts
            terms = [name for name in parts if name != "loss"] + ["loss"]
            name = next(name for name in terms if not torch.isfinite(parts[name]).all())
            raise TrainingDivergedError(
                f"training loss term '{name}' is {parts[name].item()} at {self._where(self._loss_batch_idx)}; the run "
                "stops and the last checkpoint before it is kept: lower optimizer.lr, set trainer.gradient_clip_val, "
                "or check the batch's depth values"
            )
        name = next(name for name, p in self.named_parameters() if p.grad is not None and not p.grad.isfinite().all())
        raise TrainingDivergedError(
            f"the gradient of {name} is not finite at {self._where()}; the run stops before the optimiser "
            "step and the last checkpoint before it is kept: lower optimizer.lr or set trainer.gradient_clip_val"
        )

    def on_train_end(self) -> None:
        skipped = getattr(self, "_skipped_steps", None)
        if skipped is not None and int(skipped) > 0:
            warnings.warn(
                f"the fp16 gradient scaler skipped {int(skipped)} of {self.global_step} optimiser steps "
                "(non-finite gradients): see train/skipped_steps; bf16-mixed needs no scaler",
                stacklevel=1,
            )

    def _predict_fp32(self, batch: dict[str, Any]) -> torch.Tensor | MergedDepth:
        """The prediction in fp32 whatever the trainer's precision: bf16 mixed precision speeds the
        training steps, and every figure (validation, test, eval.py, predict.py) is computed alike,
        without TF32 on a GPU (:func:`htmnet.core.autocast.exact_fp32`)."""
        with exact_fp32(self.device):
            return self._predict(batch)

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> dict[str, torch.Tensor]:
        output = self._predict_fp32(batch)
        if self.loss_fn is not None:
            self._log_losses("val", self._loss(output, batch), batch["rgb"].shape[0])
        pred = output_depth(output)
        self.val_metrics.update(pred, batch["depth_gt"], batch["mask"])
        return {"pred": pred.detach()}

    def test_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        pred = output_depth(self._predict_fp32(batch))
        self.test_metrics.update(pred, batch["depth_gt"], batch["mask"])

    def _log_metrics(self, stage: str, metrics: DepthMetrics) -> dict[str, float]:
        values = {name: float(value) for name, value in metrics.compute().items()}
        metrics.reset()
        self.log_dict({f"{stage}/{name}": value for name, value in values.items()}, sync_dist=False)
        return values

    def on_validation_epoch_end(self) -> None:
        try:
            self._log_metrics("val", self.val_metrics)
        except NoEvaluatedPixelsError as error:  # no validation frame had an object pixel with ground truth
            self.val_metrics.reset()
            warnings.warn(f"validation metrics not logged this epoch: {error}", stacklevel=1)

    def on_test_epoch_end(self) -> None:
        self.test_results = self._log_metrics("test", self.test_metrics)

    def configure_optimizers(self):
        if self.optimizer_factory is None:
            raise UserInputError("no optimizer configured: set `optimizer=adamw`")
        try:
            optimizer = self.optimizer_factory(parameter_groups(self.net))
        except (ValueError, TypeError) as error:  # torch checks lr, betas, weight_decay here
            raise UserInputError(
                f"optimizer: {error}; check {_factory_settings('optimizer', self.optimizer_factory)}"
            ) from error
        if self.scheduler_factory is None:
            return optimizer
        try:
            scheduler = self.scheduler_factory(optimizer)
        except (ValueError, TypeError) as error:
            raise UserInputError(
                f"scheduler: {error}; check {_factory_settings('scheduler', self.scheduler_factory)}"
            ) from error
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "epoch"}}

    @classmethod
    def from_checkpoint(cls, path: str | Path, map_location: str | torch.device = "cpu") -> DepthCompletionModule:
        """The network of a checkpoint (:func:`htmnet.models.checkpoint.load_network`: rebuilt from its
        stored config, its weights loaded) with the metric settings it was trained with."""
        stored = load_network(path, map_location=map_location)
        return cls(
            stored.net,
            metrics_protocol=stored.hyper_parameters.get("metrics_protocol", "tdcnet"),
            depth_min=stored.hyper_parameters.get("depth_min", 0.3),
            depth_max=stored.hyper_parameters.get("depth_max", 1.5),
            config=stored.config,
        ).eval()
