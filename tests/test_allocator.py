"""reuse_freed_memory: glibc's mmap and trim thresholds raised, so a freed large block is reused."""
from __future__ import annotations

import subprocess
import sys

import pytest

from htmnet.perf import allocator
from tests.helpers import subprocess_env

# In a fresh process (the setting is process-wide): a 64 MiB block lies in the heap, beside a
# 64-byte block (always the heap's), once the setting is in effect; before, it is a mapping of
# its own in the mmap region, far from the heap.
PROBE = """
import ctypes, sys
from htmnet.perf.allocator import reuse_freed_memory, freed_memory_is_reused
libc = ctypes.CDLL(None)
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = [ctypes.c_void_p]
if sys.argv[1] == "on":
    assert not freed_memory_is_reused()
    assert reuse_freed_memory() and freed_memory_is_reused() and reuse_freed_memory()
small, large = libc.malloc(64), libc.malloc(64 << 20)
print(abs(large - small) < (1 << 30))
"""


@pytest.mark.skipif(allocator._glibc() is None, reason="the setting is glibc's; this C library is another")
@pytest.mark.parametrize("setting, from_heap", [("off", "False"), ("on", "True")])
def test_large_blocks_come_from_the_heap_once_set(setting, from_heap):
    result = subprocess.run(
        [sys.executable, "-c", PROBE, setting], capture_output=True, text=True, env=subprocess_env(), check=True
    )
    assert result.stdout.strip() == from_heap
