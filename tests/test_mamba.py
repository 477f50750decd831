"""The selective scan and the Mamba mixer against references (htmnet.models.mamba).

- The parallel scan against the sequential reference (mamba_ssm's ``selective_scan_ref``
  semantics): outputs, last state and the gradients of all eight inputs, at lengths that are and
  are not powers of two.
- The mixer against ``mambapy.mamba.MambaBlock``, an independent pure-PyTorch implementation with
  mamba_ssm's parameter names (the state dict moves across unchanged).
- The initialisation rules of ``mamba_ssm.modules.mamba_simple.Mamba``.
"""
from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F
from mambapy.mamba import MambaBlock, MambaConfig

from htmnet.core.errors import UserInputError
from htmnet.models import Mamba
from htmnet.models import mamba as mamba_module
from htmnet.models.mamba import selective_scan, selective_scan_parallel, selective_scan_reference

SCAN_INPUTS = ("u", "delta", "A", "B", "C", "D", "z", "delta_bias")


def relative_error(actual: torch.Tensor, expected: torch.Tensor) -> float:
    """max |actual - expected| / max |expected| (the scale-free error used throughout).

    An all-zero expectation (dL/dA at L = 1: h_0 does not depend on A) must be met exactly.
    """
    return ((actual - expected).abs().max() / expected.abs().max().clamp_min(1e-30)).item()


def scan_inputs(batch: int, channels: int, state: int, length: int, softplus: bool) -> dict[str, torch.Tensor]:
    delta = torch.randn(batch, channels, length) if softplus else torch.rand(batch, channels, length)
    return {
        "u": torch.randn(batch, channels, length),
        "delta": delta,
        "A": -torch.rand(channels, state) * 3 - 0.1,
        "B": torch.randn(batch, state, length),
        "C": torch.randn(batch, state, length),
        "D": torch.randn(channels),
        "z": torch.randn(batch, channels, length),
        "delta_bias": torch.randn(channels) * 0.5,
    }


def run_scan(scan, inputs, out_weight, state_weight, **flags):
    """Scan with grad-tracking copies of ``inputs``; returns out, last state and input gradients."""
    leaves = {name: value.clone().requires_grad_() for name, value in inputs.items()}
    out, last_state = scan(**leaves, return_last_state=True, **flags)
    ((out * out_weight).sum() + (last_state * state_weight).sum()).backward()
    return out, last_state, {name: leaf.grad for name, leaf in leaves.items()}


@pytest.mark.parametrize("length", [1, 2, 3, 7, 16, 33, 64, 100])
def test_parallel_scan_matches_reference_outputs_and_all_gradients(length):
    inputs = scan_inputs(batch=2, channels=5, state=4, length=length, softplus=True)
    out_weight, state_weight = torch.randn(2, 5, length), torch.randn(2, 5, 4)
    results = [
        run_scan(scan, inputs, out_weight, state_weight, delta_softplus=True)
        for scan in (selective_scan_parallel, selective_scan_reference)
    ]
    (out, state, grads), (ref_out, ref_state, ref_grads) = results
    assert out.shape == (2, 5, length) and state.shape == (2, 5, 4)
    assert relative_error(out, ref_out) < 1e-5
    assert relative_error(state, ref_state) < 1e-5
    for name in SCAN_INPUTS:
        assert grads[name].shape == inputs[name].shape
        assert relative_error(grads[name], ref_grads[name]) < 1e-5, name


def test_parallel_scan_without_optional_inputs_matches_reference():
    inputs = scan_inputs(batch=3, channels=4, state=6, length=45, softplus=False)
    core = {name: inputs[name] for name in ("u", "delta", "A", "B", "C")}
    out_weight, state_weight = torch.randn(3, 4, 45), torch.randn(3, 4, 6)
    (out, state, grads), (ref_out, ref_state, ref_grads) = (
        run_scan(scan, core, out_weight, state_weight) for scan in (selective_scan_parallel, selective_scan_reference)
    )
    assert relative_error(out, ref_out) < 1e-5
    assert relative_error(state, ref_state) < 1e-5
    for name in core:
        assert relative_error(grads[name], ref_grads[name]) < 1e-5, name


def test_reference_scan_matches_a_hand_computed_recurrence():
    # One channel, one state, L = 3: h_t = exp(d_t a) h_{t-1} + d_t b_t u_t, y_t = c_t h_t + D u_t.
    u, delta, b, c = [1.0, 2.0, -1.0], [0.5, 1.0, 0.25], [1.0, 0.5, 2.0], [2.0, 1.0, -1.0]
    a, skip = -1.0, 0.5
    h, expected = 0.0, []
    for t in range(3):
        h = math.exp(delta[t] * a) * h + delta[t] * b[t] * u[t]
        expected.append(c[t] * h + skip * u[t])
    args = (
        torch.tensor([[u]]), torch.tensor([[delta]]), torch.tensor([[a]]),
        torch.tensor([[b]]), torch.tensor([[c]]), torch.tensor([skip]),
    )
    for scan in (selective_scan_reference, selective_scan_parallel):
        out, last = scan(*args, return_last_state=True)
        torch.testing.assert_close(out, torch.tensor([[expected]]))
        torch.testing.assert_close(last, torch.tensor([[[h]]]))


