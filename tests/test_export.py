"""export.py: a trained smoke checkpoint as ONNX (Mamba scan included), checked through onnxruntime.

One export per session (shared by the pytest-xdist workers), through export.py's real entry point
in a test process (dynamic batch, optimiser off to keep it quick), of the smaller smoke network
(tests.helpers.SMALL_SMOKE_NETWORK: every kind of layer, a quarter of the graph, half the export
time); the parity is measured here again, independently of export.py's own check, on the real
ClearGrasp frame.
"""
from __future__ import annotations

import contextlib
import io
import os
import re
import runpy
import sys
from pathlib import Path

import cv2
import numpy as np
import onnx
import onnxruntime
import pytest
import torch
from filelock import FileLock

from htmnet.core.errors import UserInputError
from htmnet.data.io import read_exr_depth, read_rgb
from htmnet.infer.completer import load
from htmnet.infer.onnx_export import _parity_inputs
from htmnet.models.sensor_merge import output_depth
from tests.helpers import REPO_ROOT, session_shared_folder


def _run_export(*overrides: str) -> tuple[int, str, str]:
    """export.py's entry point in this process: (exit status, stdout, stderr)."""
    stdout, stderr = io.StringIO(), io.StringIO()
    argv, cwd = sys.argv, os.getcwd()
    sys.argv = ["export.py", *overrides]
    os.chdir(REPO_ROOT)
    try:
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            runpy.run_path(str(REPO_ROOT / "export.py"), run_name="__main__")
        status = 0
    except SystemExit as exit_info:
        status = 0 if exit_info.code is None else exit_info.code
    finally:
        sys.argv = argv
        os.chdir(cwd)
    return status, stdout.getvalue(), stderr.getvalue()


@pytest.fixture(scope="session")
def lifted_checkpoint(small_smoke_checkpoint, tmp_path_factory) -> Path:
    """The small smoke checkpoint with the network's last bias (the output conv before the final ReLU)
    raised by 10 m: the few-step model predicts 0 on most pixels, which would make parity trivial."""
    root = session_shared_folder(tmp_path_factory)
    path = root / "lifted" / "lifted.ckpt"
    with FileLock(str(root / "lifted.lock")):  # pytest-xdist's workers share one
        if not path.is_file():
            checkpoint = torch.load(small_smoke_checkpoint, map_location="cpu", weights_only=False)
            last_bias = [key for key in checkpoint["state_dict"] if key.endswith(".bias")][-1]
            checkpoint["state_dict"][last_bias] += 10.0
            path.parent.mkdir()
            torch.save(checkpoint, path)
    return path


@pytest.fixture(scope="session")
def exported(lifted_checkpoint, frame80, tmp_path_factory) -> tuple[Path, str]:
    """(the .onnx file, export.py's stdout) of one dynamic-batch export, made once per test session:
    the pytest-xdist workers share it (the first to need it exports while the other waits on a file lock)."""
    root = session_shared_folder(tmp_path_factory)
    output, stdout_file = root / "onnx" / "smoke.onnx", root / "smoke-onnx-stdout.txt"
    with FileLock(str(root / "onnx.lock")):
        if not stdout_file.is_file():  # written once the export succeeded
            output.parent.mkdir(exist_ok=True)
            status, stdout, stderr = _run_export(
                f"ckpt_path={lifted_checkpoint}", f"output={output}", "dynamic=true", "optimize=false",
                f"check.rgb={frame80['rgb']}", f"check.depth={frame80['depth']}",
            )
            assert status == 0, stderr[-3000:]
            stdout_file.write_text(stdout)
    return output, stdout_file.read_text()


def _session(path: Path) -> onnxruntime.InferenceSession:
    options = onnxruntime.SessionOptions()
    options.log_severity_level = 3
    return onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


@pytest.mark.slow  # the export itself: about half a minute on a 2-core CPU
def test_export_reports_parity_in_metres(exported, frame80):
    path, stdout = exported
    assert sorted(p.name for p in path.parent.iterdir()) == ["smoke.onnx"]  # no temporary or external-data file
    match = re.search(r"parity on (.+): max \|PyTorch - onnxruntime\| = (\S+) m", stdout)
    assert match, stdout
    assert match.group(1) == f"{frame80['rgb']} + {frame80['depth']}"
    assert float(match.group(2)) < 1e-3


@pytest.mark.slow  # the export itself: about half a minute on a 2-core CPU
def test_onnx_graph_matches_pytorch_on_real_frame(exported, lifted_checkpoint, frame80):
    path, _ = exported
    model = onnx.load(str(path))
    shapes = {v.name: [d.dim_param or d.dim_value for d in v.type.tensor_type.shape.dim]
              for v in list(model.graph.input) + list(model.graph.output)}
    assert shapes == {
        "rgb": ["batch", 3, 64, 80],
        "depth": ["batch", 1, 64, 80],
        "depth_completed": ["batch", 1, 64, 80],
    }
    completer = load(lifted_checkpoint)
    completer.aspect = "stretch"  # the graph's one fixed input size, as export.py brings its parity frame to it
    rgb, depth = read_rgb(frame80["rgb"]), read_exr_depth(frame80["depth"])
    rgb_t, depth_t, _ = completer.network_inputs([rgb, rgb[::-1].copy(), rgb], [depth, depth[::-1].copy(), depth * 0.9])
    (onnx_pred,) = _session(path).run(None, {"rgb": rgb_t.numpy(), "depth": depth_t.numpy()})
    with torch.inference_mode():
        torch_pred = output_depth(completer.net(rgb_t, depth_t)).numpy()
    assert onnx_pred.shape == (3, 1, 64, 80)
    assert (torch_pred > 0).mean() > 0.9  # compared on (almost) every pixel, not on ReLU zeros
    assert np.abs(onnx_pred - torch_pred).max() < 1e-3
    assert np.abs(onnx_pred[0] - onnx_pred[2]).max() > 1e-3  # the depth input matters: not a constant graph
    # the graph is the network at its working size; the API blends the default model's
    # completion with the native readings after resizing (outside the graph), so it differs
    # from the resized graph output only where the frame has readings
    full = cv2.resize(onnx_pred[0, 0], (1280, 720), interpolation=cv2.INTER_LINEAR)
    holes = ~(np.isfinite(depth) & (depth > 0))
    api = completer.complete(rgb, depth)
    assert np.median(np.abs(full - api)[holes]) < 0.05


