"""Shared test fixtures.

The real sample data (ClearGrasp frames, a ClearPose frame, TransCG metadata and intrinsics) live outside the
repository, in ``../shared/data`` beside the checkout. ``HTMNET_SHARED_DATA`` points elsewhere;
tests that need the data skip with the reason where it is absent.
"""
from __future__ import annotations

import contextlib
import logging
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch
from filelock import FileLock

from htmnet.app.resolvers import register_resolvers
from tests.helpers import (
    REPO_ROOT,
    SMALL_SMOKE_NETWORK,
    TINY_RUN,
    TORCH_THREADS,
    session_shared_folder,
    subprocess_env,
)

torch.set_num_threads(TORCH_THREADS)
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    # a suite started in the background (``make test &``) ignores SIGINT, and so would the runs the
    # Ctrl-C tests start and interrupt: they start with its default instead (a handler is not inherited)
    signal.signal(signal.SIGINT, signal.default_int_handler)
register_resolvers()  # conf/'s ${htmnet.*}, for the tests that compose a config in-process (as htmnet.app.cli does)


@contextlib.contextmanager
def root_logging_restored() -> Iterator[None]:
    """The root logger's handlers and level as they were before the block: Hydra's job logging and
    Lightning, run in-process, hang handlers on it that write to the current test's captured stream;
    removed afterwards, a later test's log lines cannot hit a closed file."""
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    try:
        yield
    finally:
        for handler in root.handlers:
            if handler not in handlers:
                root.removeHandler(handler)
        root.setLevel(level)


@pytest.fixture(autouse=True)
def _restore_logging_handlers():
    """Each test's in-process runs leave the root logger as they found it (:func:`root_logging_restored`)."""
    with root_logging_restored():
        yield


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
def clearpose_sample(shared_data: Path) -> Path:
    """The real ClearPose frame 010000 (set1, placed under scene1/; no metadata.mat)."""
    root = shared_data / "clearpose-sample"
    if not (root / "set1" / "scene1" / "010000-color.png").is_file():
        pytest.skip(f"ClearPose sample frame not found under {root}")
    return root


@pytest.fixture(scope="session")
def transcg_meta(shared_data: Path) -> Path:
    root = shared_data / "transcg"
    if not (root / "metadata.json").is_file():
        pytest.skip(f"TransCG metadata not found at {root}")
    return root


@pytest.fixture(scope="session")
def smoke_run(tmp_path_factory) -> Path:
    """The run folder of one ``train.py debug=smoke`` (checkpoints, metrics.json, pictures),
    trained once per test session and shared by every test that needs a trained model (read only).

    Under pytest-xdist the workers share it too: the first to need it trains it in the session's
    common temporary folder while the others wait on a file lock, then read the same files."""
    root = session_shared_folder(tmp_path_factory)
    run_dir = root / "smoke-train"
    with FileLock(str(root / "smoke-train.lock")):
        if not (run_dir / "metrics.json").is_file():
            env = subprocess_env(PYTHONWARNINGS="ignore")
            result = subprocess.run(
                [sys.executable, "train.py", "debug=smoke", f"hydra.run.dir={run_dir}"],
                cwd=REPO_ROOT, env=env, capture_output=True, text=True,
            )
            assert result.returncode == 0, (
                f"train.py debug=smoke failed:\n{result.stdout[-2000:]}\n{result.stderr[-3000:]}"
            )
    return run_dir


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory) -> Path:
    """The run folder of one uninterrupted ``train.py`` of :data:`tests.helpers.TINY_RUN` (6 steps),
    trained once per test session and shared by the pytest-xdist workers (as :func:`smoke_run`): the
    reference of the resume tests."""
    root = session_shared_folder(tmp_path_factory)
    run_dir = root / "tiny-train"
    with FileLock(str(root / "tiny-train.lock")):
        if not (run_dir / "metrics.json").is_file():
            result = subprocess.run([sys.executable, "train.py", *TINY_RUN, f"hydra.run.dir={run_dir}"], cwd=REPO_ROOT,
                                    env=subprocess_env(PYTHONWARNINGS="ignore"), capture_output=True, text=True)
            assert result.returncode == 0, f"the tiny run failed:\n{result.stderr[-3000:]}"
    return run_dir


@pytest.fixture(scope="session")
def small_smoke_checkpoint(tmp_path_factory) -> Path:
    """``last.ckpt`` of one ``debug=smoke`` run of :data:`tests.helpers.SMALL_SMOKE_NETWORK`, trained
    once per test session in this process (no interpreter start-up) and shared by the pytest-xdist
    workers under a file lock: the network the ONNX export tests export."""
    from htmnet.app.pipeline import train
    from tests.helpers.pipeline import compose_config

    root = session_shared_folder(tmp_path_factory)
    run_dir = root / "small-smoke-train"
    with FileLock(str(root / "small-smoke-train.lock")):
        if not (run_dir / "metrics.json").is_file():
            with root_logging_restored():
                train(compose_config("train", ["debug=smoke", *SMALL_SMOKE_NETWORK], run_dir))
    checkpoint = run_dir / "checkpoints" / "last.ckpt"
    assert checkpoint.is_file(), f"the small smoke run wrote no {checkpoint}"
    return checkpoint


@pytest.fixture(scope="session")
def smoke_checkpoint(smoke_run: Path) -> Path:
    """``last.ckpt`` of the shared smoke run."""
    checkpoint = smoke_run / "checkpoints" / "last.ckpt"
    assert checkpoint.is_file(), f"the smoke run wrote no {checkpoint}"
    return checkpoint


@pytest.fixture(scope="session")
def frame80(cleargrasp_sample: Path) -> dict[str, Path]:
    """The files of the real ClearGrasp d435 frame 000000080."""
    folder = cleargrasp_sample / "real-val" / "d435"
    return {
        "rgb": folder / "000000080-transparent-rgb-img.jpg",
        "depth": folder / "000000080-transparent-depth-img.exr",
        "gt": folder / "000000080-opaque-depth-img.exr",
        "mask": folder / "000000080-mask.png",
        "intrinsics": folder / "camera_intrinsics.yaml",
    }


@pytest.fixture(autouse=True)
def _seed_torch():
    torch.manual_seed(0)
