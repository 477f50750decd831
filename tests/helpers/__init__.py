"""Writers of test fixtures: dataset layouts in the official formats, RealSense recordings, fault injection."""
from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
"""The checkout's root (where train.py lives)."""
