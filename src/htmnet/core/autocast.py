"""Autocast (and TF32) switched off around a computation that must run in fp32, on any device."""
from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch


def autocast_off(device: torch.device | str) -> contextlib.AbstractContextManager:
    """``torch.autocast(device_type, enabled=False)``, or nothing where that device has no autocast
    (the meta device, on which the tests run the networks' shapes without computing)."""
    device_type = torch.device(device).type
    if not torch.amp.is_autocast_available(device_type):
        return contextlib.nullcontext()
    return torch.autocast(device_type, enabled=False)


@contextlib.contextmanager
def exact_fp32(device: torch.device | str) -> Iterator[None]:
    """Autocast off and no TF32 (CUDA matmuls and cuDNN convolutions) for what runs inside; the
    global settings are restored after. torch's own default leaves TF32 on for cuDNN convolutions
    (``torch.backends.cudnn.allow_tf32``): 10-bit mantissas, so "fp32" figures would depend on the GPU."""
    matmul, cudnn = torch.backends.cuda.matmul, torch.backends.cudnn
    saved = matmul.allow_tf32, cudnn.allow_tf32
    matmul.allow_tf32 = cudnn.allow_tf32 = False
    try:
        with autocast_off(device):
            yield
    finally:
        matmul.allow_tf32, cudnn.allow_tf32 = saved
