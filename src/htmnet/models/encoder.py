"""Dual-branch Transformer-CNN encoder (paper Sec. III-A, sizes from TDCNet's released code).

- Transformer branch on RGB-D (rgb and depth stacked, 4 channels): a Swin Transformer with patch
  size 2 and embed dim ``channels[0]``, built by timm (``swin_tiny_patch4_window7_224`` layout
  with the sizes overridden, ``strict_img_size=False`` so one model takes any input size). timm
  returns NHWC maps; they are permuted to NCHW. timm's Swin MLP uses GELU (TDCNet's: ReLU).
- CNN branch on depth (1 channel): timm's ResNet-18 layout (BasicBlock, 2-2-2-2) with stage
  widths ``channels`` and the stem max-pool replaced by identity, so its stage outputs have the
  Swin branch's strides. Every BN starts at weight 1, bias 0, as TDCNet's ``models/model.py``
  sets them (``m.weight.data.fill_(1)`` over all modules); timm's default ``zero_init_last=True``
  would start the last BN of every block at 0, so it is turned off.

Both branches train from scratch (no pretrained weights, as in the lineage). The encoder exposes
the timm feature contract, ``channels`` and ``reductions``, so another encoder with the same
attributes and ``forward(rgb, depth) -> (rgbd_features, depth_features)`` can replace it.
"""
from __future__ import annotations

from collections.abc import Sequence

import timm
import torch
from torch import nn

from htmnet.core.errors import ArgumentError, UserInputError


class DualBranchEncoder(nn.Module):
    """Swin on RGB-D and a ResNet-18 layout on depth; four stages at strides 2/4/8/16.

    Args:
        img_size: (H, W) the Swin is built for; other sizes run too. timm shrinks a window that is
            larger than a stage's map at this size, so it also fixes the window sizes and the
            relative-position tables: build at the size you train on.
        channels: stage widths; must be (c, 2c, 4c, 8c) since Swin doubles its width per stage.
        swin_depths, swin_num_heads, window_size, mlp_ratio, drop_path_rate: Swin settings.

    Forward: rgb (B, 3, H, W) in [0, 1] and depth (B, 1, H, W) in metres, with H and W multiples
    of 16, -> two lists of four maps (B, channels[i], H / reductions[i], W / reductions[i]).
    """

    swin_variant = "swin_tiny_patch4_window7_224"
    resnet_variant = "resnet18"

    def __init__(
        self,
        img_size: Sequence[int] = (240, 320),
        channels: Sequence[int] = (24, 48, 96, 192),
        swin_depths: Sequence[int] = (2, 2, 6, 2),
        swin_num_heads: Sequence[int] = (3, 6, 12, 24),
        window_size: int = 7,
        mlp_ratio: float = 4.0,
        drop_path_rate: float = 0.1,
    ) -> None:
        super().__init__()
        channels = tuple(int(c) for c in channels)
        if len(channels) != 4 or any(c != channels[0] * 2**i for i, c in enumerate(channels)):
            raise ArgumentError(f"DualBranchEncoder: {{channels}} must be (c, 2c, 4c, 8c), got {list(channels)}",
                                "channels")
        if len(swin_depths) != 4 or len(swin_num_heads) != 4:
            raise ArgumentError(
                f"DualBranchEncoder: {{swin_depths}} ({list(swin_depths)}) and {{swin_num_heads}} "
                f"({list(swin_num_heads)}) need four entries", "swin_depths", "swin_num_heads"
            )
        self.swin = timm.create_model(
            self.swin_variant,
            pretrained=False,
            features_only=True,
            in_chans=4,
            patch_size=2,
            embed_dim=channels[0],
            depths=tuple(swin_depths),
            num_heads=tuple(swin_num_heads),
            window_size=window_size,
            mlp_ratio=mlp_ratio,
            drop_path_rate=drop_path_rate,
            img_size=tuple(img_size),
            strict_img_size=False,
        )
        self.resnet = timm.create_model(
            self.resnet_variant, pretrained=False, in_chans=1, channels=channels, num_classes=0,
            zero_init_last=False,
        )
        self.resnet.maxpool = nn.Identity()
        self.channels = channels
        self.reductions = tuple(self.swin.feature_info.reduction())
        if tuple(self.swin.feature_info.channels()) != channels:
            raise UserInputError(
                f"DualBranchEncoder: Swin gave widths {self.swin.feature_info.channels()}, expected {channels}"
            )

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        if rgb.dim() != 4 or rgb.shape[1] != 3 or depth.dim() != 4 or depth.shape[1] != 1:
            raise UserInputError(
                f"DualBranchEncoder expects rgb (B, 3, H, W) and depth (B, 1, H, W), "
                f"got {tuple(rgb.shape)} and {tuple(depth.shape)}"
            )
        if rgb.shape[0] != depth.shape[0] or rgb.shape[-2:] != depth.shape[-2:]:
            raise UserInputError(
                f"DualBranchEncoder: rgb {tuple(rgb.shape)} and depth {tuple(depth.shape)} differ in batch or size"
            )
        stride = self.reductions[-1]
        if rgb.shape[-2] % stride or rgb.shape[-1] % stride:
            raise UserInputError(
                f"DualBranchEncoder: H and W must be multiples of {stride}, got {tuple(rgb.shape[-2:])}; "
                "HTMNet pads its inputs to that, call the encoder through it"
            )
        rgbd_features = [f.permute(0, 3, 1, 2) for f in self.swin(torch.cat([rgb, depth], dim=1))]
        depth_features = self.resnet.forward_intermediates(depth, indices=(1, 2, 3, 4), intermediates_only=True)
        return rgbd_features, depth_features
