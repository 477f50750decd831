"""Autocast switched off around a computation that must run in fp32, on any device."""
from __future__ import annotations

import contextlib

import torch


def autocast_off(device: torch.device | str) -> contextlib.AbstractContextManager:
    """``torch.autocast(device_type, enabled=False)``, or nothing where that device has no autocast
    (the meta device, on which the tests run the networks' shapes without computing)."""
    device_type = torch.device(device).type
    if not torch.amp.is_autocast_available(device_type):
        return contextlib.nullcontext()
    return torch.autocast(device_type, enabled=False)
