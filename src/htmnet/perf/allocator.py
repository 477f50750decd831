"""Keep the memory of freed large tensors for reuse (glibc's malloc settings).

PyTorch's CPU allocator is the C library's ``malloc``. glibc serves a request above its mmap
threshold (dynamic, at most 32 MiB) with a fresh ``mmap`` and returns it to the system on
``free``, so every large tensor an operator writes starts on pages the kernel must fault in and
zero first. At 320x240 and batch 8 most of the decoder's maps are 90-160 MB: a LeakyReLU over a
(8, 64, 240, 320) fp32 map took 74-79 ms of CPU, 36-43 ms once the freed memory is kept, and the
64->64 3x3 convolution of that map 343-346 ms against 274-280 ms (one thread, alternating runs).
This is what PyTorch's CPU tuning guides get from jemalloc or tcmalloc; here no other library is
needed: :func:`reuse_freed_memory` raises glibc's mmap threshold to
:data:`MMAP_THRESHOLD_BYTES` and its trim threshold out of reach, so large blocks come from the
heap and go back to it. The process's resident memory then stays near its peak instead of
shrinking between steps; the peak itself is the same working set.

It is a process-wide setting that cannot be undone (setting the threshold ends glibc's dynamic
adjustment for the process's lifetime). On a C library other than glibc it does nothing and says
so.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import logging

log = logging.getLogger(__name__)

MMAP_THRESHOLD_BYTES = 1 << 30
"""Blocks up to 1 GiB come from the heap (a 320x240 batch of 8 has maps of at most ~160 MB)."""
TRIM_THRESHOLD_BYTES = (1 << 31) - 1
"""The heap is never trimmed back to the system (the largest value glibc's int setting takes)."""
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's <malloc.h>

_applied = False


def _glibc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        libc = ctypes.CDLL(name)
    except OSError:
        return None
    return libc if hasattr(libc, "gnu_get_libc_version") and hasattr(libc, "mallopt") else None


def reuse_freed_memory() -> bool:
    """Keep freed large blocks in the heap for reuse (see the module docstring); True if in effect."""
    global _applied
    if _applied:
        return True
    libc = _glibc()
    if libc is None:
        log.info("reuse_freed_memory: not glibc, the C library's own allocator settings are kept")
        return False
    _applied = bool(libc.mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(
        libc.mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))
    return _applied


def freed_memory_is_reused() -> bool:
    """Whether :func:`reuse_freed_memory` is in effect in this process."""
    return _applied
