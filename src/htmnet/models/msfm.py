"""Multi-Scale Fusion Module (MSFM), paper Sec. III-C, eq. 7-8.

MSFM(F_i, F_{i-1}) fuses a stage's map with the (larger, narrower) map of the stage before::

    F^  = CR(AAP(F_{i-1}))                       adaptive average pool to F_i's size, channels repeated
    X   = F_i + F^
    SA  = Conv7x7([channel-max(X), channel-mean(X)])            -> (B, 1, H, W)
    CA  = Conv1x1(ReLU(Conv1x1(GAP(X))))   reduction 8         -> (B, C, 1, 1)
    Xw  = CS([SA + CA, X])                 channel shuffle: (SA+CA)_0, X_0, (SA+CA)_1, X_1, ...
    W   = sigmoid(DWConv3x3(Xw) + DWConv7x7(Xw))   each 2C -> C with groups=C, so output channel c
                                                   sees exactly the pair ((SA+CA)_c, X_c)
    out = Conv1x1(W * F_i) + Conv1x1((1 - W) * F^)

The channel repeat tiles F_{i-1}'s channels (``[x, x]`` for a width ratio of 2, as TDCNet's
``repeat``). The channel-attention hidden layer has a ReLU (TDCNet's). Spatial convolutions
zero-pad (TDCNet reflect-pads; zero padding keeps the module valid on maps smaller than the
kernel). All convolutions have biases.

Both average pools avoid ``adaptive_avg_pool2d``, whose CUDA backward has no deterministic kernel
(``trainer.deterministic=true`` raises on it): AAP is a plain ``avg_pool2d`` with kernel = stride
= the size ratio where the sizes divide (always in HTMNet: each stage halves the map; the result
is the same), and GAP a mean over the map (timm's ``FastAdaptiveAvgPool``). Sizes that do not
divide fall back to the adaptive pool.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from timm.layers.adaptive_avgmax_pool import FastAdaptiveAvgPool
from torch import nn

from htmnet.core.errors import ArgumentError, UserInputError


def interleave_channels(first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
    """Channel shuffle of ``[first, second]`` with two groups: first_0, second_0, first_1, ..."""
    return F.channel_shuffle(torch.cat([first, second], dim=1), 2)


def average_pool_to(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """``F.adaptive_avg_pool2d(x, size)``, as a deterministic ``avg_pool2d`` where the sizes divide."""
    height, width = x.shape[-2:]
    if height % size[0] or width % size[1]:
        return F.adaptive_avg_pool2d(x, size)
    kernel = (height // size[0], width // size[1])
    return F.avg_pool2d(x, kernel, stride=kernel)


class MultiScaleFusionModule(nn.Module):
    """MSFM(F_i, F_{i-1}) of eq. 7-8: (B, C, H, W), (B, C', H', W') -> (B, C, H, W).

    Args:
        channels: C, the width of F_i and of the output.
        prev_channels: C', the width of F_{i-1}; C must be a multiple of it (2 in HTMNet).
        reduction: channel-attention reduction (8, TDCNet's).
    """

    def __init__(self, channels: int, prev_channels: int, reduction: int = 8) -> None:
        super().__init__()
        if channels % prev_channels:
            raise UserInputError(
                f"MultiScaleFusionModule: channels={channels} must be a multiple of prev_channels={prev_channels} "
                "for the channel repeat"
            )
        if not 1 <= reduction <= channels:
            raise ArgumentError(
                f"MultiScaleFusionModule: need 1 <= {{reduction}} <= channels={channels}, got {reduction}", "reduction"
            )
        self.channels = channels
        self.prev_channels = prev_channels
        self.channel_repeat = channels // prev_channels
        self.spatial_attention = nn.Conv2d(2, 1, kernel_size=7, padding=3)
        self.channel_attention = nn.Sequential(
            FastAdaptiveAvgPool(flatten=False),  # GAP: a mean, deterministic on CUDA
            nn.Conv2d(channels, channels // reduction, kernel_size=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(channels // reduction, channels, kernel_size=1),
        )
        self.weight_conv3 = nn.Conv2d(2 * channels, channels, kernel_size=3, padding=1, groups=channels)
        self.weight_conv7 = nn.Conv2d(2 * channels, channels, kernel_size=7, padding=3, groups=channels)
        self.current_proj = nn.Conv2d(channels, channels, kernel_size=1)
        self.previous_proj = nn.Conv2d(channels, channels, kernel_size=1)

    def forward(self, current: torch.Tensor, previous: torch.Tensor) -> torch.Tensor:
        if current.dim() != 4 or current.shape[1] != self.channels:
            raise UserInputError(
                f"MultiScaleFusionModule: F_i must be (B, {self.channels}, H, W), got {tuple(current.shape)}"
            )
        if previous.dim() != 4 or previous.shape[1] != self.prev_channels or previous.shape[0] != current.shape[0]:
            raise UserInputError(
                f"MultiScaleFusionModule: F_(i-1) must be (B, {self.prev_channels}, H', W'), "
                f"got {tuple(previous.shape)}"
            )
        previous = average_pool_to(previous, tuple(current.shape[-2:])).repeat(1, self.channel_repeat, 1, 1)
        fused = current + previous
        spatial = self.spatial_attention(
            torch.cat([fused.amax(dim=1, keepdim=True), fused.mean(dim=1, keepdim=True)], dim=1)
        )
        attention = spatial + self.channel_attention(fused)
        paired = interleave_channels(attention, fused)
        weight = torch.sigmoid(self.weight_conv3(paired) + self.weight_conv7(paired))
        return self.current_proj(weight * current) + self.previous_proj((1 - weight) * previous)
