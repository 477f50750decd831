"""No reading is dropped for its range: readings beyond the trained depth range come back as they are.

A ClearPose-layout frame (written in tmp) whose background is at 8 m and 15 m, beyond the
default job's 0.1-6 m (and the ClearPose loader's 0-10 m), and at 4.5 m, inside the range but
beyond 4 times the frame's lower-quartile reading (``model.far_ratio``: a room behind the
table, which the built-in scenes never show), with the objects at 0.4-1.6 m; the
smoke checkpoint completes it through ``htmnet.load(...).complete``, ``predict.py`` and
``eval.py native=true``; the ONNX graph is checked in ``tests/test_export.py``. The API is also
checked for a network without a trust (``model=htmnet``'s interface) and for NaN / Inf / <= 0
depth, which is "no reading".
"""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from torch import nn

import htmnet
from htmnet.data.io import read_depth_png, read_rgb
from htmnet.infer.completer import Completion, DepthCompleter
from tests.helpers.fixtures import write_clearpose
from tests.test_predict import _run_predict
from tests.test_sensor_merge import merge_net
from tests.test_training import run

NEAR_M, FAR_M = 8.0, 15.0
ROOM_M = 4.5  # inside the trained range, beyond model.far_ratio (4) x the objects' readings
SCENE = "set1/scene5/000000"  # new-background


@pytest.fixture(scope="module")
def far_root(tmp_path_factory) -> Path:
    """A ClearPose root whose frame :data:`SCENE` has objects (label > 0) at 0.4-1.6 m, the background's upper
    half at 8 m, its third quarter at 4.5 m and its last at 15 m, its ground truth 5, 5 and 10 cm nearer
    (so that a dropped reading changes the figures)."""
    root = tmp_path_factory.mktemp("far") / "clearpose"
    write_clearpose(root, {(1, 5): ["000000"], **{(n, 6): ["000000"] for n in (4, 5, 6, 7)}})  # the split's scenes
    stem = root / SCENE
    labels = cv2.imread(f"{stem}-label.png", cv2.IMREAD_UNCHANGED)
    depth = cv2.imread(f"{stem}-depth.png", cv2.IMREAD_UNCHANGED)
    gt = cv2.imread(f"{stem}-depth_true.png", cv2.IMREAD_UNCHANGED)
    upper, room, lower = _bands(labels.shape[0])
    background = labels == 0
    for band, reading, truth in ((upper, NEAR_M, NEAR_M - 0.05), (room, ROOM_M, ROOM_M - 0.05),
                                 (lower, FAR_M, FAR_M - 0.1)):
        depth[background & band], gt[background & band] = reading * 1000, truth * 1000
    cv2.imwrite(f"{stem}-depth.png", depth)
    cv2.imwrite(f"{stem}-depth_true.png", gt)
    return root


