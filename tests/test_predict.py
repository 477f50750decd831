"""Using a trained model: intrinsics, point clouds, the DepthCompleter API and predict.py.

The checkpoint is trained inside the test session (``train.py debug=smoke``); the frames are the
real ClearGrasp sample (``cleargrasp_sample`` fixture), converted in tmp to every depth format.
predict.py runs through its real entry point, in this process for speed (one bad input also in
a subprocess, for the process's exit status); bad inputs must end with status 2, one line on
stderr and nothing written.
"""
from __future__ import annotations

import re
import runpy
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from torch import nn

import htmnet
from htmnet.core.camera import parse_intrinsics
from htmnet.core.device import resolve_device
from htmnet.core.errors import UserInputError
from htmnet.core.pointcloud import depth_to_points, write_ply
from htmnet.data.io import read_depth_png, read_exr_depth, read_mask, read_rgb
from htmnet.infer.completer import DepthCompleter
from htmnet.infer.frame_files import frame_number, pair_frame_files
from htmnet.pretrained import DIR_VARIABLE
from tests.helpers import subprocess_env

REPO_ROOT = Path(__file__).resolve().parents[1]
FRAME = "000000080"
SUBPROCESS_ENV = subprocess_env(PYTHONWARNINGS="ignore")


@pytest.fixture(scope="session")
def completer(smoke_checkpoint: Path) -> DepthCompleter:
    return htmnet.load(smoke_checkpoint)


def _run_predict(monkeypatch, capsys, *overrides: str) -> tuple[int, str]:
    """predict.py's entry point in this process: (exit status, stderr)."""
    monkeypatch.setattr(sys, "argv", ["predict.py", *overrides])
    monkeypatch.chdir(REPO_ROOT)
    try:
        runpy.run_path(str(REPO_ROOT / "predict.py"), run_name="__main__")
        status = 0
    except SystemExit as exit_info:
        status = 0 if exit_info.code is None else exit_info.code
    return status, capsys.readouterr().err


# ----------------------------------------------------------------------------- intrinsics
def test_intrinsics_yaml_rescaled_to_frame_size(frame80):
    camera = parse_intrinsics(frame80["intrinsics"])
    assert camera.size_hw == (720, 1280)
    np.testing.assert_allclose(camera.for_size((720, 1280)), [[921, 0, 642], [0, 921, 359], [0, 0, 1]])
    np.testing.assert_allclose(camera.for_size((360, 320)), [[921 / 4, 0, 642 / 4], [0, 921 / 2, 359 / 2], [0, 0, 1]])


def test_intrinsics_numbers_and_npy(transcg_meta):
    matrix = parse_intrinsics("600,610,320.5,240.5").matrix
    np.testing.assert_allclose(matrix, [[600, 0, 320.5], [0, 610, 240.5], [0, 0, 1]])
    np.testing.assert_allclose(parse_intrinsics([600, 610, 320.5, 240.5]).matrix, matrix)
    transcg = parse_intrinsics(transcg_meta / "camIntrinsics-D435.npy", size_hw=(720, 1280))
    np.testing.assert_allclose(transcg.for_size((360, 640))[0], [927.17 / 2, 0, 651.32 / 2])
    with pytest.raises(UserInputError, match="intrinsics_size"):
        parse_intrinsics(transcg_meta / "camIntrinsics-D435.npy").for_size((360, 640))


@pytest.mark.parametrize(
    "spec, message", [("1,2,3", "four numbers"), ("0,1,2,3", "positive"), ("nope.npy", "not found")]
)
def test_intrinsics_refuses_bad_specs(spec, message):
    with pytest.raises((UserInputError, FileNotFoundError), match=message):
        parse_intrinsics(spec)


# ----------------------------------------------------------------------------- point clouds
def test_depth_to_points_matches_pinhole_by_hand():
    depth = np.array([[1.0, 0.0, np.nan], [2.0, 0.5, -1.0]], np.float32)
    intrinsics = np.array([[100.0, 0, 1.0], [0, 50.0, 0.5], [0, 0, 1]])
    rgb = np.arange(18, dtype=np.uint8).reshape(2, 3, 3)
    points, colors = depth_to_points(depth, intrinsics, rgb)
    # valid pixels (v, u): (0, 0) z=1, (1, 0) z=2, (1, 1) z=0.5
    expected = [[(0 - 1) * 1 / 100, (0 - 0.5) * 1 / 50, 1], [(0 - 1) * 2 / 100, (1 - 0.5) * 2 / 50, 2],
                [(1 - 1) * 0.5 / 100, (1 - 0.5) * 0.5 / 50, 0.5]]
    np.testing.assert_allclose(points, expected, rtol=1e-6)
    np.testing.assert_array_equal(colors, [rgb[0, 0], rgb[1, 0], rgb[1, 1]])


