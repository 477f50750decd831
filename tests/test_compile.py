"""torch.compile of a Transformer-Mamba block: one graph, no break from our code (counted by
``torch._dynamo.explain``), in training and in inference; the scan's channel blocks only on the CPU."""
from __future__ import annotations

import pytest
import torch

import htmnet.models.mamba as mamba_module
from htmnet.models.bfm import transmamba_block
from htmnet.models.mamba import selective_scan_parallel
from tests.test_mamba import scan_inputs


@pytest.mark.parametrize("grad", [True, False], ids=["training", "inference"])
@pytest.mark.slow
def test_a_bfm_block_compiles_into_one_graph_without_breaks(grad):
    """Before: 11 graphs, 10 breaks (the mamba_ssm import inside the forward pass, addcmul ``out=``
    into strided views of the scan)."""
    torch.manual_seed(0)
    block = transmamba_block(16, head_dim=8, d_state=4)
    tokens = torch.randn(1, 12, 16, requires_grad=grad)
    torch._dynamo.reset()
    with torch.set_grad_enabled(grad):
        explanation = torch._dynamo.explain(block)(tokens)
    reasons = [reason.reason.splitlines()[0] for reason in explanation.break_reasons]
    assert (explanation.graph_count, explanation.graph_break_count) == (1, 0), reasons


def test_scan_channel_blocks_run_on_the_cpu_only(monkeypatch):
    """Off the CPU (here the meta device) the no-grad scan goes over all channels at once."""
    inputs = scan_inputs(batch=2, channels=7, state=4, length=20, softplus=True)
    monkeypatch.setattr(mamba_module, "SCAN_BLOCK_BYTES", 1500)  # blocks of 2 channels on the CPU
    real_scan = mamba_module._scan_channels
    for device, expected in [("cpu", [2, 2, 2, 1]), ("meta", [7])]:
        blocks = []
        monkeypatch.setattr(mamba_module, "_scan_channels",
                            lambda u, *rest, blocks=blocks: blocks.append(u.shape[1]) or real_scan(u, *rest))
        with torch.no_grad():
            selective_scan_parallel(**{k: v.to(device) for k, v in inputs.items()}, delta_softplus=True)
        assert blocks == expected, device
