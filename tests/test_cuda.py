"""CUDA paths (run by scripts/gpu_check.sh on a GPU machine; skipped where there is no GPU).

- The parallel scan on the GPU against the same scan on the CPU (outputs, last state, gradients).
- mamba_ssm's kernel against the parallel scan, where mamba_ssm imports: in fp32, and with bf16
  inputs at the width and length of a BF-4 Mamba block at 320x240. mamba_ssm's
  ``selective_scan_fn`` returns the last state without a gradient (its backward ignores it), so
  the kernel tests leave the last state out of the loss and compare only its value.
- The paper's network (``model=htmnet``) and the default model on the GPU against the CPU, and a
  bf16-autocast training step with the real loss against fp32. The depth has holes and the head
  is randomised: the untrained head starts at zero, and without holes the output would equal
  the input depth whatever the weights, so Swin, Mamba and the scan would never be compared.
- The fused window attention (WindowAttentionSDPA) on the GPU against timm's on the CPU.

The comparisons run without TF32; every test restores the global settings it changes.
"""
from __future__ import annotations

import pytest
import torch
from hydra.utils import instantiate

from htmnet.models.mamba import mamba_ssm_scan_fn, selective_scan
from htmnet.models.sensor_merge import output_depth
from tests.helpers.pipeline import compose_config
from tests.test_mamba import relative_error, run_scan, scan_inputs

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU (scripts/gpu_check.sh)")
DEVICE = torch.device("cuda")
needs_kernel = pytest.mark.skipif(mamba_ssm_scan_fn() is None, reason="mamba_ssm's CUDA build does not import")
IMAGE_SIZE = (64, 96)


@pytest.fixture(autouse=True)
def exact_fp32_settings():
    """TF32 off for the comparisons; every global setting a test may touch is restored after it."""
    matmul, cudnn = torch.backends.cuda.matmul, torch.backends.cudnn
    saved = (matmul.allow_tf32, cudnn.allow_tf32, cudnn.benchmark, cudnn.deterministic,
             torch.get_float32_matmul_precision())
    matmul.allow_tf32 = cudnn.allow_tf32 = False
    yield
    matmul.allow_tf32, cudnn.allow_tf32, cudnn.benchmark, cudnn.deterministic = saved[:4]
    torch.set_float32_matmul_precision(saved[4])


def _on(inputs: dict, device) -> dict:
    return {name: value.to(device) for name, value in inputs.items()}


def _scan_on_both(backend_gpu: str, state_gradient: bool):
    torch.manual_seed(0)
    inputs = scan_inputs(batch=2, channels=16, state=8, length=300, softplus=True)
    out_weight = torch.randn(2, 16, 300)
    state_weight = torch.randn(2, 16, 8) if state_gradient else torch.zeros(2, 16, 8)
    cpu = run_scan(selective_scan, inputs, out_weight, state_weight, delta_softplus=True, backend="parallel")
    gpu = run_scan(selective_scan, _on(inputs, DEVICE), out_weight.to(DEVICE), state_weight.to(DEVICE),
                   delta_softplus=True, backend=backend_gpu)
    return cpu, gpu


def test_parallel_scan_on_gpu_matches_cpu():
    (out, last, grads), (out_gpu, last_gpu, grads_gpu) = _scan_on_both("parallel", state_gradient=True)
    assert relative_error(out_gpu.cpu(), out) < 1e-5
    assert relative_error(last_gpu.cpu(), last) < 1e-5
    for name, grad in grads.items():
        assert relative_error(grads_gpu[name].cpu(), grad) < 1e-4, name


@needs_kernel
def test_mamba_ssm_kernel_matches_parallel_scan():
    """Without the last state's gradient, which mamba_ssm's kernel does not propagate."""
    (out, last, grads), (out_gpu, last_gpu, grads_gpu) = _scan_on_both("cuda", state_gradient=False)
    assert relative_error(out_gpu.cpu(), out) < 1e-3
    assert relative_error(last_gpu.cpu(), last) < 1e-3
    for name, grad in grads.items():
        assert relative_error(grads_gpu[name].cpu(), grad) < 1e-3, name


@needs_kernel
def test_mamba_ssm_kernel_on_bf16_inputs_of_a_real_block_matches_parallel_scan():
    """BF-4's Mamba at 320x240: d_inner 384 (2 x 192), L = 15 x 20 = 300 tokens, N = 16, batch 2."""
    torch.manual_seed(1)
    inputs = scan_inputs(batch=2, channels=384, state=16, length=300, softplus=True)
    low = {name: value.to(DEVICE, torch.bfloat16) if name in ("u", "delta", "B", "C", "z") else value.to(DEVICE)
           for name, value in inputs.items()}
    out_weight = torch.randn(2, 384, 300, device=DEVICE)
    zero_state = torch.zeros(2, 384, 16, device=DEVICE)
    out, last, grads = run_scan(selective_scan, low, out_weight, zero_state, delta_softplus=True, backend="parallel")
    out_k, last_k, grads_k = run_scan(selective_scan, low, out_weight, zero_state, delta_softplus=True, backend="cuda")
    assert out.dtype == out_k.dtype == torch.bfloat16
    assert relative_error(out_k.float(), out.float()) < 2e-2
    assert relative_error(last_k.float(), last.float()) < 1e-2
    for name, grad in grads.items():
        assert torch.isfinite(grads_k[name]).all(), name
        assert relative_error(grads_k[name].float(), grad.float()) < 5e-2, name