@pytest.mark.slow
def test_onnx_graph_returns_readings_outside_the_trained_range_as_they_are(exported, lifted_checkpoint):
    # the working-size depth as the sensor gives it: a table at 1 m, a background at 8 m and
    # 15 m (beyond the trained 0.1-6 m), a wall at 4.5 m (inside the range, beyond 4 x the table:
    # model.far_ratio), and NaN / Inf / 0 / negative pixels (no reading)
    path, _ = exported
    rng = np.random.default_rng(0)
    depth = np.full((2, 1, 64, 80), 1.0, np.float32) + rng.uniform(0, 0.2, (2, 1, 64, 80)).astype(np.float32)
    depth[:, :, :10], depth[:, :, 10:20], depth[:, :, 20:24] = 8.0, 15.0, 4.5
    depth[:, :, 30, :20], depth[:, :, 31, :20], depth[:, :, 32, :20], depth[:, :, 33, :20] = np.nan, np.inf, 0, -1
    rgb = rng.random((2, 3, 64, 80), dtype=np.float32)
    (onnx_pred,) = _session(path).run(None, {"rgb": rgb, "depth": depth})
    np.testing.assert_array_equal(onnx_pred[:, :, :24], depth[:, :, :24])
    assert np.isfinite(onnx_pred).all()
    # elsewhere the network's output on the input without them, as PyTorch gives it
    completer = load(lifted_checkpoint)
    assert completer.far_ratio == 4.0
    clipped = np.where((depth > 0) & (depth <= 4.0), depth, 0).astype(np.float32)
    with torch.inference_mode():
        torch_pred = output_depth(completer.net(torch.from_numpy(rgb), torch.from_numpy(clipped))).numpy()
    assert np.abs(onnx_pred[:, :, 24:] - torch_pred[:, :, 24:]).max() < 1e-3


@pytest.mark.slow
def test_parity_frame_defaults_to_shared_cleargrasp_else_synthetic(smoke_checkpoint, shared_data, tmp_path):
    completer = load(smoke_checkpoint)
    _, _, source = _parity_inputs(completer, None, None, 1000.0, str(shared_data))
    assert source.endswith("000000080-transparent-rgb-img.jpg + " + str(
        shared_data.resolve() / "cleargrasp-sample/real-val/d435/000000080-transparent-depth-img.exr"))
    rgb_t, depth_t, source = _parity_inputs(completer, None, None, 1000.0, str(tmp_path))
    assert source.startswith("synthetic sample")
    assert rgb_t.shape == (1, 3, 64, 80) and depth_t.shape == (1, 1, 64, 80)
    assert 0 <= rgb_t.min() and rgb_t.max() <= 1 and (depth_t > 0).any()


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"ckpt_path": "{tmp}/missing.ckpt"}, "checkpoint not found: {tmp}/missing.ckpt"),
        ({"height": "32"}, "give both height= and width="),
        ({"output": "{tmp}/no/such/folder/model.onnx"}, "output={tmp}/no/such/folder/model.onnx: folder"),
        ({"check.rgb": "{tmp}/missing.jpg", "check.depth": "{tmp}/missing.exr"}, "{tmp}/missing.jpg: file not found"),
        ({"check.rgb": "{tmp}/missing.jpg"}, "give both check.rgb= and check.depth="),
        ({"check.depth_scale": "0"}, "check.depth_scale must be > 0"),
        ({"check.tolerance": "-1"}, "check.tolerance must be a number of metres >= 0"),
    ],
    ids=["missing-ckpt", "height-only", "no-folder", "missing-frame", "rgb-only", "depth-scale", "tolerance"],
)
@pytest.mark.slow
def test_export_bad_input_one_line_exit_2_nothing_written(overrides, message, smoke_checkpoint, tmp_path):
    settings = {"ckpt_path": str(smoke_checkpoint), "output": f"{tmp_path}/model.onnx",
                **{k: v.format(tmp=tmp_path) for k, v in overrides.items()}}
    status, _, stderr = _run_export(*(f"{k}={v}" for k, v in settings.items()))
    assert status == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message.format(tmp=tmp_path) in lines[0], stderr
    assert list(tmp_path.iterdir()) == []
    assert not any(p.suffix == ".onnx" for p in smoke_checkpoint.parent.iterdir())


def test_export_without_the_export_extra_is_one_line(monkeypatch):
    from htmnet.infer import onnx_export

    real_find_spec = onnx_export.importlib.util.find_spec
    monkeypatch.setattr(onnx_export.importlib.util, "find_spec",
                        lambda name, *args: None if name == "onnxscript" else real_find_spec(name, *args))
    with pytest.raises(UserInputError, match=r'^ONNX export needs onnxscript: pip install -e "\.\[export\]"'):
        onnx_export.export_checkpoint("model.ckpt")
