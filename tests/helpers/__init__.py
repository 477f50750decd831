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


def session_shared_folder(tmp_path_factory) -> Path:
    """The test session's temporary folder that every pytest-xdist worker sees (each worker's own
    base folder is one level below it); without xdist, the session's base folder. Fixtures made once
    per session write there under a file lock, so that the workers share them."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def subprocess_env(**variables: str) -> dict[str, str]:
    """The environment of a run a test starts: this one, :data:`TORCH_THREADS` threads, and ``variables``."""
    return {**os.environ, "OMP_NUM_THREADS": str(TORCH_THREADS), **variables}


TINY_NETWORK = [
    "model=htmnet",
    "fusion=none",
    "decoder=plain",
    "encoder.channels=[2,4,8,16]",
    "encoder.swin_depths=[1,1,1,1]",
    "encoder.swin_num_heads=[1,1,1,1]",
    "encoder.window_size=2",
    "decoder.up_channels=[4,4,4,4]",
    "data.image_size=[32,32]",
]
"""An HTMNet of 32k weights at 32x32 pixels (that of ``tests/fixtures/checkpoint-format0.ckpt``)."""
TINY_RUN = [
    "debug=smoke",
    *TINY_NETWORK,
    "trainer.limit_val_batches=1",
    "trainer.limit_test_batches=1",
    "callbacks.validation_images=null",
    "callbacks.last_checkpoint.every_n_train_steps=1",
    "channels_last=false",
]
"""``debug=smoke``'s 2 epochs x 3 steps with :data:`TINY_NETWORK`, last.ckpt after every step, the CSV log.

In NCHW: with ``channels_last`` (the default) the 2-channel convolutions of this tiny network
corrupt the heap inside oneDNN's backward pass on an AVX2 CPU (torch 2.14.1, oneDNN 3.12: "corrupted
size vs. prev_size" / a segmentation fault in 6 runs of 6 on a 2-core AMD EPYC, 2026-12-22; none
in 4 runs in NCHW, none in 3 with ``encoder.channels=[8,16,32,64]`` in channels_last)."""

SMALL_SMOKE_NETWORK = ["encoder.swin_depths=[1,1,1,1]", "bfm.depth=1"]
"""``debug=smoke``'s network with one Swin block per stage and one Transformer-Mamba block at the
bottleneck (the default's 12 and 4): every kind of layer of the default HTMNet, at ``debug=smoke``'s
64x80 pixels, in a quarter of its ONNX graph. What the ONNX export tests export (the exporter's time
follows the graph's node count: on a 2-core AMD EPYC about half the default network's)."""
