"""Multi-scale fusion decoder (paper Sec. III-C): MSFM down-fusion cascade, then TDCNet's up path.

With encoder maps F1..F4 (strides 2/4/8/16, widths 24/48/96/192; F4 the fused bottleneck):

1. Down-fusion (``use_msfm``): F2' = MSFM(F2, F1), F3' = MSFM(F3, F2'), F4' = MSFM(F4, F3')
   (paper eq. 7-8). Without it (the ablation "without MSFM") F2', F3', F4' are F2, F3, F4.
2. Up path (TDCNet's ``UpSampleBN``): each block runs [Conv3x3-BN-LeakyReLU] x2 at its input
   width with a residual, then ConvTranspose2d(k=2, s=2)-BN-ReLU to its output width:
   up1(F4') stride 16 -> 8; up2([., F3']) -> 4; up3([., F2']) -> 2; up4([., F1]) -> 1.
3. Head: Conv3x3-BN-ReLU, Conv3x3 -> 1 channel, ReLU (non-negative depth).

Convolutions keep their biases in front of BN (as TDCNet, whose parameter count this matches) and
take TDCNet's He-normal fan-out initialisation; BN starts at weight 1, bias 0.

``tdcnet_bn_eps``: TDCNet's ``models/model.py`` builds the BN after each up-sampling
ConvTranspose2d and the head's BN as ``nn.BatchNorm2d(c, c)``, whose second argument is ``eps``:
those BNs divide by ``sqrt(var + c)`` (eps 128 in up1-up3, 64 in up4 and the head), which damps
their outputs strongly. HTMNet's authors trained on that code; ``tdcnet_bn_eps=True`` reproduces
it. The default is PyTorch's eps 1e-5 (what the code meant).
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from htmnet.core.errors import ArgumentError, UserInputError
from htmnet.models.msfm import MultiScaleFusionModule


def _bn_eps(channels: int, tdcnet_bn_eps: bool) -> float:
    """BN eps: ``channels`` as TDCNet's ``BatchNorm2d(c, c)``, or PyTorch's default 1e-5."""
    return float(channels) if tdcnet_bn_eps else 1e-5


class UpsampleBlock(nn.Module):
    """[Conv3x3-BN-LeakyReLU] x2 + residual at ``in_channels``, then 2x ConvTranspose-BN-ReLU.

    ``tdcnet_bn_eps``: the up-sampling BN takes ``eps = out_channels`` (TDCNet's
    ``BatchNorm2d(c, c)``) instead of 1e-5.
    """

    def __init__(self, in_channels: int, out_channels: int, tdcnet_bn_eps: bool = False) -> None:
        super().__init__()
        self.refine = nn.Sequential(
            nn.Conv2d(in_channels, in_channels, kernel_size=3, padding=1),
            nn.BatchNorm2d(in_channels),
            nn.LeakyReLU(),
            nn.Conv2d(in_channels, in_channels, kernel_size=3, padding=1),
            nn.BatchNorm2d(in_channels),
            nn.LeakyReLU(),
        )
        self.upsample = nn.Sequential(
            nn.ConvTranspose2d(in_channels, out_channels, kernel_size=2, stride=2),
            nn.BatchNorm2d(out_channels, eps=_bn_eps(out_channels, tdcnet_bn_eps)),
            nn.ReLU(inplace=True),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.upsample(self.refine(x) + x)


class FusionDecoder(nn.Module):
    """Decoder from four encoder maps to depth (B, 1, H, W) at 2x the first map's size.

    Args:
        encoder_channels: widths of F1..F4 (each twice the previous when ``use_msfm``).
        up_channels: output widths of up1..up4 (TDCNet: 128, 128, 128, 64).
        use_msfm: run the MSFM down-fusion cascade (False: the "without MSFM" ablation).
        msfm_reduction: MSFM channel-attention reduction.
        output_init_depth: depth in metres the untrained network predicts everywhere: the head's
            last convolution starts with zero weights and this bias. (TDCNet's He-normal start
            leaves most pixels below zero, where the final ReLU passes no gradient; our choice.)
        tdcnet_bn_eps: the up-sampling and head BNs use eps = their width, as TDCNet's
            ``BatchNorm2d(c, c)`` (see the module docstring); False: eps 1e-5.
    """

    def __init__(
        self,
        encoder_channels: Sequence[int] = (24, 48, 96, 192),
        up_channels: Sequence[int] = (128, 128, 128, 64),
        use_msfm: bool = True,
        msfm_reduction: int = 8,
        output_init_depth: float = 1.0,
        tdcnet_bn_eps: bool = False,
    ) -> None:
        super().__init__()
        self.encoder_channels = tuple(encoder_channels)
        if len(self.encoder_channels) != 4 or len(up_channels) != 4:
            raise ArgumentError(
                f"FusionDecoder: {{encoder_channels}} ({list(encoder_channels)}) and {{up_channels}} "
                f"({list(up_channels)}) need four entries", "encoder_channels", "up_channels"
            )
        self.use_msfm = use_msfm
        try:
            self.msfm = nn.ModuleList(
                MultiScaleFusionModule(width, prev_width, msfm_reduction)
                for prev_width, width in zip(self.encoder_channels[:-1], self.encoder_channels[1:])
            ) if use_msfm else None
        except ArgumentError as error:
            raise error.renamed({"reduction": "msfm_reduction"}) from error
        f1, f2, f3, f4 = self.encoder_channels
        self.up1 = UpsampleBlock(f4, up_channels[0], tdcnet_bn_eps)
        self.up2 = UpsampleBlock(up_channels[0] + f3, up_channels[1], tdcnet_bn_eps)
        self.up3 = UpsampleBlock(up_channels[1] + f2, up_channels[2], tdcnet_bn_eps)
        self.up4 = UpsampleBlock(up_channels[2] + f1, up_channels[3], tdcnet_bn_eps)
        self.head = nn.Sequential(
            nn.Conv2d(up_channels[3], up_channels[3], kernel_size=3, padding=1),
            nn.BatchNorm2d(up_channels[3], eps=_bn_eps(up_channels[3], tdcnet_bn_eps)),
            nn.ReLU(inplace=True),
            nn.Conv2d(up_channels[3], 1, kernel_size=3, padding=1),
            nn.ReLU(inplace=True),
        )
        for module in self.modules():
            if isinstance(module, nn.Conv2d):
                nn.init.kaiming_normal_(module.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(module, nn.BatchNorm2d):
                nn.init.ones_(module.weight)
                nn.init.zeros_(module.bias)
        nn.init.zeros_(self.head[-2].weight)
        nn.init.constant_(self.head[-2].bias, output_init_depth)

    def forward(self, features: Sequence[torch.Tensor]) -> torch.Tensor:
        if len(features) != 4 or any(f.shape[1] != c for f, c in zip(features, self.encoder_channels)):
            raise UserInputError(
                f"FusionDecoder expects four maps of widths {list(self.encoder_channels)}, "
                f"got {[tuple(f.shape) for f in features]}"
            )
        f1, f2, f3, f4 = features
        if self.msfm is not None:
            f2 = self.msfm[0](f2, f1)
            f3 = self.msfm[1](f3, f2)
            f4 = self.msfm[2](f4, f3)
        x = self.up1(f4)
        x = self.up2(torch.cat([x, f3], dim=1))
        x = self.up3(torch.cat([x, f2], dim=1))
        x = self.up4(torch.cat([x, f1], dim=1))
        return self.head(x)