def _read_ply(path: Path) -> tuple[list[str], np.ndarray]:
    """Header lines and vertices of a binary little-endian PLY, parsed independently of write_ply."""
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    kinds = {"float": "<f4", "uchar": "u1"}
    fields = [(line.split()[2], kinds[line.split()[1]]) for line in header if line.startswith("property")]
    count = int(next(line for line in header if line.startswith("element vertex")).split()[2])
    assert len(data) - end == count * np.dtype(fields).itemsize
    return header, np.frombuffer(data, dtype=fields, offset=end)


def test_write_ply_header_and_round_trip(tmp_path):
    points = np.array([[0.1, -0.2, 1.0], [0.3, 0.4, 1.5]], np.float32)
    colors = np.array([[255, 0, 10], [1, 2, 3]], np.uint8)
    header, vertices = _read_ply(write_ply(tmp_path / "cloud.ply", points, colors))
    assert header == ["ply", "format binary_little_endian 1.0", "element vertex 2", "property float x",
                      "property float y", "property float z", "property uchar red", "property uchar green",
                      "property uchar blue", "end_header"]
    np.testing.assert_array_equal(np.stack([vertices[c] for c in "xyz"], 1), points)
    np.testing.assert_array_equal(np.stack([vertices[c] for c in ("red", "green", "blue")], 1), colors)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cloud.ply"]


# ----------------------------------------------------------------------------- frame pairing
def test_cleargrasp_names_pair_by_frame_number(cleargrasp_sample):
    folder = cleargrasp_sample / "real-val" / "d435"
    frames = pair_frame_files(str(folder / "*-transparent-rgb-img.jpg"), str(folder / "*-transparent-depth-img.exr"),
                              mask=str(folder / "*-mask.png"))
    assert [f.stem for f in frames] == [f"{n:09d}-transparent-rgb-img" for n in (80, 123, 130)]
    assert all(frame_number(f.depth) == frame_number(f.rgb) == frame_number(f.mask) for f in frames)
    assert frames[1].depth.name == "000000123-transparent-depth-img.exr"
    with pytest.raises(UserInputError, match="frame 80 matches both"):
        pair_frame_files(str(folder), str(folder / "*-transparent-depth-img.exr"))


# ----------------------------------------------------------------------------- the Python API
@pytest.mark.slow
def test_api_completes_at_input_resolution(completer, frame80):
    rgb, depth, mask = read_rgb(frame80["rgb"]), read_exr_depth(frame80["depth"]), read_mask(frame80["mask"])
    assert completer.image_size == (64, 80)
    pred = completer.complete(rgb, depth, mask)
    assert pred.shape == (720, 1280) and pred.dtype == np.float32
    assert np.isfinite(pred).all() and (pred >= 0).all()
    # the default model's completion and trust at the working size (this 16:9 frame by the short
    # side of a 64x80 model: 64x112), resized back bilinearly and blended with the frame's own
    # readings at 1280x720, are what complete returns
    inputs = completer.network_inputs([rgb], [depth], [mask])
    assert inputs[1].shape[-2:] == (64, 112)
    with torch.inference_mode():
        completed, trust = (m[0, 0].numpy() for m in completer.net.completion_and_trust(*inputs))
    completed, trust = (cv2.resize(m, (1280, 720), interpolation=cv2.INTER_LINEAR) for m in (completed, trust))
    reading = np.where(np.isfinite(depth) & (depth > 0), depth, 0)
    expected = np.where(reading > 0, trust * reading + (1 - trust) * completed, completed)
    np.testing.assert_allclose(pred, expected, atol=1e-6)
    # a frame of another size in the same batch gets its own size back; NaN counts as "no reading"
    half_rgb, half_depth = rgb[::2, ::2], depth[::2, ::2]  # strided views are fine
    with_nan = half_depth.copy()
    with_nan[half_depth == 0] = np.nan
    both = completer.complete_batch([rgb, half_rgb, half_rgb], [depth, half_depth, with_nan])
    assert [p.shape for p in both] == [(720, 1280), (360, 640), (360, 640)]
    np.testing.assert_allclose(both[0], completer.complete(rgb, depth), atol=1e-5)
    np.testing.assert_array_equal(both[1], both[2])


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda rgb, depth: (rgb, depth[:, :-8]), "depth is 1272x720 but the RGB image"),
        (lambda rgb, depth: (rgb.astype(np.float32) / 255, depth), "uint8 RGB image.*astype"),
        (lambda rgb, depth: (rgb, (depth * 1000).astype(np.uint16)), "float metres, got uint16"),
        (lambda rgb, depth: (rgb, np.zeros_like(depth)), "all zero"),
        (lambda rgb, depth: (rgb, np.full_like(depth, np.nan)), "no finite value"),
        (lambda rgb, depth: (rgb, depth * 1000), r"range \[0.1, 6\] m .*wrong units"),
    ],
    ids=["size", "float-rgb", "uint16-depth", "zero", "nan", "millimetres"],
)
def test_api_refuses_bad_frames(completer, frame80, change, message):
    rgb, depth = change(read_rgb(frame80["rgb"]), read_exr_depth(frame80["depth"]))
    with pytest.raises(UserInputError, match=message):
        completer.complete(rgb, depth)


