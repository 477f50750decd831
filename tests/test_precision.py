"""The main job's settings that follow the machine: bf16 autocast where it computes bf16 natively,
loader workers for the generated scenes beside a GPU only."""
from __future__ import annotations

import math

import lightning as L
import pytest
import torch
from hydra.utils import instantiate
from lightning.pytorch.plugins import MixedPrecision

from htmnet.app.pipeline import build_module
from htmnet.core import device, precision, workers
from htmnet.core.autocast import exact_fp32
from htmnet.train.losses import DepthCompletionLoss
from htmnet.train.metrics import DepthMetrics
from tests.helpers.pipeline import compose_config


def test_fastest_precision_follows_native_bf16(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.setattr(torch.backends.mps, "is_available", lambda: False)
    for amx, avx512_bf16, expected in [
        (True, False, "bf16-mixed"),
        (False, True, "bf16-mixed"),
        (False, False, "32-true"),
    ]:
        monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda amx=amx: amx, raising=False)
        monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda v=avx512_bf16: v, raising=False)
        assert precision.fastest_precision() == expected
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda including_emulation=True: including_emulation)
    assert precision.fastest_precision() == "32-true"  # a GPU that only emulates bf16 (the CPU's AMX does not count)
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda including_emulation=True: True)
    assert precision.fastest_precision() == "bf16-mixed"


def test_main_job_resolves_it_and_an_override_wins(tmp_path, monkeypatch):
    monkeypatch.setattr(device, "has_native_bf16", lambda: True)
    assert compose_config("train", [], tmp_path).trainer.precision == "bf16-mixed"
    monkeypatch.setattr(device, "has_native_bf16", lambda: False)
    assert compose_config("train", [], tmp_path).trainer.precision == "32-true"
    assert compose_config("train", ["trainer.precision=32-true"], tmp_path).trainer.precision == "32-true"
    # paper presets: fp32
    assert compose_config("train", ["experiment=transcg"], tmp_path).trainer.precision == "32-true"


