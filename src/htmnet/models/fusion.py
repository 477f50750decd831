"""How the two encoder branches are merged, stage by stage (the ``fusion=`` config group).

All three take the per-stage feature lists of :class:`~htmnet.models.encoder.DualBranchEncoder`
(RGB-D branch, depth branch; widths ``channels``) and return one fused map per stage.

- :class:`AdditionFusion` (``fusion=none``): element-wise sum at every stage (TDCNet's encoder).
- :class:`BottleneckFusion` (``fusion=bottleneck``, the paper's choice, Fig. "fusion methods" a):
  sum at stages 1-3, a Bottleneck Fusion Module of ``num_blocks`` blocks at stage 4.
- :class:`LayerwiseFusion` (``fusion=layerwise``, Fig. "fusion methods" b): BFMs at the stages,
  each on its stage's width.

``num_blocks`` (the config key ``bfm.depth``) has one meaning in both: the number of
Transformer-Mamba blocks in the network. The bottleneck fusion stacks them at stage 4; the
layer-wise fusion spreads them over the stages deepest-first (:func:`layerwise_placement`): 4 is
one block per stage (the paper's LWF), 6 adds a second block at the two deepest stages, 2 puts
one block at each of stages 3 and 4 (stages 1-2 then add their branches, as the bottleneck
fusion's shallow stages do).

Both build their blocks with one block factory (``block``, :data:`~htmnet.models.bfm.BlockFactory`),
called at each block's width: the settings (head width, MLP ratio, Mamba state/conv/expand,
residual flag, dropout) are given once, in the factory, so the same settings give the same block
at the same width; see :func:`~htmnet.models.bfm.transmamba_block`.
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from htmnet.core.errors import ArgumentError, UserInputError
from htmnet.models.bfm import BlockFactory, BottleneckFusionModule, transmamba_block


def layerwise_placement(num_blocks: int, stages: int) -> tuple[int, ...]:
    """Blocks per stage (shallowest first) for ``num_blocks`` blocks spread deepest-first over ``stages``.

    Every stage gets ``num_blocks // stages`` blocks and the ``num_blocks % stages`` deepest stages
    one more: (2, 4 stages) -> (0, 0, 1, 1); 4 -> (1, 1, 1, 1); 6 -> (1, 1, 2, 2); 9 -> (2, 2, 2, 3).
    """
    if num_blocks < 1:
        raise ArgumentError(f"{{num_blocks}} must be >= 1 (the number of fusion blocks), got {num_blocks}",
                            "num_blocks")
    base, extra = divmod(num_blocks, stages)
    return tuple(base + (stage >= stages - extra) for stage in range(stages))


class StageSum(nn.Module):
    """Element-wise sum of the two branches' maps: a stage that has no fusion block."""

    def forward(self, rgbd: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        return rgbd + depth


def _check_features(
    name: str, channels: Sequence[int], rgbd: Sequence[torch.Tensor], depth: Sequence[torch.Tensor]
) -> None:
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

    def forward(
        self, rgbd_features: Sequence[torch.Tensor], depth_features: Sequence[torch.Tensor]
    ) -> list[torch.Tensor]:
        _check_features(type(self).__name__, self.channels, rgbd_features, depth_features)
        return [x_rgbd + x_depth for x_rgbd, x_depth in zip(rgbd_features, depth_features)]


class BottleneckFusion(nn.Module):
    """Sum at stages 1..n-1, a :class:`BottleneckFusionModule` of ``num_blocks`` blocks at the last stage.

    Args:
        channels: per-stage widths (the bottleneck is ``channels[-1]``).
        num_blocks: blocks in the bottleneck stack (``bfm.depth``; paper: 2, 4 or 6, 4 is its best).
        block: the block factory (default: the paper's block, 24-wide heads).
    """

    def __init__(self, channels: Sequence[int], num_blocks: int = 4, block: BlockFactory = transmamba_block) -> None:
        super().__init__()
        self.channels = tuple(channels)
        self.bottleneck = BottleneckFusionModule(self.channels[-1], num_blocks, block)

    def forward(
        self, rgbd_features: Sequence[torch.Tensor], depth_features: Sequence[torch.Tensor]
    ) -> list[torch.Tensor]:
        _check_features(type(self).__name__, self.channels, rgbd_features, depth_features)
        shallow = [x_rgbd + x_depth for x_rgbd, x_depth in zip(rgbd_features[:-1], depth_features[:-1])]
        return [*shallow, self.bottleneck(rgbd_features[-1], depth_features[-1])]


class LayerwiseFusion(nn.Module):
    """``num_blocks`` Transformer-Mamba blocks spread over the stages deepest-first, each on its stage's width.

    Args:
        channels: per-stage widths.
        num_blocks: blocks in the network (``bfm.depth``), placed by :func:`layerwise_placement`:
            4 (default) is the paper's layer-wise fusion, one block per stage. A stage that gets
            none adds its two maps.
        block: the block factory, called at each stage's width (default: the paper's block).

    ``blocks_per_stage`` holds the placement; ``stages[i]`` is stage ``i + 1``'s
    :class:`BottleneckFusionModule` or :class:`StageSum`.
    """

    def __init__(self, channels: Sequence[int], num_blocks: int = 4, block: BlockFactory = transmamba_block) -> None:
        super().__init__()
        self.channels = tuple(channels)
        self.blocks_per_stage = layerwise_placement(num_blocks, len(self.channels))
        self.stages = nn.ModuleList(
            BottleneckFusionModule(width, blocks, block) if blocks else StageSum()
            for width, blocks in zip(self.channels, self.blocks_per_stage)
        )

    def forward(
        self, rgbd_features: Sequence[torch.Tensor], depth_features: Sequence[torch.Tensor]
    ) -> list[torch.Tensor]:
        _check_features(type(self).__name__, self.channels, rgbd_features, depth_features)
        return [stage(x_rgbd, x_depth) for stage, x_rgbd, x_depth in zip(self.stages, rgbd_features, depth_features)]


# the fusions that build Transformer-Mamba blocks
FUSIONS_WITH_BLOCKS = (BottleneckFusion.__name__, LayerwiseFusion.__name__)