def test_device_is_resolved_in_one_place_and_a_missing_one_is_one_line():
    assert resolve_device("auto") == torch.device("cuda" if torch.cuda.is_available() else "cpu")
    assert resolve_device("cpu") == torch.device("cpu")
    with pytest.raises(UserInputError, match=re.escape("device='tpu' is not a torch device; use cpu, cuda, cuda:N")):
        resolve_device("tpu")
    with pytest.raises(UserInputError, match=re.escape("bench.device='tpu' is not a torch device")):
        resolve_device("tpu", setting="bench.device")
    count = torch.cuda.device_count() if torch.cuda.is_available() else 0
    missing = f"cuda:{count}"  # one past the last GPU: on a machine without one, cuda:0
    with pytest.raises(UserInputError, match=re.escape(f"device='{missing}' but this machine has")):
        DepthCompleter(nn.Identity(), (16, 16), 0.1, 2.0, device=missing)


# ----------------------------------------------------------------------------- predict.py
@pytest.fixture(scope="session")
def depth_formats(tmp_path_factory, cleargrasp_sample) -> Path:
    """Frames 80 / 123 / 130's raw depth as uint16 millimetre PNG, float32 .npy and the original EXR."""
    folder = tmp_path_factory.mktemp("depth-formats")
    source = cleargrasp_sample / "real-val" / "d435"
    depth80 = read_exr_depth(source / f"{FRAME}-transparent-depth-img.exr")
    cv2.imwrite(str(folder / f"{FRAME}-depth.png"), np.round(depth80 * 1000).astype(np.uint16))
    np.save(folder / "000000123-depth.npy", read_exr_depth(source / "000000123-transparent-depth-img.exr"))
    (folder / "000000130-depth.exr").symlink_to(source / "000000130-transparent-depth-img.exr")
    return folder