def test_generator_workers_beside_a_gpu_only(tmp_path, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert workers.generator_workers() == 0
    assert compose_config("train", [], tmp_path).data.num_workers == 0
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert compose_config("train", [], tmp_path).data.num_workers == 2
    assert compose_config("train", ["data.num_workers=1"], tmp_path).data.num_workers == 1
    # file datasets: their own
    assert compose_config("train", ["data=transcg", "data.root=x"], tmp_path).data.num_workers == 4


def test_validation_and_test_predict_in_fp32_under_bf16_autocast(tmp_path):
    from htmnet.app.pipeline import build_module
    from htmnet.models.sensor_merge import output_depth

    module = build_module(compose_config("train", ["debug=smoke"], tmp_path)).eval()
    generator = torch.Generator().manual_seed(0)
    batch = {"rgb": torch.rand(2, 3, 64, 80, generator=generator),
             "depth": 0.5 + torch.rand(2, 1, 64, 80, generator=generator),
             "mask": torch.rand(2, 1, 64, 80, generator=generator) > 0.8}
    with torch.no_grad():
        plain = output_depth(module._predict(batch))
        with torch.autocast("cpu", dtype=torch.bfloat16):
            evaluated = output_depth(module._predict_fp32(batch))
            mixed = output_depth(module._predict(batch))
    assert evaluated.dtype == torch.float32 and torch.equal(evaluated, plain)
    assert not torch.equal(mixed.float(), plain)  # the training steps' autocast does change the figures


HEIGHT, WIDTH = 240, 320  # the paper's working size: bf16 holds 289 of arange(320)'s values


def _tilted_plane_frame():
    """A tilted plane at 240x320 (ground truth with a hole), its pinhole matrix and an object mask."""
    v, u = torch.meshgrid(torch.arange(HEIGHT, dtype=torch.float32), torch.arange(WIDTH, dtype=torch.float32),
                          indexing="ij")
    gt = (0.6 + 0.0008 * u + 0.0005 * v)[None, None].repeat(2, 1, 1, 1)
    gt[..., 100:110, 30:50] = 0.0
    intrinsics = torch.tensor([[300.0, 0.0, 160.0], [0.0, 300.0, 120.0], [0.0, 0.0, 1.0]]).repeat(2, 1, 1)
    mask = torch.zeros_like(gt, dtype=torch.bool)
    mask[..., 60:180, 80:240] = True
    return gt, intrinsics, mask


@pytest.mark.parametrize("dtype", [torch.bfloat16, torch.float16])
@pytest.mark.parametrize("noise", [0.0, 0.005], ids=["exact", "noisy"])
def test_every_loss_term_of_a_low_precision_prediction_is_the_fp32_loss_of_its_values(dtype, noise):
    """Under mixed precision the network's output is bf16 / fp16; the loss is still computed in fp32.

    Before the loss cast to fp32, a bf16 exact prediction at 240x320 gave smooth -2.6e-4 against
    0.106 in fp32 of the same values, and an fp16 noisy one an infinite smooth_all."""
    gt, intrinsics, mask = _tilted_plane_frame()
    generator = torch.Generator().manual_seed(0)
    pred = (gt + noise * torch.randn(gt.shape, generator=generator)).to(dtype)
    reading = torch.where(torch.rand(gt.shape, generator=generator) < 0.7, gt + 0.01, 0.0)
    trust = {"trust_logit": torch.randn(gt.shape, generator=generator).to(dtype), "reading": reading,
             "completion": (gt + 0.02).to(dtype)}
    loss = DepthCompletionLoss(alpha=0.1, outside_weight=0.2, trust_weight=0.5, completion_weight=0.3)
    low = loss(pred, gt, mask, intrinsics, **trust)
    fp32 = loss(pred.float(), gt, mask, intrinsics, **{k: v.float() for k, v in trust.items()})
    assert set(low) == {"loss", "mse", "smooth", "mse_all", "smooth_all", "trust", "completion"}
    for name in low:
        assert low[name].dtype == torch.float32, name
        assert torch.equal(low[name], fp32[name]), (name, float(low[name]), float(fp32[name]))
    if noise == 0.0:  # the same plane in fp32 is smooth: only the rounding of the values makes normals differ
        plain = loss(gt, gt, mask, intrinsics)
        assert float(plain["loss"]) < 1e-8 and float(plain["smooth_all"]) < 1e-7
    else:
        assert 0.5 < float(fp32["smooth"]) < 0.8 and torch.isfinite(fp32["smooth_all"])


def test_loss_under_autocast_is_fp32_with_finite_gradients_in_fp16():
    gt, intrinsics, mask = _tilted_plane_frame()
    pred = (gt + 0.005 * torch.randn(gt.shape, generator=torch.Generator().manual_seed(1))).half().requires_grad_()
    with torch.autocast("cpu", dtype=torch.float16):
        parts = DepthCompletionLoss()(pred, gt, mask, intrinsics)
    parts["loss"].backward()
    assert parts["loss"].dtype == torch.float32 and pred.grad.dtype == torch.float16
    assert torch.isfinite(pred.grad).all() and pred.grad.abs().sum() > 0


@pytest.mark.parametrize("dtype", [torch.bfloat16, torch.float16])
def test_metrics_of_a_low_precision_prediction_are_those_of_its_values_in_fp32(dtype):
    gt, _, mask = _tilted_plane_frame()
    pred = (gt + 0.01 * torch.randn(gt.shape, generator=torch.Generator().manual_seed(2))).to(dtype)
    low, fp32 = DepthMetrics(protocol="transcg"), DepthMetrics(protocol="transcg")
    low.update(pred, gt, mask)
    fp32.update(pred.float(), gt, mask)
    low_figures, fp32_figures = low.compute(), fp32.compute()
    assert 0.005 < float(fp32_figures["rmse"]) < 0.015
    for name, value in low_figures.items():
        assert torch.equal(value, fp32_figures[name]), name


TINY_HTMNET = ["debug=smoke", "model=htmnet", "data.image_size=[32,48]", "encoder.channels=[8,16,32,64]",
               "encoder.swin_depths=[1,1,1,1]", "encoder.swin_num_heads=[1,1,2,2]", "decoder.up_channels=[16,16,16,8]",
               "bfm.head_dim=8", "bfm.depth=1"]
"""The paper's network (model=htmnet: Swin + ResNet branches, a BFM block, the MSFM decoder) at tiny widths."""


class _StepLosses(L.Callback):
    def __init__(self) -> None:
        self.values: list[float] = []

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        self.values.append(float(outputs["loss"]))


def _fit_steps(tmp_path, steps: int, **trainer_settings):
    """``steps`` optimiser steps of the tiny model=htmnet with the real loss on one synthetic batch,
    from the same initial weights: (module, per-step losses, weights before, trainer)."""
    cfg = compose_config("train", TINY_HTMNET, tmp_path)
    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")
    batch = {k: v for k, v in next(iter(datamodule.train_dataloader())).items() if isinstance(v, torch.Tensor)}
    frames = [{k: v[i] for k, v in batch.items()} for i in range(batch["rgb"].shape[0])] * steps
    torch.manual_seed(0)
    module = build_module(cfg)
    with torch.no_grad():  # a trained head: the initial zero head would return the input depth whatever the rest
        module.net.decoder.head[3].weight.normal_(std=0.05)
    before = [p.detach().clone() for p in module.net.parameters()]
    losses = _StepLosses()
    trainer = L.Trainer(
        accelerator="cpu",
        max_steps=steps,
        logger=False,
        enable_checkpointing=False,
        callbacks=[losses],
        enable_progress_bar=False,
        enable_model_summary=False,
        limit_val_batches=0,
        **trainer_settings,
    )
    trainer.fit(module, torch.utils.data.DataLoader(frames, batch_size=batch["rgb"].shape[0]))
    return module, losses.values, before, trainer


def test_mixed_precision_training_steps_of_htmnet_on_the_cpu_stay_close_to_fp32(tmp_path):
    """Two steps of model=htmnet under bf16-mixed and 16-mixed (CPU autocast; Lightning maps
    precision=16-mixed to bf16 on a CPU, so the fp16 plugin and its GradScaler are given directly):
    finite, and each step's loss within 5% (bf16) / 1% (fp16) of fp32's after the same steps.
    The scaler starts at 2^8, where no step overflows (at its default 2^16 the first fp16 step
    is skipped, and the steps are no longer the same as fp32's)."""
    steps = 2
    _, fp32_losses, before, _ = _fit_steps(tmp_path / "32", steps, precision="32-true")
    fp16 = MixedPrecision("16-mixed", "cpu", torch.amp.GradScaler("cpu", init_scale=2.0**8))
    for tolerance, settings in [(5e-2, {"precision": "bf16-mixed"}), (1e-2, {"plugins": [fp16]})]:
        module, losses, _, trainer = _fit_steps(tmp_path / str(tolerance), steps, **settings)
        assert len(losses) == steps and all(math.isfinite(value) for value in losses)
        assert losses == pytest.approx(fp32_losses, rel=tolerance), settings
        assert losses[1:] != fp32_losses[1:]  # autocast did run the network in the lower precision
        assert all(torch.isfinite(parameter).all() for parameter in module.net.parameters())
        moved = sum(float((p.detach() - start).norm()) for p, start in zip(module.net.parameters(), before))
        assert moved > 0
        scaler = getattr(trainer.precision_plugin, "scaler", None)
        if scaler is not None:
            assert scaler.get_scale() == 2.0**8 and float(trainer.callback_metrics["train/skipped_steps"]) == 0


def test_fp16_steps_the_gradient_scaler_skips_are_counted_logged_and_leave_the_weights(tmp_path):
    scaler = torch.amp.GradScaler("cpu", init_scale=2.0**60)  # every fp16 backward overflows
    with pytest.warns(UserWarning, match="the fp16 gradient scaler skipped 2 of 2 optimiser steps"):
        module, losses, before, trainer = _fit_steps(tmp_path, 2, plugins=[MixedPrecision("16-mixed", "cpu", scaler)])
    assert float(trainer.callback_metrics["train/skipped_steps"]) == 2
    assert all(math.isfinite(value) for value in losses)
    for parameter, start in zip(module.net.parameters(), before):
        assert torch.equal(parameter.detach(), start)


def test_exact_fp32_turns_tf32_off_inside_and_restores_the_global_settings():
    matmul, cudnn = torch.backends.cuda.matmul, torch.backends.cudnn
    saved = matmul.allow_tf32, cudnn.allow_tf32
    try:
        matmul.allow_tf32, cudnn.allow_tf32 = True, True
        with torch.autocast("cpu", dtype=torch.bfloat16), exact_fp32("cpu"):
            assert not matmul.allow_tf32 and not cudnn.allow_tf32 and not torch.is_autocast_enabled("cpu")
            assert (torch.ones(2, 2) @ torch.ones(2, 2)).dtype == torch.float32
        assert matmul.allow_tf32 and cudnn.allow_tf32
    finally:
        matmul.allow_tf32, cudnn.allow_tf32 = saved
