"""Writers of test fixtures: dataset layouts in the official formats, RealSense recordings, fault injection."""
from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
"""The checkout's root (where train.py lives)."""

TORCH_THREADS = 1 if os.environ.get("PYTEST_XDIST_WORKER") else 2
"""Intra-op threads of the tests' own process and of the runs they start: two (the 2-core machine's
default) when one pytest process runs the suite, one in each of ``pytest -n 2``'s two workers, so
that the workers do not oversubscribe the cores (two threads per worker then wait for each other)."""


def subprocess_env(**variables: str) -> dict[str, str]:
    """The environment of a run a test starts: this one, :data:`TORCH_THREADS` threads, and ``variables``."""
    return {**os.environ, "OMP_NUM_THREADS": str(TORCH_THREADS), **variables}