def test_predict_one_frame_writes_every_output(smoke_checkpoint, frame80, completer, tmp_path, monkeypatch, capsys):
    out_dir = tmp_path / "out"
    status, stderr = _run_predict(
        monkeypatch, capsys, f"ckpt_path={smoke_checkpoint}", f"rgb={frame80['rgb']}", f"depth={frame80['depth']}",
        f"mask={frame80['mask']}", f"gt={frame80['gt']}", f"intrinsics={frame80['intrinsics']}", f"out_dir={out_dir}",
    )
    assert status == 0, stderr
    stem = f"{FRAME}-transparent-rgb-img"
    assert sorted(p.name for p in out_dir.iterdir()) == sorted(
        f"{stem}{suffix}" for suffix in ("_depth.png", "_depth.npy", "_panel.png", "_trust.png", "_trust.npy", ".ply"))
    pred = np.load(out_dir / f"{stem}_depth.npy")
    assert pred.shape == (720, 1280) and pred.dtype == np.float32
    png = read_depth_png(out_dir / f"{stem}_depth.png", 1000.0)
    assert np.abs(png - pred).max() <= 0.0005 + 1e-6  # millimetre rounding
    expected = completer.complete(
        read_rgb(frame80["rgb"]), read_exr_depth(frame80["depth"]), read_mask(frame80["mask"])
    )
    np.testing.assert_allclose(pred, expected, atol=1e-5)
    panel = read_rgb(out_dir / f"{stem}_panel.png")
    assert panel.shape == (720, 6 * 1280, 3)  # rgb | raw | completed | gt | |d-d*|/d* | trust
    # the trust of the default model: the probability that each reading is right, 0 without one
    trust = np.load(out_dir / f"{stem}_trust.npy")
    expected = completer.complete(read_rgb(frame80["rgb"]), read_exr_depth(frame80["depth"]), return_trust=True).trust
    assert trust.shape == (720, 1280) and trust.dtype == np.float32
    np.testing.assert_allclose(trust, expected, atol=1e-6)
    raw = read_exr_depth(frame80["depth"])
    assert (trust[~(np.isfinite(raw) & (raw > 0))] == 0).all() and 0 < trust.max() <= 1
    png = cv2.imread(str(out_dir / f"{stem}_trust.png"), cv2.IMREAD_UNCHANGED)
    assert png.dtype == np.uint8 and png.shape == (720, 1280)
    assert np.abs(png.astype(int) - np.round(255 * trust)).max() == 0
    header, vertices = _read_ply(out_dir / f"{stem}.ply")
    assert f"element vertex {int((pred > 0).sum())}" in header and "property uchar red" in header
    assert len(vertices) == int((pred > 0).sum()) > 0  # one point per pixel with depth (invalid ones: see above)
    k = parse_intrinsics(frame80["intrinsics"]).for_size((720, 1280))
    rows, cols = np.nonzero(pred > 0)  # vertices follow the valid pixels in row-major order
    for i in (0, len(rows) // 2, len(rows) - 1):
        v, u = rows[i], cols[i]
        z = pred[v, u]
        expected_xyz = [(u - k[0, 2]) * z / k[0, 0], (v - k[1, 2]) * z / k[1, 1], z]
        np.testing.assert_allclose([vertices[i][c] for c in "xyz"], expected_xyz, rtol=1e-5)
        rgb = read_rgb(frame80["rgb"])[v, u]
        assert [vertices[i][c] for c in ("red", "green", "blue")] == list(rgb)


def test_predict_runs_without_the_lightning_module(smoke_checkpoint, frame80, completer, tmp_path, monkeypatch, capsys):
    from htmnet.train.module import DepthCompletionModule

    def refuse(*args, **kwargs):
        raise AssertionError("predict.py built a DepthCompletionModule")

    monkeypatch.setattr(DepthCompletionModule, "__init__", refuse)
    status, stderr = _run_predict(monkeypatch, capsys, f"ckpt_path={smoke_checkpoint}", f"rgb={frame80['rgb']}",
                                  f"depth={frame80['depth']}", f"out_dir={tmp_path}")
    assert status == 0, stderr
    expected = completer.complete(read_rgb(frame80["rgb"]), read_exr_depth(frame80["depth"]))
    np.testing.assert_allclose(np.load(tmp_path / f"{FRAME}-transparent-rgb-img_depth.npy"), expected, atol=1e-5)


def test_predict_folder_of_mixed_depth_formats(smoke_checkpoint, cleargrasp_sample, depth_formats, completer, tmp_path,
                                               monkeypatch, capsys):
    rgb_glob = str(cleargrasp_sample / "real-val" / "d435" / "*-transparent-rgb-img.jpg")
    status, stderr = _run_predict(monkeypatch, capsys, f"ckpt_path={smoke_checkpoint}", f"rgb={rgb_glob}",
                                  f"depth={depth_formats}", f"out_dir={tmp_path / 'out'}", "batch_size=2",
                                  "intrinsics=[460.5,460.5,321,179.5]", "intrinsics_size=[360,640]")
    assert status == 0, stderr
    written = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert len(written) == 18 and sum(name.endswith(".ply") for name in written) == 3  # 6 files a frame
    depth_files = {80: f"{FRAME}-depth.png", 123: "000000123-depth.npy", 130: "000000130-depth.exr"}
    for number, name in depth_files.items():
        stem = f"{number:09d}-transparent-rgb-img"
        pred = np.load(tmp_path / "out" / f"{stem}_depth.npy")
        rgb = read_rgb(cleargrasp_sample / "real-val" / "d435" / f"{stem}.jpg")
        raw = (
            np.load(depth_formats / name)
            if name.endswith(".npy")
            else (
                read_depth_png(depth_formats / name, 1000.0)
                if name.endswith(".png")
                else read_exr_depth(depth_formats / name)
            )
        )
        np.testing.assert_allclose(pred, completer.complete(rgb, raw), atol=1e-5)
        png = read_depth_png(tmp_path / "out" / f"{stem}_depth.png", 1000.0)
        assert png.shape == (720, 1280) and np.abs(png - pred).max() <= 0.0005 + 1e-6
    # the half-resolution intrinsics were scaled up to the frames: the same cloud as the YAML's
    header, vertices = _read_ply(tmp_path / "out" / f"{FRAME}-transparent-rgb-img.ply")
    pred = np.load(tmp_path / "out" / f"{FRAME}-transparent-rgb-img_depth.npy")
    points, _ = depth_to_points(
        pred, parse_intrinsics(cleargrasp_sample / "real-val" / "d435" / "camera_intrinsics.yaml").for_size(pred.shape)
    )
    np.testing.assert_allclose(np.stack([vertices[c] for c in "xyz"], 1), points, rtol=1e-6)


@pytest.mark.slow
def test_predict_bad_input_exits_2_in_a_real_process(smoke_checkpoint, frame80, tmp_path):
    small_depth = tmp_path / "small.npy"
    np.save(small_depth, read_exr_depth(frame80["depth"])[::2, ::2])
    result = subprocess.run(
        [sys.executable, "predict.py", f"ckpt_path={smoke_checkpoint}", f"rgb={frame80['rgb']}",
         f"depth={small_depth}", f"out_dir={tmp_path / 'out'}"],
        cwd=REPO_ROOT, env=SUBPROCESS_ENV, capture_output=True, text=True,
    )
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"error: {small_depth}: depth is 640x360 but the RGB image ({frame80['rgb']}) is 1280x720; "
        "give both at the same resolution"
    ]
    assert not (tmp_path / "out").exists()