def _network(model: str, tmp_path):
    cfg = compose_config("train", [f"model={model}", f"data.image_size=[{IMAGE_SIZE[0]},{IMAGE_SIZE[1]}]"], tmp_path)
    torch.manual_seed(0)
    net = instantiate(cfg.model)
    head = net.decoder.head if hasattr(net, "decoder") else net.net.decoder.head
    with torch.no_grad():  # the untrained head is zero: its output would not depend on the network
        head[3].weight.normal_(std=0.01)  # small: every depth stays > 0 (a zero depth's normal has a 1/eps gradient)
    return net.eval(), instantiate(cfg.loss)


def _frame(device):
    """Two frames with holes in the depth (where the network must complete it) and an object mask."""
    generator = torch.Generator().manual_seed(1)
    rgb = torch.rand(2, 3, *IMAGE_SIZE, generator=generator)
    gt = 0.4 + torch.rand(2, 1, *IMAGE_SIZE, generator=generator)
    mask = torch.zeros(2, 1, *IMAGE_SIZE, dtype=torch.bool)
    mask[..., 16:48, 24:72] = True
    depth = torch.where(mask & (torch.rand(gt.shape, generator=generator) < 0.7), 0.0, gt)
    intrinsics = torch.tensor([[80.0, 0.0, 48.0], [0.0, 80.0, 32.0], [0.0, 0.0, 1.0]]).repeat(2, 1, 1)
    return [t.to(device) for t in (rgb, depth, mask, gt, intrinsics)]


@pytest.mark.parametrize("model", ["htmnet", "sensor_merge"])
def test_forward_on_gpu_matches_cpu(model, tmp_path):
    net, _ = _network(model, tmp_path)
    rgb, depth, mask, _, _ = _frame("cpu")
    with torch.no_grad():
        expected = output_depth(net(rgb, depth, mask))
        actual = output_depth(net.to(DEVICE)(*_frame(DEVICE)[:3]))
    holes = (depth == 0) & mask
    assert relative_error(actual.cpu(), expected) < 1e-4
    assert relative_error(actual.cpu()[holes], expected[holes]) < 1e-4  # the completed pixels
    assert expected[holes].min() > 0  # the holes were filled by the network


def test_bf16_training_step_of_htmnet_with_the_real_loss_is_close_to_fp32(tmp_path):
    net, loss_fn = _network("htmnet", tmp_path)
    net = net.train().to(DEVICE)
    rgb, depth, mask, gt, intrinsics = _frame(DEVICE)

    def loss_and_grads(autocast: bool):
        net.zero_grad()
        torch.manual_seed(2)  # the same drop path in both
        with torch.autocast(DEVICE.type, dtype=torch.bfloat16, enabled=autocast):
            loss = loss_fn(net(rgb, depth, mask), gt, mask, intrinsics)["loss"]
        loss.backward()
        return float(loss), {name: p.grad.flatten() for name, p in net.named_parameters() if p.grad is not None}

    loss_fp32, grads_fp32 = loss_and_grads(False)
    loss_bf16, grads_bf16 = loss_and_grads(True)
    assert set(grads_bf16) == set(grads_fp32)
    assert all(torch.isfinite(grad).all() for grad in grads_bf16.values())
    assert loss_bf16 == pytest.approx(loss_fp32, rel=2e-2)
    # Each part of the network, not only the head; weights only: a bias before a batch norm has a
    # true gradient of ~0 (1e-9), which bf16 sums to noise of order 1. Under CPU bf16 autocast the
    # cosines are 0.81 (encoder), 0.80 (fusion), 0.92 (decoder).
    for part in ("encoder.", "fusion.", "decoder."):
        names = [name for name in grads_fp32
                 if name.startswith(part) and not name.startswith("decoder.head") and not name.endswith("bias")]
        assert names, part
        bf16, fp32 = (torch.cat([grads[name] for name in names]) for grads in (grads_bf16, grads_fp32))
        assert torch.nn.functional.cosine_similarity(bf16, fp32, dim=0) > 0.7, part


def test_window_attention_sdpa_on_gpu_matches_timm_on_cpu():
    """The fused window attention (bench.fused_attention) on the GPU, fp32 and under bf16 autocast."""
    from htmnet.perf.window_attention import use_window_attention_sdpa
    from tests.test_window_attention import _shifted_block

    block = _shifted_block(seed=4)
    tokens = torch.randn(2, 6, 10, 16)
    with torch.no_grad():
        expected = block(tokens)
        use_window_attention_sdpa(block)
        block.to(DEVICE)
        assert relative_error(block(tokens.to(DEVICE)).cpu(), expected) < 1e-4
        with torch.autocast(DEVICE.type, dtype=torch.bfloat16):
            assert relative_error(block(tokens.to(DEVICE)).float().cpu(), expected) < 3e-2
