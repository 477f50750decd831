"""HTMNet: dual-branch encoder -> branch fusion -> multi-scale fusion decoder.

Data flow at the paper's 240x320 input (B images; bottleneck fusion, MSFM decoder)::

    rgb (B,3,240,320), depth (B,1,240,320)
    encoder  Swin on cat(rgb, depth) (B,4,240,320)      ResNet-18 layout on depth (B,1,240,320)
      stage 1  (B, 24,120,160)                           (B, 24,120,160)     stride 2
      stage 2  (B, 48, 60, 80)                           (B, 48, 60, 80)     stride 4
      stage 3  (B, 96, 30, 40)                           (B, 96, 30, 40)     stride 8
      stage 4  (B,192, 15, 20)                           (B,192, 15, 20)     stride 16
    fusion   F1..F3 = sum of the branches (eq. 3)
             F4 = BFM: sum -> tokens (B,300,192) -> 4 x [LN(X+MHA), Mamba, LN(X+MLP)] (eq. 4-6)
                  -> (B,192,15,20)
    decoder  F2' = MSFM(F2, F1) (B,48,60,80); F3' = MSFM(F3, F2') (B,96,30,40);
             F4' = MSFM(F4, F3') (B,192,15,20)                                      (eq. 7-8)
             up1(F4')            -> (B,128, 30, 40)
             up2([., F3'])  224  -> (B,128, 60, 80)
             up3([., F2'])  176  -> (B,128,120,160)
             up4([., F1])   152  -> (B, 64,240,320)
             head                -> (B,  1,240,320), ReLU
    output   completed depth (B,1,240,320) in metres, >= 0
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from htmnet.core.errors import UserInputError


class HTMNet(nn.Module):
    """Depth completion network composed of an encoder, a fusion and a decoder module.

    Args:
        encoder: maps (rgb, depth) to two per-stage feature lists and exposes ``reductions``
            (e.g. :class:`~htmnet.models.encoder.DualBranchEncoder`).
        fusion: merges the two lists into one (:class:`~htmnet.models.fusion.AdditionFusion`,
            ``BottleneckFusion`` or ``LayerwiseFusion``).
        decoder: maps the fused list to (B, 1, H, W) (:class:`~htmnet.models.decoder.FusionDecoder`).

    Forward: rgb (B, 3, H, W) in [0, 1], depth (B, 1, H, W) in metres (0 = no measurement), any
    H, W. The inputs are zero-padded at the bottom and right to a multiple of the encoder's
    largest reduction (16) and the output is cropped back, so the result is (B, 1, H, W).
    ``mask`` (the object mask some baselines use) is accepted and ignored.
    """

    def __init__(self, encoder: nn.Module, fusion: nn.Module, decoder: nn.Module) -> None:
        super().__init__()
        self.encoder = encoder
        self.fusion = fusion
        self.decoder = decoder
        self.input_multiple = max(encoder.reductions)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        if rgb.dim() != 4 or rgb.shape[1] != 3 or depth.dim() != 4 or depth.shape[1] != 1:
            raise UserInputError(
                "HTMNet expects rgb (B, 3, H, W) and depth (B, 1, H, W), "
                f"got {tuple(rgb.shape)} and {tuple(depth.shape)}"
            )
        height, width = depth.shape[-2:]
        pad_h, pad_w = (-height) % self.input_multiple, (-width) % self.input_multiple
        if pad_h or pad_w:
            rgb = F.pad(rgb, (0, pad_w, 0, pad_h))
            depth = F.pad(depth, (0, pad_w, 0, pad_h))
        rgbd_features, depth_features = self.encoder(rgb, depth)
        completed = self.decoder(self.fusion(rgbd_features, depth_features))
        return completed[..., :height, :width]