def _bad_inputs(tmp: Path, frame80: dict[str, Path], checkpoint: Path) -> dict[str, tuple[dict[str, str], str]]:
    """name -> (overrides, text the one-line error must contain)."""
    depth = read_exr_depth(frame80["depth"])
    truncated = tmp / "truncated.jpg"
    truncated.write_bytes(frame80["rgb"].read_bytes()[:2000])
    eight_bit = tmp / "eight_bit.png"
    cv2.imwrite(str(eight_bit), np.clip(depth * 100, 0, 255).astype(np.uint8))
    np.save(tmp / "zero.npy", np.zeros_like(depth))
    np.save(tmp / "nan.npy", np.full_like(depth, np.nan))
    np.save(tmp / "millimetres.npy", depth * 1000)
    np.save(tmp / "corrupt.npy", np.zeros(3))
    small_mask = tmp / "mask_small.png"
    cv2.imwrite(str(small_mask), read_mask(frame80["mask"])[::2, ::2].astype(np.uint8) * 255)
    (tmp / "notes.txt").write_text("fx: 1\n")
    (tmp / "camera.yaml").write_text("fx: 1\nfy: 1\n")
    np.save(tmp / "skewed.npy", np.array([[900.0, 5, 640], [0, 900, 360], [0, 0, 1]]))
    checkpoint_data = torch.load(checkpoint, map_location="cpu", weights_only=False)
    model = checkpoint_data["hyper_parameters"]["config"]["model"]
    model.get("net", model)["fusion"]["num_blocks"] += 1  # HTMNet, alone or inside the default job's model
    torch.save(checkpoint_data, tmp / "other_config.ckpt")
    (tmp / "garbage.ckpt").write_bytes(b"not a checkpoint")
    folder = tmp / "folder"
    folder.mkdir()
    np.save(folder / "0080-depth.npy", depth)
    np.save(folder / "0123-depth.npy", np.zeros_like(depth))
    rgb_folder = tmp / "rgb_folder"
    rgb_folder.mkdir()
    for number in ("0080", "0123"):
        (rgb_folder / f"{number}-rgb.jpg").symlink_to(frame80["rgb"])
    return {
        "corrupt-rgb": ({"rgb": str(truncated)}, f"{truncated}: not a decodable image"),
        "missing-rgb": ({"rgb": str(tmp / "missing.jpg")}, f"{tmp / 'missing.jpg'}: file not found"),
        "8-bit-depth": ({"depth": str(eight_bit)}, f"{eight_bit}: depth PNG must be 16-bit"),
        "zero-depth": ({"depth": str(tmp / "zero.npy")}, f"{tmp / 'zero.npy'}: depth is all zero"),
        "nan-depth": ({"depth": str(tmp / "nan.npy")}, f"{tmp / 'nan.npy'}: depth has no finite value"),
        "mm-as-metres": ({"depth": str(tmp / "millimetres.npy")}, "wrong units?"),
        "corrupt-npy": ({"depth": str(tmp / "corrupt.npy")}, f"{tmp / 'corrupt.npy'}: depth .npy must be"),
        "wrong-suffix": ({"depth": str(tmp / "notes.txt")}, "unsupported depth file type '.txt'"),
        "mask-size": ({"mask": str(small_mask)}, f"{small_mask}: the mask must be 1280x720 like the depth"),
        "gt-size": ({"gt": str(tmp / "small.npy")}, f"{tmp / 'small.npy'}: ground truth is 640x360 but the frame"),
        "other-config": ({"ckpt_path": str(tmp / "other_config.ckpt")}, "weights do not match the network"),
        "garbage-ckpt": ({"ckpt_path": str(tmp / "garbage.ckpt")}, "cannot read checkpoint"),
        "no-ckpt": ({"ckpt_path": "null"}, "ckpt_path= is required"),
        "bad-intrinsics": ({"intrinsics": str(tmp / "missing.yaml")}, "intrinsics file not found"),
        "intrinsics-numbers": ({"intrinsics": "[1,2,3]"}, "expected four numbers"),
        "intrinsics-yaml": (
            {"intrinsics": str(tmp / "camera.yaml")},
            f"{tmp / 'camera.yaml'}: expected fx, fy, cx, cy",
        ),
        "intrinsics-npy": (
            {"intrinsics": str(tmp / "skewed.npy")},
            f"{tmp / 'skewed.npy'}: not a pinhole camera matrix",
        ),
        "intrinsics-size": ({"intrinsics": "[921,921,1642,359]"}, "outside the 1280x720 frame"),
        "later-frame-bad": (
            {"rgb": str(rgb_folder), "depth": str(folder)},
            f"{folder / '0123-depth.npy'}: depth is all zero",
        ),
        "unpaired": ({"rgb": str(rgb_folder), "depth": str(tmp / "folder" / "0080-*")}, "no file for frame 123"),
        "depth-scale": ({"depth_scale": "0"}, "depth_scale must be > 0"),
    }