def _bands(height: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(H, 1) rows of the background's 8 m, 4.5 m and 15 m bands."""
    rows = np.arange(height)[:, None]
    return rows < height // 2, (rows >= height // 2) & (rows < 3 * height // 4), rows >= 3 * height // 4


def _frame(root: Path):
    stem = root / SCENE
    return (read_rgb(f"{stem}-color.png"), read_depth_png(f"{stem}-depth.png", 1000.0),
            cv2.imread(f"{stem}-label.png", cv2.IMREAD_UNCHANGED) == 0)


def test_far_frame_is_beyond_the_trained_range(smoke_checkpoint, far_root):
    completer = htmnet.load(smoke_checkpoint)
    _, depth, background = _frame(far_root)
    assert completer.depth_max < NEAR_M and set(np.unique(depth[background])) == {ROOM_M, NEAR_M, FAR_M}
    assert depth[~background].max() < 2.0 and (depth[~background] > 0).any()
    in_range = depth[(depth > 0) & (depth <= completer.depth_max)]
    assert ROOM_M < completer.depth_max and ROOM_M > completer.far_ratio * np.quantile(in_range, 0.25)


def test_api_returns_far_readings_as_they_are_with_full_trust(smoke_checkpoint, far_root):
    rgb, depth, background = _frame(far_root)
    completion = htmnet.load(smoke_checkpoint).complete(rgb, depth, return_trust=True)
    assert isinstance(completion, Completion)
    far = depth > 4.0
    assert far.sum() == background.sum() > 0
    np.testing.assert_array_equal(completion.depth[far], depth[far])
    assert (completion.trust[far] == 1.0).all()
    assert completion.depth.shape == completion.trust.shape == depth.shape
    assert completion.trust.dtype == np.float32 and 0.0 <= completion.trust.min() <= completion.trust.max() <= 1.0


def test_predict_writes_far_readings_and_the_trust(smoke_checkpoint, far_root, tmp_path, monkeypatch, capsys):
    stem = far_root / SCENE
    status, stderr = _run_predict(monkeypatch, capsys, f"ckpt_path={smoke_checkpoint}", f"rgb={stem}-color.png",
                                  f"depth={stem}-depth.png", f"out_dir={tmp_path}")
    assert status == 0, stderr
    rgb, depth, _ = _frame(far_root)
    far = depth > 4.0
    pred = np.load(tmp_path / "000000-color_depth.npy")
    np.testing.assert_array_equal(pred[far], depth[far])
    assert set(np.unique(read_depth_png(tmp_path / "000000-color_depth.png", 1000.0)[far])) == {ROOM_M, NEAR_M, FAR_M}
    trust = np.load(tmp_path / "000000-color_trust.npy")
    expected = htmnet.load(smoke_checkpoint).complete(rgb, depth, return_trust=True)
    np.testing.assert_allclose(trust, expected.trust, atol=1e-6)
    png = cv2.imread(str(tmp_path / "000000-color_trust.png"), cv2.IMREAD_UNCHANGED)
    assert png.dtype == np.uint8 and png.shape == depth.shape
    np.testing.assert_array_equal(png, np.round(trust * 255).astype(np.uint8))
    assert (png[far] == 255).all()
    panel = read_rgb(tmp_path / "000000-color_panel.png")
    assert panel.shape == (48, 4 * 64, 3)  # rgb | raw | completed | trust


@pytest.mark.slow
def test_native_eval_keeps_far_readings(smoke_checkpoint, far_root, tmp_path):
    run("eval.py", "data=clearpose", f"data.root={far_root}", "data.split=new-background",
        f"ckpt_path={smoke_checkpoint}", "native=true", "split=true", f"hydra.run.dir={tmp_path}")
    frames = json.loads((tmp_path / "real_frames.json").read_text())["frames"]
    (frame,) = [frame for frame in frames if frame["name"] == SCENE]
    _, depth, background = _frame(far_root)
    upper, room, lower = _bands(depth.shape[0])
    counts = [(background & band).sum() for band in (upper, room, lower)]
    # the kept readings are the background: returned as read, they are 5, 5 and 10 cm off the
    # ground truth; a 15 m reading dropped by the loader or the model, or the 4.5 m room changed by
    # the network, would change every figure; the completion alone passes them through too (split=true)
    expected_rmse = np.sqrt((counts[0] * 0.05**2 + counts[1] * 0.05**2 + counts[2] * 0.1**2) / sum(counts))
    assert list(frame["figures"]) == ["raw", "inpaint", "model", "completion", "best select"]
    for method in frame["figures"]:
        figures = frame["figures"][method]
        assert figures["kept_rmse"] == pytest.approx(expected_rmse, abs=1e-6), method
        assert figures["kept_change"] == 0.0 and figures["kept_1cm"] == 1.0, method


class _Half(nn.Module):
    """A network without a trust: 0.5 m everywhere."""

    def forward(self, rgb, depth, mask=None):
        return torch.full_like(depth, 0.5)


@pytest.mark.parametrize("net", [_Half(), merge_net(1.0)], ids=["plain", "sensor_merge"])
def test_every_network_keeps_readings_outside_the_range_and_none_is_made_of_nan_inf_or_zero(net):
    completer = DepthCompleter(net, (48, 64), 0.1, 6.0, aspect="keep")
    depth = np.full((48, 64), 1.0, np.float32)
    depth[:8] = NEAR_M
    depth[8:16] = FAR_M
    depth[16:20] = 0.05  # nearer than the range: kept too
    no_reading = {"nan": (20, np.nan), "inf": (21, np.inf), "zero": (22, 0.0), "negative": (23, -1.0)}
    for row, value in no_reading.values():
        depth[row] = value
    rgb = np.zeros((48, 64, 3), np.uint8)
    completion = completer.complete(rgb, depth, return_trust=True)
    outside = np.zeros(depth.shape, bool)
    outside[:20] = True
    np.testing.assert_array_equal(completion.depth[outside], depth[outside])
    holes = np.zeros(depth.shape, bool)
    holes[20:24] = True
    assert np.isfinite(completion.depth).all() and (completion.depth[holes] > 0).all()
    if isinstance(net, _Half):
        assert completion.trust is None
        np.testing.assert_array_equal(completion.depth[20:], 0.5)
    else:
        assert (completion.trust[outside] == 1.0).all() and (completion.trust[holes] == 0.0).all()
        assert (completion.trust[24:] > 0).all()
        np.testing.assert_allclose(completion.depth[holes], 1.0, atol=1e-5)  # the filled reading around them
