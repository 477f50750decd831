"""How the two encoder branches are merged, stage by stage (the ``fusion=`` config group).

All three take the per-stage feature lists of :class:`~htmnet.models.encoder.DualBranchEncoder`
(RGB-D branch, depth branch; widths ``channels``) and return one fused map per stage.

- :class:`AdditionFusion` (``fusion=none``): element-wise sum at every stage (TDCNet's encoder).
- :class:`BottleneckFusion` (``fusion=bottleneck``, the paper's choice, Fig. "fusion methods" a):
  sum at stages 1-3, a Bottleneck Fusion Module of ``depth`` blocks at stage 4.
- :class:`LayerwiseFusion` (``fusion=layerwise``, Fig. "fusion methods" b): BFMs at the stages,
  each on its stage's width.

``depth`` (``bfm.depth``) has one meaning in both: the number of Transformer-Mamba blocks in the
network. The bottleneck fusion stacks them at stage 4; the layer-wise fusion spreads them over the
stages deepest-first (:func:`layerwise_placement`): 4 is one block per stage (the paper's LWF),
6 adds a second block at the two deepest stages, 2 puts one block at each of stages 3 and 4
(stages 1-2 then add their branches, as the bottleneck fusion's shallow stages do).

The block settings (head width, MLP ratio, Mamba state/conv/expand, residual flag, dropout) are
the same for the bottleneck and layer-wise variants, so that the same settings give the same
block at the same width: every block has ``C / head_dim`` attention heads of width ``head_dim``
(default 24: 8 heads at C = 192, 1/2/4/8 at the four stages); see
:class:`~htmnet.models.bfm.TransMambaBlock`.
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from htmnet.core.errors import UserInputError
from htmnet.models.bfm import BottleneckFusionModule


def heads_for(width: int, head_dim: int) -> int:
    """Attention heads of a block of ``width`` channels: ``width / head_dim`` (``bfm.head_dim``)."""
    if head_dim < 1 or width % head_dim:
        raise UserInputError(
            f"bfm.head_dim={head_dim} must divide every fused width (here {width}); "
            "choose a divisor of the encoder's first width, e.g. 24, 12 or 8"
        )
    return width // head_dim


def layerwise_placement(depth: int, stages: int) -> tuple[int, ...]:
    """Blocks per stage (shallowest first) for ``depth`` blocks spread deepest-first over ``stages``.

    Every stage gets ``depth // stages`` blocks and the ``depth % stages`` deepest stages one more:
    (2, 4 stages) -> (0, 0, 1, 1); 4 -> (1, 1, 1, 1); 6 -> (1, 1, 2, 2); 9 -> (2, 2, 2, 3).
    """
    if depth < 1:
        raise UserInputError(f"bfm.depth must be >= 1 (the number of fusion blocks), got {depth}")
    base, extra = divmod(depth, stages)
    return tuple(base + (stage >= stages - extra) for stage in range(stages))


class StageSum(nn.Module):
    """Element-wise sum of the two branches' maps: a stage that has no fusion block."""

    def forward(self, rgbd: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        return rgbd + depth


def _check_features(name: str, channels: Sequence[int], rgbd: Sequence[torch.Tensor], depth: Sequence[torch.Tensor]) -> None:
    if len(rgbd) != len(channels) or len(depth) != len(channels):
        raise UserInputError(
            f"{name}: expected {len(channels)} feature maps per branch (channels={list(channels)}), "
            f"got {len(rgbd)} RGB-D and {len(depth)} depth maps"
        )
    for stage, (width, x_rgbd, x_depth) in enumerate(zip(channels, rgbd, depth), start=1):
        if x_rgbd.shape != x_depth.shape or x_rgbd.shape[1] != width:
            raise UserInputError(
                f"{name}: stage {stage} needs two (B, {width}, H, W) maps of one shape, "
                f"got {tuple(x_rgbd.shape)} and {tuple(x_depth.shape)}"
            )


class AdditionFusion(nn.Module):
    """Element-wise sum of the two branches at every stage (no fusion module, TDCNet)."""

    def __init__(self, channels: Sequence[int]) -> None:
        super().__init__()
        self.channels = tuple(channels)

    def forward(self, rgbd_features: Sequence[torch.Tensor], depth_features: Sequence[torch.Tensor]) -> list[torch.Tensor]:
        _check_features(type(self).__name__, self.channels, rgbd_features, depth_features)
        return [x_rgbd + x_depth for x_rgbd, x_depth in zip(rgbd_features, depth_features)]


class BottleneckFusion(nn.Module):
    """Sum at stages 1..n-1, a :class:`BottleneckFusionModule` of ``depth`` blocks at the last stage.

    Args:
        channels: per-stage widths (the bottleneck is ``channels[-1]``).
        depth: blocks in the bottleneck stack (paper: 2, 4 or 6; 4 is its best).
        head_dim: width of each attention head (heads = ``channels[-1] / head_dim``).
        mlp_ratio, d_state, d_conv, expand, mamba_residual, dropout: block settings.
    """

    def __init__(
        self,
        channels: Sequence[int],
        depth: int = 4,
        head_dim: int = 24,
        mlp_ratio: float = 4.0,
        d_state: int = 16,
        d_conv: int = 4,
        expand: int = 2,
        mamba_residual: bool = False,
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        self.channels = tuple(channels)
        self.bottleneck = BottleneckFusionModule(
            self.channels[-1],
            depth,
            num_heads=heads_for(self.channels[-1], head_dim),
            mlp_ratio=mlp_ratio,
            d_state=d_state,
            d_conv=d_conv,
            expand=expand,
            mamba_residual=mamba_residual,
            dropout=dropout,
        )

    def forward(self, rgbd_features: Sequence[torch.Tensor], depth_features: Sequence[torch.Tensor]) -> list[torch.Tensor]:
        _check_features(type(self).__name__, self.channels, rgbd_features, depth_features)
        shallow = [x_rgbd + x_depth for x_rgbd, x_depth in zip(rgbd_features[:-1], depth_features[:-1])]
        return [*shallow, self.bottleneck(rgbd_features[-1], depth_features[-1])]


class LayerwiseFusion(nn.Module):
    """``depth`` Transformer-Mamba blocks spread over the stages deepest-first, each stage's on its width.

    Args:
        channels: per-stage widths.
        depth: blocks in the network (``bfm.depth``), placed by :func:`layerwise_placement`:
            4 (default) is the paper's layer-wise fusion, one block per stage. A stage that gets
            none adds its two maps.
        head_dim: width of each attention head (heads = stage width / head_dim).
        mlp_ratio, d_state, d_conv, expand, mamba_residual, dropout: block settings.

    ``blocks_per_stage`` holds the placement; ``stages[i]`` is stage ``i + 1``'s
    :class:`BottleneckFusionModule` or :class:`StageSum`.
    """

    def __init__(
        self,
        channels: Sequence[int],
        depth: int = 4,
        head_dim: int = 24,
        mlp_ratio: float = 4.0,
        d_state: int = 16,
        d_conv: int = 4,
        expand: int = 2,
        mamba_residual: bool = False,
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        self.channels = tuple(channels)
        self.blocks_per_stage = layerwise_placement(depth, len(self.channels))
        self.stages = nn.ModuleList(
            BottleneckFusionModule(
                width,
                blocks,
                num_heads=heads_for(width, head_dim),
                mlp_ratio=mlp_ratio,
                d_state=d_state,
                d_conv=d_conv,
                expand=expand,
                mamba_residual=mamba_residual,
                dropout=dropout,
            )
            if blocks
            else StageSum()
            for width, blocks in zip(self.channels, self.blocks_per_stage)
        )

    def forward(self, rgbd_features: Sequence[torch.Tensor], depth_features: Sequence[torch.Tensor]) -> list[torch.Tensor]:
        _check_features(type(self).__name__, self.channels, rgbd_features, depth_features)
        return [stage(x_rgbd, x_depth) for stage, x_rgbd, x_depth in zip(self.stages, rgbd_features, depth_features)]
