"""Where a network runs: one reading of the ``device`` settings (``predict.py device=``,
``bench.device=``, ``htmnet.load(..., device=)``).

``auto`` is the GPU when there is one, else the CPU. A device that this machine does not have
(``cuda`` without a CUDA GPU, ``cuda:2`` on a one-GPU machine, ``mps`` off Apple silicon) is
refused here, in one line, rather than later inside ``Module.to``.
"""
from __future__ import annotations

import torch

from htmnet.core.errors import ArgumentError

DEVICE_CHOICES = "cpu, cuda, cuda:N, mps or auto"


def has_native_bf16() -> bool:
    """Whether the device ``accelerator=auto`` trains on computes bf16 natively: a CUDA GPU with
    bf16 (compute capability 8.0 on; a V100 or T4 only emulates it), or a CPU with AMX or
    AVX512-BF16 (elsewhere bf16 is emulated and slower than fp32)."""
    if torch.cuda.is_available():
        return torch.cuda.is_bf16_supported(including_emulation=False)
    if torch.backends.mps.is_available():
        return False
    cpu = torch.cpu
    return any(
        getattr(cpu, check, lambda: False)() for check in ("_is_amx_tile_supported", "_is_avx512_bf16_supported")
    )


def resolve_device(device: str | torch.device, setting: str = "device") -> torch.device:
    """The torch device ``device`` names, checked to exist on this machine.

    Args:
        device: ``"cpu"``, ``"cuda"``, ``"cuda:N"``, ``"mps"``, ``"auto"`` or a ``torch.device``.
        setting: the name of the argument (or setting) that holds ``device``, for the error message.

    Raises:
        ArgumentError: not a device name, or a device this machine does not have.
    """
    named = "{" + setting + "}=" + repr(str(device))
    if str(device) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        resolved = torch.device(device)
    except (RuntimeError, TypeError) as error:
        raise ArgumentError(f"{named} is not a torch device; use {DEVICE_CHOICES}", setting) from error
    if resolved.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise ArgumentError(f"{named} but this machine has no CUDA GPU (torch.cuda.is_available() is False); "
                                "use cpu or auto", setting)
        if resolved.index is not None and resolved.index >= count:
            raise ArgumentError(f"{named} but this machine has {count} CUDA GPU(s): cuda:0..cuda:{count - 1}", setting)
    elif resolved.type == "mps" and not torch.backends.mps.is_available():
        raise ArgumentError(f"{named} but Apple's MPS backend is not available here; use cpu or auto", setting)
    elif resolved.type not in ("cpu", "mps"):
        raise ArgumentError(f"{named}: htmnet runs on {DEVICE_CHOICES}", setting)
    return resolved
