"""WindowAttentionSDPA: timm's Swin window attention, the same products through the fused kernel."""
from __future__ import annotations

import pytest
import torch
from timm.models.swin_transformer import SwinTransformerBlock, WindowAttention

from htmnet.perf.window_attention import WindowAttentionSDPA, use_window_attention_sdpa


def _shifted_block(seed: int = 0) -> SwinTransformerBlock:
    """A shifted Swin block over a 6x10 grid with 3x3 windows: 2 images x 8 windows (padded), a shift mask."""
    torch.manual_seed(seed)
    block = SwinTransformerBlock(dim=16, input_resolution=(6, 10), num_heads=2, window_size=3, shift_size=1)
    with torch.no_grad():  # a non-zero relative-position bias, so that a missing bias would show
        block.attn.relative_position_bias_table.normal_(0, 1)
    return block.eval()


@pytest.mark.parametrize("shift", [0, 1])
def test_equals_timms_unfused_attention_in_fp32(shift):
    block = _shifted_block()
    block.shift_size = (shift, shift)
    if not shift:
        block.attn_mask = None
    tokens = torch.randn(2, 6, 10, 16)
    with torch.no_grad():
        expected = block(tokens)
        assert use_window_attention_sdpa(block) == 1 and type(block.attn) is WindowAttentionSDPA
        torch.testing.assert_close(block(tokens), expected, rtol=1e-5, atol=1e-5)
    assert block.attn_mask is None if not shift else block.attn_mask.shape == (8, 9, 9)


def test_shift_mask_is_applied_per_image_not_across_the_batch():
    """Image 1's windows must see the mask of their own window index: swapping the images swaps the output."""
    block = _shifted_block(seed=1)
    use_window_attention_sdpa(block)
    tokens = torch.randn(2, 6, 10, 16)
    with torch.no_grad():
        both = block(tokens)
        single = torch.cat([block(tokens[1:]), block(tokens[:1])])
    torch.testing.assert_close(single, both.flip(0), rtol=1e-5, atol=1e-5)


def test_bf16_autocast_runs_the_kernel_in_fp32_and_gradients_flow():
    block = _shifted_block(seed=2)
    reference = _shifted_block(seed=2)
    use_window_attention_sdpa(block)
    tokens = torch.randn(2, 6, 10, 16)
    with torch.no_grad():
        exact = reference(tokens)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            fast = block(tokens).float()
            plain = reference(tokens).float()  # timm's own path, attention in bf16
    assert type(reference.attn) is WindowAttention
    # fp32 attention inside: no further from fp32 than timm's all-bf16 path (both keep bf16 linears)
    assert (fast - exact).abs().max() <= (plain - exact).abs().max() * 1.05
    block.train()
    tokens.requires_grad_(True)
    block(tokens).square().mean().backward()
    assert tokens.grad is not None and torch.isfinite(tokens.grad).all()
    assert block.attn.relative_position_bias_table.grad.abs().sum() > 0


def test_state_dict_is_unchanged():
    block = _shifted_block(seed=3)
    before = {key: value.clone() for key, value in block.state_dict().items()}
    use_window_attention_sdpa(block)
    after = block.state_dict()
    assert before.keys() == after.keys() and all(torch.equal(before[key], after[key]) for key in before)
