"""``trainer.deterministic=true`` on CUDA: no operation of a training step lacks a deterministic
CUDA kernel (checked on the CPU by recording the step's ATen operations), and the MSFM's pools
that replace the adaptive average pool give the same result."""
from __future__ import annotations

import torch
import torch.nn.functional as F
from hydra.utils import instantiate
from timm.layers.adaptive_avgmax_pool import FastAdaptiveAvgPool
from torch.utils._python_dispatch import TorchDispatchMode

from htmnet.app.pipeline import build_module
from htmnet.models.msfm import average_pool_to
from tests.helpers.pipeline import compose_config
from tests.test_precision import TINY_HTMNET

CUDA_NONDETERMINISTIC = {
    "avg_pool3d_backward", "_adaptive_avg_pool2d_backward", "_adaptive_avg_pool3d_backward",
    "adaptive_max_pool2d_backward", "fractional_max_pool2d_backward", "fractional_max_pool3d_backward",
    "max_unpool2d", "max_unpool3d", "upsample_linear1d_backward", "upsample_bilinear2d_backward",
    "_upsample_bilinear2d_aa_backward", "upsample_bicubic2d_backward", "upsample_trilinear3d_backward",
    "reflection_pad1d_backward", "reflection_pad2d_backward", "reflection_pad3d_backward", "nll_loss_forward",
    "nll_loss2d_forward", "_ctc_loss_backward", "_embedding_bag_backward", "put_", "put", "histc", "bincount",
    "median", "grid_sampler_2d_backward", "scatter_reduce",
}
"""ATen operations that ``torch.use_deterministic_algorithms(True)`` refuses on CUDA (its docstring's list)."""


class _RecordOps(TorchDispatchMode):
    def __init__(self) -> None:
        super().__init__()
        self.names: set[str] = set()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        self.names.add(func.overloadpacket.__name__)
        return func(*args, **(kwargs or {}))


def _ops_of_a_training_step(overrides: list[str], tmp_path) -> set[str]:
    cfg = compose_config("train", overrides, tmp_path)
    module = build_module(cfg)
    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")
    batch = next(iter(datamodule.train_dataloader()))
    with _RecordOps() as recorder:
        module._loss(module._predict(batch), batch)["loss"].backward()
    return recorder.names


def test_training_step_of_htmnet_and_the_default_model_has_only_deterministic_cuda_operations(tmp_path):
    for overrides in (TINY_HTMNET, [*TINY_HTMNET, "model=sensor_merge"]):
        names = _ops_of_a_training_step(overrides, tmp_path)
        assert {"convolution_backward", "avg_pool2d_backward"} <= names  # the recorder saw the backward pass
        assert not names & CUDA_NONDETERMINISTIC, overrides


def test_the_recorder_sees_the_adaptive_pool_that_deterministic_mode_refuses():
    x = torch.rand(1, 2, 8, 8, requires_grad=True)
    with _RecordOps() as recorder:
        F.adaptive_avg_pool2d(x, (4, 4)).sum().backward()
    assert "_adaptive_avg_pool2d_backward" in recorder.names & CUDA_NONDETERMINISTIC


def test_msfm_pools_equal_the_adaptive_average_pools():
    x = torch.randn(2, 6, 24, 40, generator=torch.Generator().manual_seed(0))
    for size in [(12, 20), (6, 10), (24, 40), (3, 5)]:  # the sizes divide: a plain average pool
        torch.testing.assert_close(average_pool_to(x, size), F.adaptive_avg_pool2d(x, size), rtol=0, atol=1e-6)
    torch.testing.assert_close(average_pool_to(x, (7, 9)), F.adaptive_avg_pool2d(x, (7, 9)), rtol=0, atol=0)
    torch.testing.assert_close(FastAdaptiveAvgPool(flatten=False)(x), F.adaptive_avg_pool2d(x, 1), rtol=0, atol=1e-6)