BAD_INPUTS = [
    "corrupt-rgb",
    "missing-rgb",
    "8-bit-depth",
    "zero-depth",
    "nan-depth",
    "mm-as-metres",
    "corrupt-npy",
    "wrong-suffix",
    "mask-size",
    "gt-size",
    "other-config",
    "garbage-ckpt",
    "no-ckpt",
    "bad-intrinsics",
    "intrinsics-numbers",
    "intrinsics-yaml",
    "intrinsics-npy",
    "intrinsics-size",
    "later-frame-bad",
    "unpaired",
    "depth-scale",
]


@pytest.fixture(scope="module")
def bad_input_table(tmp_path_factory, frame80, smoke_checkpoint):
    tmp = tmp_path_factory.mktemp("bad-inputs")
    np.save(tmp / "small.npy", read_exr_depth(frame80["depth"])[::2, ::2])
    return _bad_inputs(tmp, frame80, smoke_checkpoint)


@pytest.mark.parametrize("case", BAD_INPUTS)
@pytest.mark.slow
def test_predict_bad_input_one_line_exit_2_nothing_written(case, bad_input_table, smoke_checkpoint, frame80, tmp_path,
                                                            monkeypatch, capsys):
    changes, expected = bad_input_table[case]
    settings = {"ckpt_path": str(smoke_checkpoint), "rgb": str(frame80["rgb"]), "depth": str(frame80["depth"]),
                "intrinsics": str(frame80["intrinsics"]), **changes}
    out_dir = tmp_path / "out"
    monkeypatch.setenv(DIR_VARIABLE, str(tmp_path))  # an install without shipped weights: ckpt_path=null is an error
    status, stderr = _run_predict(monkeypatch, capsys, *(f"{k}={v}" for k, v in settings.items()), f"out_dir={out_dir}")
    assert status == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and expected in lines[0], stderr
    assert not out_dir.exists()
