"""Bottleneck Fusion Module (BFM): Transformer-Mamba blocks fusing the two encoder branches.

Paper Sec. III-B, eq. 3-6. The RGB-D map X_r and the depth map X_d (B, C, H, W) are summed
(eq. 3), flattened to tokens X (B, L, C) with L = H * W in row-major order, and passed through
``depth`` blocks, each::

    X = LN(X + MHA(X))            eq. 4, post-norm multi-head self-attention
    X = Mamba(X) [+ X]            eq. 5, no residual in the paper (``mamba_residual`` adds one)
    X = LN(X + MLP(X))            eq. 6, MLP ratio 4

and reshaped back to (B, C, H, W). The Mamba scan runs causally along the row-major token order.
Attention and MLP are timm's (``timm.layers.Attention`` with a biased qkv projection, which
calls ``F.scaled_dot_product_attention``, and ``timm.layers.Mlp`` with GELU).
"""
from __future__ import annotations

import torch
from timm.layers import Attention, Mlp
from torch import nn

from htmnet.core.errors import UserInputError
from htmnet.models.mamba import Mamba


class TransMambaBlock(nn.Module):
    """One Transformer-Mamba block on tokens (B, L, C) -> (B, L, C) (paper eq. 4-6).

    Args:
        dim: token width C.
        num_heads: attention heads (must divide ``dim``).
        mlp_ratio: MLP hidden width / C.
        d_state, d_conv, expand: Mamba mixer settings (state N, causal conv kernel, expansion E).
        mamba_residual: add X around the Mamba step; False is the paper's eq. 5.
        dropout: dropout on attention weights, attention output and MLP activations.
    """

    def __init__(
        self,
        dim: int,
        num_heads: int = 8,
        mlp_ratio: float = 4.0,
        d_state: int = 16,
        d_conv: int = 4,
        expand: int = 2,
        mamba_residual: bool = False,
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        if dim % num_heads:
            raise UserInputError(
                f"TransMambaBlock: num_heads={num_heads} must divide dim={dim} (heads = width / bfm.head_dim)"
            )
        self.mamba_residual = mamba_residual
        self.attn = Attention(dim, num_heads=num_heads, qkv_bias=True, attn_drop=dropout, proj_drop=dropout)
        self.norm1 = nn.LayerNorm(dim)
        self.mamba = Mamba(dim, d_state=d_state, d_conv=d_conv, expand=expand)
        self.mlp = Mlp(dim, hidden_features=int(dim * mlp_ratio), drop=dropout)
        self.norm2 = nn.LayerNorm(dim)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        tokens = self.norm1(tokens + self.attn(tokens))
        mixed = self.mamba(tokens)
        tokens = mixed + tokens if self.mamba_residual else mixed
        return self.norm2(tokens + self.mlp(tokens))


class BottleneckFusionModule(nn.Module):
    """Fuse two (B, C, H, W) maps: sum (eq. 3), ``depth`` TransMambaBlocks on tokens, reshape back.

    Args:
        dim: channels C of both maps.
        depth: number of blocks (the paper's best is 4 at the bottleneck).
        **block_kwargs: :class:`TransMambaBlock` settings.
    """

    def __init__(self, dim: int, depth: int, **block_kwargs) -> None:
        super().__init__()
        if depth < 1:
            raise UserInputError(f"BottleneckFusionModule: depth must be >= 1 (bfm.depth), got {depth}")
        self.dim = dim
        self.blocks = nn.Sequential(*(TransMambaBlock(dim, **block_kwargs) for _ in range(depth)))

    def forward(self, rgbd: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        if rgbd.shape != depth.shape or rgbd.dim() != 4 or rgbd.shape[1] != self.dim:
            raise UserInputError(
                f"BottleneckFusionModule expects two (B, {self.dim}, H, W) maps of one shape, "
                f"got {tuple(rgbd.shape)} and {tuple(depth.shape)}"
            )
        batch, channels, height, width = rgbd.shape
        tokens = (rgbd + depth).flatten(2).transpose(1, 2)  # (B, H*W, C), row-major
        tokens = self.blocks(tokens)
        return tokens.transpose(1, 2).reshape(batch, channels, height, width)
