"""The precision a run computes in, in the one vocabulary users write: Lightning's ``precision``
strings (``trainer.precision``, ``bench.precision``).

``32-true`` is fp32 throughout; ``bf16-mixed`` is bf16 autocast around an fp32 network. The
benchmark's autocast dtype is read from :data:`AUTOCAST_DTYPES`, the one map between the two.
"""
from __future__ import annotations

import torch

from htmnet.core import device

AUTOCAST_DTYPES = {"32-true": torch.float32, "bf16-mixed": torch.bfloat16}
"""Each precision a user may choose -> the dtype its forward passes compute in."""


def fastest_precision() -> str:
    """Lightning's ``precision`` for the main job: ``bf16-mixed`` on native bf16, else ``32-true``."""
    return "bf16-mixed" if device.has_native_bf16() else "32-true"
