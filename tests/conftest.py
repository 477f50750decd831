"""Shared test fixtures.

The real sample data (ClearGrasp frames, TransCG metadata and intrinsics) live outside the
repository, in ``../shared/data`` beside the checkout. ``HTMNET_SHARED_DATA`` points elsewhere;
tests that need the data skip with the reason where it is absent.
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

REPO_ROOT = Path(__file__).resolve().parents[1]


def shared_data_dir() -> Path:
    return Path(os.environ.get("HTMNET_SHARED_DATA", REPO_ROOT.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    root = shared_data_dir()
    if not root.is_dir():
        pytest.skip(f"real sample data not found at {root} (set HTMNET_SHARED_DATA)")
    return root


@pytest.fixture(scope="session")
def cleargrasp_sample(shared_data: Path) -> Path:
    root = shared_data / "cleargrasp-sample"
    if not root.is_dir():
        pytest.skip(f"ClearGrasp sample frames not found at {root}")
    return root


@pytest.fixture(scope="session")
def transcg_meta(shared_data: Path) -> Path:
    root = shared_data / "transcg"
    if not (root / "metadata.json").is_file():
        pytest.skip(f"TransCG metadata not found at {root}")
    return root


@pytest.fixture(autouse=True)
def _seed_torch():
    torch.manual_seed(0)
