"""Bottleneck Fusion Module (BFM): Transformer-Mamba blocks fusing the two encoder branches.

Paper Sec. III-B, eq. 3-6. The RGB-D map X_r and the depth map X_d (B, C, H, W) are summed
(eq. 3), flattened to tokens X (B, L, C) with L = H * W in row-major order, and passed through
``num_blocks`` blocks, each::

    X = LN(X + MHA(X))            eq. 4, post-norm multi-head self-attention
    X = Mamba(X) [+ X]            eq. 5, no residual in the paper (``mamba_residual`` adds one)
    X = LN(X + MLP(X))            eq. 6, MLP ratio 4

and reshaped back to (B, C, H, W). The Mamba scan runs causally along the row-major token order.
Attention and MLP are timm's (``timm.layers.Attention`` with a biased qkv projection, which
calls ``F.scaled_dot_product_attention``, and ``timm.layers.Mlp`` with GELU).

The block settings are given once, as a *block factory*: a callable that builds one block of a
given width (:data:`BlockFactory`). :func:`transmamba_block` is the paper's, with one attention
head width everywhere; the config passes it as ``functools.partial(transmamba_block, head_dim=...,
...)`` (``bfm.block``, ``_partial_: true``), and both fusions call it at each block's width.
"""
from __future__ import annotations

from collections.abc import Callable

import torch
from timm.layers import Attention, Mlp
from torch import nn

from htmnet.core.errors import ArgumentError, UserInputError
from htmnet.models.mamba import Mamba


class TransMambaBlock(nn.Module):
    """One Transformer-Mamba block on tokens (B, L, C) -> (B, L, C) (paper eq. 4-6).

    Args:
        dim: token width C.
        num_heads: attention heads (must divide ``dim``).
        mlp_ratio: MLP hidden width / C.
        mamba_residual: add X around the Mamba step; False is the paper's eq. 5.
        dropout: dropout on attention weights, attention output and MLP activations.
        **mamba_settings: the :class:`~htmnet.models.mamba.Mamba` mixer's (``d_state`` N,
            ``d_conv`` causal conv kernel, ``expand`` E; its defaults 16, 4, 2).
    """

    def __init__(
        self,
        dim: int,
        num_heads: int = 8,
        mlp_ratio: float = 4.0,
        mamba_residual: bool = False,
        dropout: float = 0.0,
        **mamba_settings,
    ) -> None:
        super().__init__()
        if dim % num_heads:
            raise ArgumentError(f"TransMambaBlock: {{num_heads}}={num_heads} must divide {{dim}}={dim}",
                                "num_heads", "dim")
        self.mamba_residual = mamba_residual
        self.attn = Attention(dim, num_heads=num_heads, qkv_bias=True, attn_drop=dropout, proj_drop=dropout)
        self.norm1 = nn.LayerNorm(dim)
        self.mamba = Mamba(dim, **mamba_settings)
        self.mlp = Mlp(dim, hidden_features=int(dim * mlp_ratio), drop=dropout)
        self.norm2 = nn.LayerNorm(dim)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        tokens = self.norm1(tokens + self.attn(tokens))
        mixed = self.mamba(tokens)
        tokens = mixed + tokens if self.mamba_residual else mixed
        return self.norm2(tokens + self.mlp(tokens))


BlockFactory = Callable[[int], nn.Module]
"""Builds one fusion block of the given width: (B, L, C) tokens -> (B, L, C)."""


def heads_for(width: int, head_dim: int) -> int:
    """Attention heads of a block of ``width`` channels: ``width / head_dim`` (``bfm.head_dim``)."""
    if head_dim < 1 or width % head_dim:
        raise ArgumentError(
            f"{{head_dim}}={head_dim} must divide every fused width (here {width}); "
            "choose a divisor of the encoder's first width, e.g. 24, 12 or 8", "head_dim"
        )
    return width // head_dim


def transmamba_block(dim: int, head_dim: int = 24, **settings) -> TransMambaBlock:
    """The paper's block factory: a :class:`TransMambaBlock` of width ``dim`` with ``dim / head_dim``
    heads of width ``head_dim`` (default 24: 8 heads at C = 192, 1/2/4/8 at the four stages), so
    the same settings give the same block at the same width in both fusions.

    ``settings``: the other :class:`TransMambaBlock` arguments (mlp_ratio, mamba_residual,
    dropout, and the Mamba mixer's d_state, d_conv, expand).
    """
    return TransMambaBlock(dim, num_heads=heads_for(dim, head_dim), **settings)


class BottleneckFusionModule(nn.Module):
    """Fuse two (B, C, H, W) maps: sum (eq. 3), ``num_blocks`` blocks on tokens, reshape back.

    Args:
        dim: channels C of both maps.
        num_blocks: number of blocks (the paper's best is 4 at the bottleneck).
        block: the block factory, called once per block with ``dim``.
    """

    def __init__(self, dim: int, num_blocks: int, block: BlockFactory = transmamba_block) -> None:
        super().__init__()
        if num_blocks < 1:
            raise ArgumentError(f"BottleneckFusionModule: {{num_blocks}} must be >= 1, got {num_blocks}", "num_blocks")
        self.dim = dim
        try:
            self.blocks = nn.Sequential(*(block(dim) for _ in range(num_blocks)))
        except ArgumentError as error:  # the factory's settings are those of the argument `block`
            raise error.renamed({name: f"block.{name}" for name in error.arguments}) from error

    def forward(self, rgbd: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """``rgbd``: the RGB-D branch's map X_r; ``depth``: the depth branch's map X_d (eq. 3)."""
        if rgbd.shape != depth.shape or rgbd.dim() != 4 or rgbd.shape[1] != self.dim:
            raise UserInputError(
                f"BottleneckFusionModule expects two (B, {self.dim}, H, W) maps of one shape, "
                f"got {tuple(rgbd.shape)} and {tuple(depth.shape)}"
            )
        batch, channels, height, width = rgbd.shape
        tokens = (rgbd + depth).flatten(2).transpose(1, 2)  # (B, H*W, C), row-major
        tokens = self.blocks(tokens)
        return tokens.transpose(1, 2).reshape(batch, channels, height, width)
