"""Batch norms folded into the convolutions before them, for inference.

In eval mode a ``BatchNorm2d`` right after a ``Conv2d`` (or ``ConvTranspose2d``) is an affine map per
channel, so it can be absorbed into the convolution's weight and bias (``torch.nn.utils.fusion.fuse_conv_bn_eval``):
one kernel and one pass over the feature map fewer, the same output up to float rounding.
HTMNet has such pairs in two shapes:

- ``nn.Sequential`` blocks (the decoder's conv-BN-ReLU and transposed-conv upsampling units,
  timm's ResNet downsample);
- timm's ResNet stem and blocks (:class:`timm.models.resnet.ResNet`, ``BasicBlock``,
  ``Bottleneck``), whose ``forward`` applies ``bn<k>`` to ``conv<k>``'s output directly.

Training must keep the batch norms (their statistics move), so only :func:`fold_batch_norms`'s
copy is folded, never the network passed in.
"""
from __future__ import annotations

import copy

from timm.models.resnet import BasicBlock, Bottleneck, ResNet
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

_NAMED_PAIRS = {ResNet: (("conv1", "bn1"),), BasicBlock: (("conv1", "bn1"), ("conv2", "bn2")),
                Bottleneck: (("conv1", "bn1"), ("conv2", "bn2"), ("conv3", "bn3"))}


def _foldable(conv: nn.Module, norm: nn.Module) -> bool:
    return (isinstance(conv, (nn.Conv2d, nn.ConvTranspose2d)) and type(norm) is nn.BatchNorm2d
            and norm.track_running_stats and conv.out_channels == norm.num_features)


def fold_batch_norms(net: nn.Module) -> tuple[nn.Module, int]:
    """An eval-mode copy of ``net`` with every foldable conv-BN pair merged; returns it and the count.

    A folded batch norm is replaced by ``nn.Identity`` (the module tree keeps its names, so the
    copy's ``forward`` runs unchanged).
    """
    folded = copy.deepcopy(net).eval()
    count = 0
    for parent in folded.modules():
        if isinstance(parent, nn.Sequential):
            names = list(parent._modules)
            pairs = zip(names, names[1:])
        else:
            pairs = next((p for cls, p in _NAMED_PAIRS.items() if type(parent) is cls), ())
        for conv_name, norm_name in pairs:
            conv, norm = parent._modules.get(conv_name), parent._modules.get(norm_name)
            if _foldable(conv, norm):
                parent._modules[conv_name] = fuse_conv_bn_eval(
                    conv, norm, transpose=isinstance(conv, nn.ConvTranspose2d)
                )
                parent._modules[norm_name] = nn.Identity()
                count += 1
    return folded, count