def test_parallel_scan_long_sequence_forward_matches_reference():
    inputs = scan_inputs(batch=1, channels=3, state=2, length=301, softplus=True)
    with torch.no_grad():
        out = selective_scan_parallel(**inputs, delta_softplus=True)
        ref = selective_scan_reference(**inputs, delta_softplus=True)
    assert relative_error(out, ref) < 1e-5


@pytest.mark.parametrize("optional", [True, False])
def test_scan_without_autograd_in_channel_blocks_matches_the_whole_scan(monkeypatch, optional):
    """Under no_grad the channels go in blocks of SCAN_BLOCK_BYTES of states: 7 channels of
    (L=20, batch 2, N=4) states are 640 bytes each, so 1500 bytes give blocks of 2, 2, 2, 1."""
    inputs = scan_inputs(batch=2, channels=7, state=4, length=20, softplus=True)
    if not optional:
        inputs = {name: inputs[name] for name in ("u", "delta", "A", "B", "C")}
    with torch.no_grad():
        whole = selective_scan_parallel(**inputs, delta_softplus=optional, return_last_state=True)
        blocks = []
        real_scan = mamba_module._scan_channels
        monkeypatch.setattr(
            mamba_module, "_scan_channels", lambda u, *rest: blocks.append(u.shape[1]) or real_scan(u, *rest)
        )
        monkeypatch.setattr(mamba_module, "SCAN_BLOCK_BYTES", 1500)
        blocked = selective_scan_parallel(**inputs, delta_softplus=optional, return_last_state=True)
        ref = selective_scan_reference(**inputs, delta_softplus=optional, return_last_state=True)
    assert blocks == [2, 2, 2, 1]
    torch.testing.assert_close(blocked[0], whole[0], rtol=1e-6, atol=1e-6)  # the contractions batch differently
    torch.testing.assert_close(blocked[1], whole[1], rtol=1e-6, atol=1e-6)
    assert relative_error(blocked[0], ref[0]) < 1e-5 and relative_error(blocked[1], ref[1]) < 1e-5
    blocks.clear()
    run_scan(selective_scan_parallel, inputs, torch.randn(2, 7, 20), torch.randn(2, 7, 4), delta_softplus=optional)
    assert blocks == [7]  # with autograd, one scan over all channels (the states are kept for backward)


def test_scan_keeps_the_input_dtype():
    inputs = {k: v.to(torch.bfloat16) for k, v in scan_inputs(2, 3, 4, 9, softplus=True).items()}
    out = selective_scan(**inputs, delta_softplus=True, backend="parallel")
    assert out.dtype == torch.bfloat16
    ref = selective_scan_reference(**inputs, delta_softplus=True)
    assert relative_error(out.float(), ref.float()) < 1e-2


def test_backend_dispatch_and_errors():
    inputs = scan_inputs(2, 3, 4, 10, softplus=True)
    auto = selective_scan(**inputs, delta_softplus=True)  # CPU tensors: the parallel scan
    torch.testing.assert_close(auto, selective_scan_parallel(**inputs, delta_softplus=True), rtol=0, atol=0)
    reference = selective_scan(**inputs, delta_softplus=True, backend="reference")
    torch.testing.assert_close(reference, selective_scan_reference(**inputs, delta_softplus=True), rtol=0, atol=0)
    with pytest.raises(UserInputError, match="mamba_ssm"):
        selective_scan(**inputs, backend="cuda")
    with pytest.raises(UserInputError, match="backend must be one of"):
        selective_scan(**inputs, backend="loop")
    with pytest.raises(UserInputError, match=r"B must be \(batch, N, L\)"):
        selective_scan_parallel(**{**inputs, "B": inputs["B"][..., :-1]})


def test_mixer_matches_mambapy_outputs_and_gradients():
    d_model, d_state, length = 24, 8, 37  # L not a power of two (mambapy pads to 64 inside)
    ours = Mamba(d_model, d_state=d_state, d_conv=4, expand=2, scan_backend="parallel")
    theirs = MambaBlock(
        MambaConfig(d_model=d_model, n_layers=1, d_state=d_state, expand_factor=2, d_conv=4, pscan=True)
    )
    assert set(ours.state_dict()) == set(theirs.state_dict())  # same names: the weights map one to one
    theirs.load_state_dict(ours.state_dict())
    x = torch.randn(3, length, d_model)
    x_ours, x_theirs = x.clone().requires_grad_(), x.clone().requires_grad_()
    out, ref = ours(x_ours), theirs(x_theirs)
    assert out.shape == (3, length, d_model)
    assert relative_error(out, ref) < 1e-5
    weight = torch.randn_like(out)
    (out * weight).sum().backward()
    (ref * weight).sum().backward()
    assert relative_error(x_ours.grad, x_theirs.grad) < 1e-5
    their_params = dict(theirs.named_parameters())
    for name, param in ours.named_parameters():
        assert relative_error(param.grad, their_params[name].grad) < 1e-4, name


