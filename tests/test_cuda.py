"""CUDA paths (run by scripts/gpu_check.sh on a GPU machine; skipped where there is no GPU).

- The parallel scan on the GPU against the same scan on the CPU (outputs and gradients).
- mamba_ssm's kernel against the parallel scan, where mamba_ssm imports.
- HTMNet's forward on the GPU against the CPU, and a bf16-autocast training step against fp32.
- The fused window attention (WindowAttentionSDPA) on the GPU against timm's on the CPU.
"""
from __future__ import annotations

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from htmnet.models.mamba import mamba_ssm_scan_fn, selective_scan
from htmnet.models.sensor_merge import output_depth
from tests.helpers import REPO_ROOT
from tests.test_mamba import relative_error, run_scan, scan_inputs

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU (scripts/gpu_check.sh)")


def _on(inputs: dict, device: str) -> dict:
    return {name: value.to(device) for name, value in inputs.items()}


def _scan_on_both(backend_gpu: str):
    torch.manual_seed(0)
    inputs = scan_inputs(batch=2, channels=16, state=8, length=300, softplus=True)
    out_weight, state_weight = torch.randn(2, 16, 300), torch.randn(2, 16, 8)
    cpu = run_scan(selective_scan, inputs, out_weight, state_weight, delta_softplus=True, backend="parallel")
    gpu = run_scan(selective_scan, _on(inputs, "cuda"), out_weight.cuda(), state_weight.cuda(),
                   delta_softplus=True, backend=backend_gpu)
    return cpu, gpu


def test_parallel_scan_on_gpu_matches_cpu():
    (out, last, grads), (out_gpu, last_gpu, grads_gpu) = _scan_on_both("parallel")
    assert relative_error(out_gpu.cpu(), out) < 1e-5
    assert relative_error(last_gpu.cpu(), last) < 1e-5
    for name, grad in grads.items():
        assert relative_error(grads_gpu[name].cpu(), grad) < 1e-4, name


@pytest.mark.skipif(mamba_ssm_scan_fn() is None, reason="mamba_ssm's CUDA build does not import")
def test_mamba_ssm_kernel_matches_parallel_scan():
    (out, last, grads), (out_gpu, last_gpu, grads_gpu) = _scan_on_both("cuda")
    assert relative_error(out_gpu.cpu(), out) < 1e-3
    assert relative_error(last_gpu.cpu(), last) < 1e-3
    for name, grad in grads.items():
        assert relative_error(grads_gpu[name].cpu(), grad) < 1e-3, name


def _network(image_size=(64, 96)):
    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[f"data.image_size=[{image_size[0]},{image_size[1]}]"])
    torch.manual_seed(0)
    return instantiate(cfg.model).eval()


def _inputs(device, image_size=(64, 96)):
    generator = torch.Generator().manual_seed(1)
    rgb = torch.rand(2, 3, *image_size, generator=generator)
    depth = 0.3 + torch.rand(2, 1, *image_size, generator=generator)
    return rgb.to(device), depth.to(device), torch.zeros(2, 1, *image_size, dtype=torch.bool, device=device)


def test_htmnet_forward_on_gpu_matches_cpu():
    net = _network()
    with torch.no_grad():
        expected = output_depth(net(*_inputs("cpu")))
        torch.backends.cuda.matmul.allow_tf32 = False
        torch.backends.cudnn.allow_tf32 = False
        actual = output_depth(net.cuda()(*_inputs("cuda")))
    assert relative_error(actual.cpu(), expected) < 1e-4


def test_bf16_training_step_on_gpu_is_close_to_fp32():
    net = _network().train().cuda()
    rgb, depth, mask = _inputs("cuda")
    target = depth.flip(-1)

    def loss_and_grad(autocast: bool):
        net.zero_grad()
        with torch.autocast("cuda", dtype=torch.bfloat16, enabled=autocast):
            loss = torch.nn.functional.mse_loss(output_depth(net(rgb, depth, mask)).float(), target)
        loss.backward()
        return loss.item(), torch.cat([p.grad.flatten() for p in net.parameters() if p.grad is not None])

    loss_fp32, grad_fp32 = loss_and_grad(False)
    loss_bf16, grad_bf16 = loss_and_grad(True)
    assert torch.isfinite(grad_bf16).all()
    assert loss_bf16 == pytest.approx(loss_fp32, rel=2e-2)
    assert torch.nn.functional.cosine_similarity(grad_bf16, grad_fp32, dim=0) > 0.99


def test_window_attention_sdpa_on_gpu_matches_timm_on_cpu():
    """The fused window attention (bench.fused_attention) on the GPU, fp32 and under bf16 autocast."""
    from htmnet.perf.window_attention import use_window_attention_sdpa
    from tests.test_window_attention import _shifted_block

    block = _shifted_block(seed=4)
    tokens = torch.randn(2, 6, 10, 16)
    with torch.no_grad():
        expected = block(tokens)
        use_window_attention_sdpa(block)
        block.cuda()
        torch.backends.cuda.matmul.allow_tf32 = False
        assert relative_error(block(tokens.cuda()).cpu(), expected) < 1e-4
        with torch.autocast("cuda", dtype=torch.bfloat16):
            assert relative_error(block(tokens.cuda()).float().cpu(), expected) < 3e-2
