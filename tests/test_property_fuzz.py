"""Property-based fuzzing (hypothesis) of predict.py's frames, depth maps, intrinsics and settings.

Beyond the hand-written list of tests/test_fuzz.py: hypothesis draws RGB frames (any size,
channel count and dtype a PNG holds), depth maps (any shape, NaN / Inf / negative / huge values),
intrinsics (any four floats, or a list of another length) and values of predict.py's settings.
Each is run through predict.py's real entry point in this process (one Hydra composition per
example; the tiny golden checkpoint loads in milliseconds). The property: the run succeeds and
writes its outputs, or it ends with exit status 2, one line on stderr and nothing written; never
a traceback, never another status. Few examples per property keep it fast; hypothesis keeps the
failing example it finds (``.hypothesis/``) and reports it shrunk.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tests.test_checkpoint_files import FORMAT_0
from tests.test_predict import _run_predict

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


def run_predict(monkeypatch, capsys, tmp_path: Path, rgb: np.ndarray | None, depth: np.ndarray | None,
                *overrides: str) -> None:
    """Write the frame (PNG colour, ``.npy`` depth in metres), run predict.py on it, check the property."""
    case = tmp_path / "case"
    shutil.rmtree(case, ignore_errors=True)
    case.mkdir()
    rgb_path, depth_path = case / "0001-rgb.png", case / "0001-depth.npy"
    cv2.imwrite(str(rgb_path), np.full((32, 32, 3), 120, np.uint8) if rgb is None else rgb)
    np.save(depth_path, np.full((32, 32), 0.8, np.float32) if depth is None else depth)
    out_dir = case / "out"
    status, stderr = _run_predict(monkeypatch, capsys, f"ckpt_path={FORMAT_0}", f"rgb={rgb_path}",
                                  f"depth={depth_path}", f"out_dir={out_dir}", *overrides)
    assert_one_line_or_success(status, stderr, out_dir)


@FUZZ
@given(rgb=st.one_of(
    arrays(np.uint8, st.tuples(st.integers(1, 70), st.integers(1, 70), st.sampled_from([1, 3, 4]))),
    arrays(np.uint16, st.tuples(st.integers(1, 70), st.integers(1, 70))),
))
def test_any_png_frame_completes_or_is_one_line(rgb, monkeypatch, capsys, tmp_path):
    run_predict(monkeypatch, capsys, tmp_path, rgb, None)


@FUZZ
@given(depth=arrays(st.sampled_from([np.float32, np.float64, np.float16, np.int32, np.uint16, np.bool_]),
                    st.one_of(st.just((32, 32)), st.tuples(st.integers(1, 40), st.integers(1, 40)),
                              st.tuples(st.integers(1, 8), st.integers(1, 8), st.integers(1, 4)))))
def test_any_depth_map_completes_or_is_one_line(depth, monkeypatch, capsys, tmp_path):
    run_predict(monkeypatch, capsys, tmp_path, None, depth)


@FUZZ
@given(depth=arrays(np.float32, (32, 32), elements=st.one_of(ANY_FLOAT, st.floats(0.25, 2.0, width=32))))
def test_depth_values_of_any_float_complete_or_are_one_line(depth, monkeypatch, capsys, tmp_path):
    run_predict(monkeypatch, capsys, tmp_path, None, depth)


@FUZZ
@given(intrinsics=st.lists(st.one_of(ANY_FLOAT, st.floats(1, 100)), min_size=0, max_size=6))
def test_any_intrinsics_complete_or_are_one_line(intrinsics, monkeypatch, capsys, tmp_path):
    values = ",".join(repr(float(value)).replace("nan", "NaN").replace("inf", "Infinity") for value in intrinsics)
    run_predict(monkeypatch, capsys, tmp_path, None, None, f"intrinsics=[{values}]")


SETTING_VALUES = st.one_of(st.integers(-5, 5), st.floats(allow_nan=False, width=32), st.booleans(),
                           st.sampled_from(["abc", "null", "[1,2]", "[0,0]", "[-4,64]", "''", "cuda:9"]))


@FUZZ
@given(key=st.sampled_from(["batch_size", "depth_scale", "image_size", "device", "keep_valid", "skip_bad",
                            "intrinsics_size", "overwrite"]), value=SETTING_VALUES)
def test_any_setting_value_completes_or_is_one_line(key, value, monkeypatch, capsys, tmp_path):
    run_predict(monkeypatch, capsys, tmp_path, None, None, f"{key}={str(value).lower() if isinstance(value, bool) else value}")


def test_the_fuzzed_contract_holds_for_a_known_bad_and_a_known_good_frame(monkeypatch, capsys, tmp_path):
    """The property's two outcomes, each once, so that a broken check of either cannot pass unnoticed."""
    run_predict(monkeypatch, capsys, tmp_path, None, None)
    assert list((tmp_path / "case" / "out").glob("*_depth.npy"))
    with pytest.raises(AssertionError):
        assert_one_line_or_success(1, "Traceback (most recent call last):\n  ...\nValueError: x\n", tmp_path / "none")
