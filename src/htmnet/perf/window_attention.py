"""Swin's (shifted-)window attention through the fused kernel, without a batch-sized mask.

timm's ``WindowAttention`` leaves Swin on its unfused path (``q @ k^T``, softmax, ``@ v``);
with its ``fused_attn`` flag it calls ``F.scaled_dot_product_attention``, but for a shifted
block it first expands the (windows, N, N) shift mask to every image of the batch and adds the
relative-position bias to it: a (batch x windows, heads, N, N) tensor written on every call (at
320x240 the first stage's 414 windows x 3 heads x 49 x 49 per image), which cost that block
more than the attention itself on the CPU. :class:`WindowAttentionSDPA` computes the same
products:

- the bias and the shift mask are added once per call at (windows, heads, N, N), and the fused
  kernel runs once per image of the batch against that mask (a loop over the batch's images, not
  over windows or tokens);
- on the CPU the kernel runs in fp32 whatever the autocast or the weights' dtype (its output
  returns in the dtype of the qkv projection): its 49-token windows of 8-channel heads are
  overhead-bound, and the CPU kernel is faster in fp32 than in bf16 there (measured at the first
  stage's shapes, one thread: 13.7 ms against 17.8 ms), as well as exact. On a GPU it runs in the
  autocast's dtype, where the fused kernels are fastest.

:func:`use_window_attention_sdpa` switches a network's timm ``WindowAttention`` modules to it
in place; parameters, buffers and state dict are untouched, and in fp32 the output equals
timm's unfused path to float rounding (a test compares them).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from timm.models.swin_transformer import WindowAttention
from torch import nn


class WindowAttentionSDPA(WindowAttention):
    """timm's ``WindowAttention`` with the forward described in this module's docstring."""

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        windows_in_batch, tokens, channels = x.shape
        qkv = self.qkv(x).reshape(windows_in_batch, tokens, 3, self.num_heads, -1).permute(2, 0, 3, 1, 4)
        if x.device.type == "cpu":  # fp32 whatever the autocast: faster for these small heads there, and exact
            with torch.autocast("cpu", enabled=False):
                out = self._attend(qkv.float(), mask)
        else:  # the GPU's fused kernels run fastest in the autocast's dtype
            out = self._attend(qkv, mask)
        out = out.to(qkv.dtype).transpose(1, 2).reshape(windows_in_batch, tokens, channels)
        return self.proj_drop(self.proj(out))

    def _attend(self, qkv: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
        """softmax(q k^T / sqrt(d) + bias (+ shift mask)) v per window: (windows in batch, heads, N, d)."""
        q, k, v = qkv.unbind(0)
        dropout = self.attn_drop.p if self.training else 0.0
        bias = self._get_rel_pos_bias().to(q.dtype)  # (1, heads, N, N)
        if mask is None:
            return F.scaled_dot_product_attention(q, k, v, attn_mask=bias, dropout_p=dropout)
        windows = mask.shape[0]
        attn_mask = bias + mask.to(q.dtype).unsqueeze(1)  # (windows, heads, N, N), shared by every image
        return torch.cat([
            F.scaled_dot_product_attention(q[first:first + windows], k[first:first + windows], v[first:first + windows],
                                           attn_mask=attn_mask, dropout_p=dropout)
            for first in range(0, q.shape[0], windows)
        ])


def use_window_attention_sdpa(net: nn.Module) -> int:
    """Switch every timm ``WindowAttention`` of ``net`` to :class:`WindowAttentionSDPA` (in place).

    Returns how many modules were switched.
    """
    switched = 0
    for module in net.modules():
        if type(module) is WindowAttention:
            module.__class__ = WindowAttentionSDPA
            switched += 1
    return switched
