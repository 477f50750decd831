"""Property-based fuzzing (hypothesis) of predict.py's frames, depth maps, intrinsics and settings.

Beyond the hand-written list of tests/test_fuzz.py: hypothesis draws RGB frames (any size,
channel count and dtype a PNG holds), depth maps (any shape, NaN / Inf / negative / huge values),
intrinsics (any four floats, or a list of another length) and values of predict.py's settings.
Each runs through predict.py's task and its entry layer's error handling (``run_cli``) in this
process, with predict.py's config composed by Hydra once and the drawn values set into it (what
an override sets; Hydra's parsing of overrides is fuzzed by tests/test_fuzz.py); the tiny golden
checkpoint loads in milliseconds. The property: the run succeeds and
writes its outputs, or it ends with exit status 2, one line on stderr and nothing written; never
a traceback, never another status. Few examples per property keep it fast; hypothesis keeps the
failing example it finds (``.hypothesis/``) and reports it shrunk.
"""
from __future__ import annotations

import runpy
import shutil
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from omegaconf import OmegaConf

from htmnet.app.cli import run_cli
from tests.helpers import REPO_ROOT
from tests.test_checkpoint_files import FORMAT_0

FUZZ = settings(max_examples=6, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=32)


def assert_one_line_or_success(status: int, stderr: str, out_dir: Path) -> None:
    lines = stderr.strip().splitlines()
    if status == 0:
        assert list(out_dir.glob("*_depth.npy")), "a run that succeeded wrote no completed depth"
        return
    assert status == 2 and "Traceback" not in stderr, stderr[-2000:]
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr[-2000:]
    assert not out_dir.exists() or not any(out_dir.iterdir()), sorted(out_dir.iterdir())


@pytest.fixture(scope="module")
def predict_task():
    """predict.py's task function and its config, composed once by Hydra."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(str(REPO_ROOT / "conf"), version_base="1.3"):
        config = compose("predict", overrides=[f"ckpt_path={FORMAT_0}"])
    return runpy.run_path(str(REPO_ROOT / "predict.py"))["predict"], config


def run_predict(predict_task, capsys, tmp_path: Path, rgb: np.ndarray | None, depth: np.ndarray | None,
                **values: Any) -> None:
    """Write the frame (PNG colour, ``.npy`` depth in metres), run predict.py's task on it with the
    settings ``values``, check the property."""
    task, composed = predict_task
    case = tmp_path / "case"
    shutil.rmtree(case, ignore_errors=True)
    case.mkdir()
    rgb_path, depth_path = case / "0001-rgb.png", case / "0001-depth.npy"
    cv2.imwrite(str(rgb_path), np.full((32, 32, 3), 120, np.uint8) if rgb is None else rgb)
    np.save(depth_path, np.full((32, 32), 0.8, np.float32) if depth is None else depth)
    out_dir = case / "out"
    config = OmegaConf.merge(composed, {"rgb": str(rgb_path), "depth": str(depth_path), "out_dir": str(out_dir)})
    for key, value in values.items():
        OmegaConf.update(config, key, value, merge=False)
    capsys.readouterr()
    try:
        run_cli(task, config)
        status = 0
    except SystemExit as exit_info:
        status = 0 if exit_info.code is None else exit_info.code
    assert_one_line_or_success(status, capsys.readouterr().err, out_dir)


@FUZZ
@given(rgb=st.one_of(
    arrays(np.uint8, st.tuples(st.integers(1, 70), st.integers(1, 70), st.sampled_from([1, 3, 4]))),
    arrays(np.uint16, st.tuples(st.integers(1, 70), st.integers(1, 70))),
))
@pytest.mark.slow
def test_any_png_frame_completes_or_is_one_line(rgb, predict_task, capsys, tmp_path):
    run_predict(predict_task, capsys, tmp_path, rgb, None)


@FUZZ
@given(depth=arrays(st.sampled_from([np.float32, np.float64, np.float16, np.int32, np.uint16, np.bool_]),
                    st.one_of(st.just((32, 32)), st.tuples(st.integers(1, 40), st.integers(1, 40)),
                              st.tuples(st.integers(1, 8), st.integers(1, 8), st.integers(1, 4)))))
def test_any_depth_map_completes_or_is_one_line(depth, predict_task, capsys, tmp_path):
    run_predict(predict_task, capsys, tmp_path, None, depth)


@FUZZ
@given(depth=arrays(np.float32, (32, 32), elements=st.one_of(ANY_FLOAT, st.floats(0.25, 2.0, width=32))))
def test_depth_values_of_any_float_complete_or_are_one_line(depth, predict_task, capsys, tmp_path):
    run_predict(predict_task, capsys, tmp_path, None, depth)


@FUZZ
@given(intrinsics=st.lists(st.one_of(ANY_FLOAT, st.floats(1, 100)), min_size=0, max_size=6))
def test_any_intrinsics_complete_or_are_one_line(intrinsics, predict_task, capsys, tmp_path):
    run_predict(predict_task, capsys, tmp_path, None, None, intrinsics=[float(value) for value in intrinsics])


SETTING_VALUES = st.one_of(st.none(), st.integers(-5, 5), st.floats(width=32), st.booleans(), st.text(max_size=6),
                           st.lists(st.integers(-4, 70), max_size=3), st.sampled_from(["cuda:9", "auto", "x.yaml"]))


@FUZZ
@given(key=st.sampled_from(["batch_size", "depth_scale", "image_size", "device", "keep_valid", "skip_bad",
                            "intrinsics_size", "overwrite"]), value=SETTING_VALUES)
@pytest.mark.slow
def test_any_setting_value_completes_or_is_one_line(key, value, predict_task, capsys, tmp_path):
    run_predict(predict_task, capsys, tmp_path, None, None, **{key: value})


def test_the_fuzzed_contract_holds_for_a_known_bad_and_a_known_good_frame(predict_task, capsys, tmp_path):
    """The property's two outcomes, each once, so that a broken check of either cannot pass unnoticed."""
    run_predict(predict_task, capsys, tmp_path, None, None)
    assert list((tmp_path / "case" / "out").glob("*_depth.npy"))
    with pytest.raises(AssertionError):
        assert_one_line_or_success(1, "Traceback (most recent call last):\n  ...\nValueError: x\n", tmp_path / "none")