def test_mixer_reference_and_parallel_backends_agree():
    mixer = Mamba(16, scan_backend="parallel")
    x = torch.randn(2, 21, 16)
    parallel = mixer(x)
    mixer.scan_backend = "reference"
    assert relative_error(parallel, mixer(x)) < 1e-5


def test_mixer_parameters_have_mamba_ssm_names_and_shapes():
    mixer = Mamba(40, d_state=8, d_conv=3, expand=2)  # d_inner 80, dt_rank ceil(40/16) = 3
    shapes = {name: tuple(p.shape) for name, p in mixer.named_parameters()}
    assert shapes == {
        "in_proj.weight": (160, 40),
        "conv1d.weight": (80, 1, 3),
        "conv1d.bias": (80,),
        "x_proj.weight": (3 + 16, 80),
        "dt_proj.weight": (80, 3),
        "dt_proj.bias": (80,),
        "A_log": (80, 8),
        "D": (80,),
        "out_proj.weight": (40, 80),
    }
    with_bias = Mamba(40, bias=True, conv_bias=False)
    assert with_bias.in_proj.bias is not None and with_bias.out_proj.bias is not None and with_bias.conv1d.bias is None


def test_mixer_initialisation_follows_mamba_ssm():
    dt_min, dt_max = 1e-3, 1e-1
    mixer = Mamba(256, d_state=16, dt_min=dt_min, dt_max=dt_max)  # 512 channels of dt
    assert mixer.dt_rank == 16
    bound = mixer.dt_rank**-0.5
    weight = mixer.dt_proj.weight
    assert weight.abs().max() <= bound and weight.abs().max() > 0.9 * bound
    dt = F.softplus(mixer.dt_proj.bias)  # the bias is the inverse softplus of dt
    assert dt.min() >= dt_min * (1 - 1e-5) and dt.max() <= dt_max * (1 + 1e-5)
    log_dt = dt.log()  # log-uniform on [log dt_min, log dt_max]: the mean sits at the middle
    assert abs(log_dt.mean().item() - (math.log(dt_min) + math.log(dt_max)) / 2) < 0.3
    torch.testing.assert_close(mixer.A_log, torch.log(torch.arange(1, 17, dtype=torch.float32)).expand(512, 16))
    torch.testing.assert_close(mixer.D, torch.ones(512))
    assert mixer.A_log._no_weight_decay and mixer.D._no_weight_decay

    constant = Mamba(32, dt_init="constant", dt_scale=2.0)  # dt_rank 2
    torch.testing.assert_close(constant.dt_proj.weight, torch.full((64, 2), 2.0 * 2**-0.5))


def test_mixer_rejects_bad_settings_and_inputs():
    with pytest.raises(UserInputError, match="dt_init"):
        Mamba(16, dt_init="zeros")
    with pytest.raises(UserInputError, match="scan_backend"):
        Mamba(16, scan_backend="fast")
    with pytest.raises(UserInputError, match=r"\(batch, L, 16\)"):
        Mamba(16)(torch.randn(2, 5, 8))


def test_mixer_trains_under_bf16_autocast_close_to_fp32():
    """bf16 autocast (CPU here, the same code on CUDA without mamba_ssm): the projections run in
    bf16, the scan's recurrence stays fp32 inside, and the gradients stay within a few percent of
    fp32's (bf16 keeps 8 mantissa bits: ~0.4% per rounding)."""
    torch.manual_seed(0)
    mixer = Mamba(d_model=32, d_state=8)
    x = torch.randn(2, 40, 32)
    target = torch.randn(2, 40, 32)

    def loss_and_grads(autocast: bool):
        mixer.zero_grad()
        leaf = x.clone().requires_grad_()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
            out = mixer(leaf)
        ((out.float() - target) ** 2).mean().backward()
        grads = {"x": leaf.grad}
        grads.update({name: p.grad.clone() for name, p in mixer.named_parameters()})
        return out, grads

    out_fp32, grads_fp32 = loss_and_grads(autocast=False)
    out_bf16, grads_bf16 = loss_and_grads(autocast=True)
    assert out_bf16.dtype == torch.bfloat16
    assert relative_error(out_bf16.float(), out_fp32) < 2e-2
    for name, grad in grads_fp32.items():
        assert torch.isfinite(grads_bf16[name]).all(), name
        assert relative_error(grads_bf16[name], grad) < 5e-2, name
