"""Fuzzing the user-facing inputs of predict.py, eval.py and train.py debug=smoke.

More than 200 malformed inputs — truncated PNG / JPEG / EXR / NPY files, wrong dtypes and shapes,
1x1 frames and 10,000x10,000 headers, NaN / Inf depth, mismatched sizes, unknown extensions,
empty folders, missing or unreadable paths, damaged checkpoints and bad values of every config
group — each run through the script's real entry point (``python SCRIPT.py ...`` as a user runs
it, in this process for speed: the shared smoke checkpoint is read from disk once and its
network reused). For every one: exit status 2, one line on stderr that names the file or the
config key, no traceback, and nothing written. ``test_cli_contract_in_real_processes`` checks the
same contract in separate processes for one input of each script.
"""
from __future__ import annotations

import functools
import os
import runpy
import shutil
import struct
import subprocess
import sys
import zlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

import htmnet.infer.completer
import htmnet.train.module
from htmnet.data.io import write_exr_depth
from htmnet.models.checkpoint import load_network
from tests.helpers import REPO_ROOT, subprocess_env

HW = (48, 64)


@dataclass(frozen=True)
class Case:
    """One malformed input: the script, its overrides, and the file or key its error line must name."""

    script: str
    overrides: tuple[str, ...]
    names: str


def _png_header(width: int, height: int, bit_depth: int = 8, colour: int = 2) -> bytes:
    """A PNG signature and IHDR chunk claiming ``width`` x ``height``, with no image data after it."""
    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, colour, 0, 0, 0)
    chunk = b"IHDR" + ihdr
    return b"\x89PNG\r\n\x1a\n" + struct.pack(">I", len(ihdr)) + chunk + struct.pack(">I", zlib.crc32(chunk))


def _npy_header(shape: tuple[int, ...], dtype: str = "<f4") -> bytes:
    """An .npy version-1 header claiming ``shape``, with no data after it."""
    header = repr({"descr": dtype, "fortran_order": False, "shape": shape}).encode("latin1")
    header += b" " * (63 - (len(header) + 10) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header


class Frames:
    """A good 64x48 frame in every file format, and the malformed files made from it."""

    def __init__(self, root: Path) -> None:
        self.root = root
        rng = np.random.default_rng(0)
        self.rgb = cv2.resize(rng.integers(0, 256, (6, 8, 3), dtype=np.uint8), HW[::-1], interpolation=cv2.INTER_CUBIC)
        self.depth = np.linspace(0.5, 1.2, HW[0] * HW[1], dtype=np.float32).reshape(HW)
        self.depth[10:20, 10:30] = 0  # a hole to complete
        self.good = {
            "rgb.png": self._write_image("rgb.png", self.rgb[..., ::-1]),
            "rgb.jpg": self._write_image("rgb.jpg", self.rgb[..., ::-1]),
            "depth.png": self._write_image("depth.png", np.round(self.depth * 1000).astype(np.uint16)),
            "depth.npy": self._write_npy("depth.npy", self.depth),
            "depth.exr": self._write_exr("depth.exr", self.depth),
            "mask.png": self._write_image("mask.png", (self.depth == 0).astype(np.uint8) * 255),
            "gt.exr": self._write_exr("gt.exr", np.full(HW, 0.9, np.float32)),
            "gt.npy": self._write_npy("gt.npy", np.full(HW, 0.9, np.float32)),
        }

    def path(self, name: str) -> Path:
        return self.root / name

    def _write_image(self, name: str, image: np.ndarray) -> Path:
        cv2.imwrite(str(self.path(name)), image)
        return self.path(name)

    def _write_npy(self, name: str, array: np.ndarray) -> Path:
        np.save(self.path(name), array, allow_pickle=True)
        return self.path(name)

    def _write_exr(self, name: str, depth: np.ndarray) -> Path:
        write_exr_depth(self.path(name), depth)
        return self.path(name)

    def _write_bytes(self, name: str, data: bytes) -> Path:
        self.path(name).write_bytes(data)
        return self.path(name)

    def truncated(self, source: str, length: int | None) -> Path:
        """``source`` cut to ``length`` bytes (None: to half its length)."""
        data = self.good[source].read_bytes()
        cut = len(data) // 2 if length is None else length
        return self._write_bytes(f"cut{cut}-{source}", data[:cut])


def _predict_cases(frames: Frames, checkpoint: Path, bad_checkpoints: dict[str, Path]) -> list[Case]:
    f = frames
    base = {"rgb": str(f.good["rgb.png"]), "depth": str(f.good["depth.npy"])}

    def case(names: str | Path, **changes: object) -> Case:
        settings = {"ckpt_path": str(checkpoint), **base, **{k: str(v) for k, v in changes.items()}}
        return Case("predict.py", tuple(f"{k}={v}" for k, v in settings.items()), str(names))

    cases = []
    # truncated files of every format, in every role
    roles = {"rgb.png": "rgb", "rgb.jpg": "rgb", "depth.png": "depth", "depth.npy": "depth", "depth.exr": "depth",
             "mask.png": "mask", "gt.exr": "gt", "gt.npy": "gt"}
    for source, role in roles.items():
        for length in (0, 1, 7, 40, None):
            path = f.truncated(source, length)
            cases.append(case(path, **{role: path}))
    # wrong dtypes and shapes of depth arrays
    for dtype in ("int8", "int16", "int32", "int64", "uint16", "bool", "complex64"):
        path = f._write_npy(f"depth-{dtype}.npy", (f.depth * 1000).astype(dtype))
        cases.append(case(path, depth=path))
    path = f._write_npy("depth-object.npy", np.array([f.depth, "text"], dtype=object))
    cases.append(case(path, depth=path))
    path = f._write_npy("depth-text.npy", np.array(["0.5", "1.0"]))
    cases.append(case(path, depth=path))
    for shape in ((HW[0] * HW[1],), (2, *HW), (*HW, 3), (0, 0), (), (HW[1], HW[0]), (HW[0], HW[1] + 1)):
        path = f._write_npy(f"depth-shape{'x'.join(map(str, shape)) or 'scalar'}.npy",
                            np.full(shape, 0.8, np.float32))
        cases.append(case(path, depth=path))
    path = f._write_image("depth-8bit.png", np.full(HW, 80, np.uint8))
    cases.append(case(path, depth=path))
    path = f._write_image("depth-3channel.png", np.full((*HW, 3), 800, np.uint16))
    cases.append(case(path, depth=path))
    path = f._write_image("mask-16bit-3ch.png", np.zeros((HW[0] // 2, HW[1], 3), np.uint16))
    cases.append(case(path, mask=path))
    # 1x1 frames and 10,000 x 10,000 headers
    one_rgb, one_depth = f._write_image("one-rgb.png", f.rgb[:1, :1]), f._write_npy("one-depth.npy", f.depth[:1, :1])
    cases += [case(one_depth, rgb=one_rgb, depth=one_depth), case(one_depth, depth=one_depth)]
    one_depth_png = f._write_image("one-depth.png", np.full((1, 1), 800, np.uint16))
    cases.append(case(one_depth_png, rgb=one_rgb, depth=one_depth_png))
    for name, data, role in (("huge-rgb.png", _png_header(10_000, 10_000), "rgb"),
                             ("huge-depth.png", _png_header(10_000, 10_000, 16, 0), "depth"),
                             ("huge-mask.png", _png_header(10_000, 10_000, 8, 0), "mask"),
                             ("huge-depth.npy", _npy_header((10_000, 10_000)), "depth"),
                             ("huge-gt.npy", _npy_header((10_000, 10_000)), "gt")):
        path = f._write_bytes(name, data)
        cases.append(case(path, **{role: path}))
    # NaN / Inf / no usable depth
    for name, value in (("nan", np.nan), ("inf", np.inf), ("neginf", -np.inf), ("negative", -0.8), ("zero", 0.0),
                        ("far", 50.0), ("near", 0.01)):
        path = f._write_npy(f"depth-{name}.npy", np.full(HW, value, np.float32))
        cases.append(case(path, depth=path))
        exr = f._write_exr(f"depth-{name}.exr", np.full(HW, value, np.float32))
        cases.append(case(exr, depth=exr))
    mixed = np.where(np.indices(HW).sum(0) % 2 == 0, np.nan, np.inf).astype(np.float32)
    path = f._write_npy("depth-nan-inf.npy", mixed)
    cases.append(case(path, depth=path))
    path = f._write_image("depth-zero.png", np.zeros(HW, np.uint16))
    cases.append(case(path, depth=path))
    # mismatched sizes
    for name, size in (
        ("small", (HW[0] // 2, HW[1] // 2)),
        ("large", (HW[0] * 2, HW[1] * 2)),
        ("wide", (HW[0], HW[1] * 2)),
    ):
        depth = f._write_npy(f"depth-{name}.npy", cv2.resize(f.depth, size[::-1], interpolation=cv2.INTER_NEAREST))
        cases.append(case(depth, depth=depth))
        mask = f._write_image(f"mask-{name}.png", np.zeros(size, np.uint8))
        cases.append(case(mask, mask=mask))
        gt = f._write_npy(f"gt-{name}.npy", np.full(size, 0.9, np.float32))
        cases.append(case(gt, gt=gt))
    # unknown extensions and contents that do not match them
    for name in ("depth.txt", "depth.bmp", "depth.tiff", "depth", "depth.npz", "depth.jpg"):
        path = f._write_bytes(f"ext-{name}", f.good["depth.png"].read_bytes())
        cases.append(case(path, depth=path))
    for name, role in (("rgb.txt", "rgb"), ("rgb.gif", "rgb"), ("rgb", "rgb"), ("mask.txt", "mask"), ("gt.txt", "gt")):
        path = f._write_bytes(f"ext-{name}", b"not an image\n")
        cases.append(case(path, **{role: path}))
    text_png = f._write_bytes("text.png", b"just text, not a PNG\n")
    cases += [case(text_png, rgb=text_png), case(text_png, depth=text_png), case(text_png, mask=text_png)]
    # empty folders, globs that match nothing, missing and unreadable paths
    empty = f.root / "empty"
    empty.mkdir()
    for role in ("rgb", "depth", "mask", "gt"):
        cases.append(case(empty, **{role: empty}))
        cases.append(case(f.root / "nothing-*.png", **{role: f.root / "nothing-*.png"}))
        cases.append(case(f.root / f"missing-{role}.png", **{role: f.root / f"missing-{role}.png"}))
    broken = f.root / "broken-link.png"
    broken.symlink_to(f.root / "gone.png")
    cases.append(case(broken, rgb=broken))
    folder_png = f.root / "folder.png"
    folder_png.mkdir()
    cases += [
        case(folder_png, depth=folder_png / "x.png"),
        case(f.good["rgb.png"] / "x.png", depth=f.good["rgb.png"] / "x.png"),
    ]
    if os.geteuid() != 0:  # root reads files whatever their permissions
        locked = f._write_bytes("locked.png", f.good["rgb.png"].read_bytes())
        locked.chmod(0)
        cases.append(case(locked, rgb=locked))
    # settings and checkpoints
    for key, value in (("depth_scale", 0), ("depth_scale", -1000), ("depth_scale", "abc"), ("batch_size", 0),
                       ("batch_size", -2), ("batch_size", "many"), ("device", "tpu"), ("image_size", "[0,0]"),
                       ("image_size", "[16]"), ("image_size", "[16,-16]"), ("intrinsics", "[1,2,3]"),
                       ("intrinsics", "[a,b,c,d]"), ("intrinsics", "[0,0,0,0]"),
                       ("nonexistent_key", 1)):
        cases.append(case(key, **{key: value}))
    for name, path in bad_checkpoints.items():
        cases.append(case(path, ckpt_path=path))
    return cases


def _eval_cases(run_dir: Path, bad_checkpoints: dict[str, Path]) -> list[Case]:
    def case(names: str | Path, *overrides: str) -> Case:
        return Case("eval.py", ("debug=smoke", "model=raw_depth", *overrides, f"hydra.run.dir={run_dir}"), str(names))

    cases = [case(path, "model=htmnet", f"ckpt_path={path}") for path in bad_checkpoints.values()]
    cases += [
        case(key, f"{key}={value}")
        for key, value in (
            ("data.batch_size", 0),
            ("data.batch_size", -1),
            ("data.batch_size", "abc"),
            ("data.num_workers", -1),
            ("data.image_size", "[0,0]"),
            ("data.image_size", "[8]"),
            ("data.image_size", "[16,16,16]"),
            ("data.image_size", "abc"),
            ("data.depth_min", 7.0),
            ("data.depth_max", -1),
            ("data.num_test", 0),
            ("data.seed", "abc"),
            ("data.depth_max", "far"),
            ("data.max_objects", -1),
            ("data.shapes", "[pyramid]"),
            ("data.transparent_prob", 2),
            ("metrics.protocol", "nyu"),
            ("metrics.depth_min", "abc"),
            ("trainer.accelerator", "tpu_v9"),
            ("trainer.precision", "7-bit"),
            ("trainer.devices", 0),
            ("trainer.limit_test_batches", -1),
            ("seed", "abc"),
            ("model._target_", "htmnet.models.NoSuchNet"),
            ("data._target_", "htmnet.data.NoSuchData"),
            ("trainer.no_such_option", 1),
            ("data.no_such_option", 1),
        )
    ]
    cases += [case(group, f"{group}=no_such_option") for group in (
        "data", "model", "encoder", "fusion", "decoder", "loss", "optimizer", "scheduler", "trainer", "logger",
        "callbacks", "experiment", "sweep", "debug", "hydra/launcher")]
    for name in ("cleargrasp", "transcg", "std"):
        cases.append(case("data.root", f"data={name}", f"data.root={run_dir.parent / 'no-dataset-here'}"))
    cases += [case("data.split", "data=cleargrasp", f"data.root={run_dir.parent}", "data.split=no-such-split"),
              case("data.batch_size", "data.batch_size"), case("data.image_size", "data.image_size=[1,2"),
              case("model", "model=htmnet")]
    return cases


def _train_cases(run_dir: Path, bad_checkpoints: dict[str, Path], weights_only: Path) -> list[Case]:
    def case(names: str | Path, *overrides: str) -> Case:
        return Case("train.py", ("debug=smoke", *overrides, f"hydra.run.dir={run_dir}"), str(names))

    cases = [case(path, f"ckpt_path={path}") for path in [*bad_checkpoints.values(), weights_only]]
    cases += [case(key, f"{key}={value}") for key, value in (
        ("data.batch_size", 0), ("data.num_train", 0), ("data.image_size", "[4,4]"), ("data.num_workers", -3),
        ("optimizer.lr", -1), ("optimizer.lr", "abc"), ("optimizer.weight_decay", -1), ("optimizer.betas", "[2,0.9]"),
        ("scheduler._target_", "torch.optim.lr_scheduler.NoSuchLR"), ("loss.alpha", "abc"),
        ("trainer.max_epochs", -2), ("trainer.gradient_clip_val", "abc"), ("trainer.accumulate_grad_batches", 0),
        ("callbacks.last_checkpoint.every_n_train_steps", 0), ("bfm.depth", 0), ("bfm.num_heads", 7),
        ("fusion.no_such_option", 1), ("test_after_fit", "maybe"), ("sweep.resume", run_dir.parent),
    )]
    return cases


@pytest.fixture(scope="module")
def fuzz_cases(tmp_path_factory, smoke_checkpoint: Path) -> tuple[list[Case], Path]:
    root = tmp_path_factory.mktemp("fuzz")
    frames = Frames(root)
    data = smoke_checkpoint.read_bytes()
    full = torch.load(smoke_checkpoint, map_location="cpu", weights_only=False)
    bad = {
        "empty": frames._write_bytes("empty.ckpt", b""),
        "head": frames._write_bytes("head.ckpt", data[:1024]),
        "half": frames._write_bytes("half.ckpt", data[: len(data) // 2]),
        "tail-cut": frames._write_bytes("tail-cut.ckpt", data[:-100]),
        "text": frames._write_bytes("text.ckpt", b"model: htmnet\n"),
        "missing": root / "missing.ckpt",
        "folder": root,
    }
    torch.save({"state_dict": {"w": torch.zeros(2)}}, root / "foreign-dict.ckpt")
    torch.save(torch.zeros(3), root / "foreign-tensor.ckpt")
    torch.save({**full, "hyper_parameters": {"config": {"data": full["hyper_parameters"]["config"]["data"]}}},
               root / "no-model-config.ckpt")
    bad.update({name: root / f"{name}.ckpt" for name in ("foreign-dict", "foreign-tensor", "no-model-config")})
    weights_only = root / "weights-only.ckpt"
    torch.save({k: full[k] for k in ("state_dict", "hyper_parameters")}, weights_only)
    run_dir = root / "run"
    cases = _predict_cases(frames, smoke_checkpoint, bad) + _eval_cases(run_dir, bad)
    cases += _train_cases(run_dir, bad, weights_only)
    return cases, run_dir


def names_it(line: str, names: str) -> bool:
    """Whether an error line names a file (its path) or a config key (each part of ``group.key``)."""
    if "/" in names and not names.startswith(("data/", "hydra/")):
        return names in line
    return all(part.lower() in line.lower() for part in names.replace("/", ".").split("."))


def _run_script(monkeypatch, capsys, case: Case) -> tuple[int, str]:
    """``python SCRIPT overrides...`` in this process: (exit status, stderr)."""
    monkeypatch.setattr(sys, "argv", [case.script, *case.overrides])
    monkeypatch.chdir(REPO_ROOT)
    try:
        runpy.run_path(str(REPO_ROOT / case.script), run_name="__main__")
        status = 0
    except SystemExit as exit_info:
        status = 0 if exit_info.code is None else exit_info.code
    return status, capsys.readouterr().err


def _written(run_dir: Path, out_dir: Path) -> list[str]:
    """What a failed run left behind, beyond Hydra's own record of it (.hydra/ and the log file)."""
    left = [str(p) for p in out_dir.rglob("*")] if out_dir.exists() else []
    if run_dir.exists():
        left += [str(p) for p in run_dir.iterdir() if p.name != ".hydra" and p.suffix != ".log"]
    return left


def probe_the_run_mode_once_per_script(monkeypatch) -> dict[str, object]:
    """Make Hydra's run-mode probe for real on each script's first input only; ``{config name: mode it found}``.

    Before it runs a job, ``@hydra.main`` composes the whole config once only to read ``hydra.mode``
    (Hydra's ``get_mode``) and then again to run. conf/ leaves ``hydra.mode`` unset, so the probe
    answers None (a single run) whatever the input: skipped after each script's first input (whose
    config composes), it halves the time the fuzz spends composing configs."""
    from hydra._internal.hydra import Hydra

    real_get_mode, probed = Hydra.get_mode, {}

    def get_mode_once(hydra: Hydra, config_name: str, overrides: list[str]):
        if config_name not in probed:
            probed[config_name] = real_get_mode(hydra, config_name=config_name, overrides=overrides)
        return probed[config_name]

    monkeypatch.setattr(Hydra, "get_mode", get_mode_once)
    return probed


@pytest.mark.slow
def test_at_least_200_malformed_inputs_each_exit_2_with_one_line_naming_it(fuzz_cases, smoke_checkpoint, tmp_path,
                                                                             monkeypatch, capsys):
    cases, run_dir = fuzz_cases
    assert len(cases) >= 200, len(cases)
    cached = functools.lru_cache(maxsize=None)(lambda path, map_location: load_network(path, map_location))

    def load_network_once(path, map_location="cpu"):
        if Path(path) == smoke_checkpoint:  # the good checkpoint: read once, its network reused
            return cached(str(path), str(map_location))
        return load_network(path, map_location)

    for user in (htmnet.infer.completer, htmnet.train.module):  # the loader's callers: predict.py's and eval.py's
        monkeypatch.setattr(user, "load_network", load_network_once)
    probed_modes = probe_the_run_mode_once_per_script(monkeypatch)
    monkeypatch.setenv("PYTHONWARNINGS", "ignore")
    failures = []
    for number, case in enumerate(cases):
        out_dir = tmp_path / f"out{number}"
        overrides = case.overrides + ((f"out_dir={out_dir}",) if case.script == "predict.py" else ())
        status, stderr = _run_script(monkeypatch, capsys, Case(case.script, overrides, case.names))
        lines = stderr.strip().splitlines()
        problems = [text for ok, text in (
            (status == 2, f"exit status {status}"),
            ("Traceback" not in stderr, "a traceback"),
            (len(lines) == 1 and lines[0].startswith("error: "), f"{len(lines)} lines on stderr"),
            (bool(lines) and names_it(lines[-1], case.names), f"the line does not name {case.names}"),
            (not _written(run_dir, out_dir), f"wrote {_written(run_dir, out_dir)[:3]}"),
        ) if not ok]
        if problems:
            failures.append(
                f"{case.script} {' '.join(case.overrides)}\n    {', '.join(problems)}: {stderr.strip()[-600:]}"
            )
        shutil.rmtree(run_dir, ignore_errors=True)
    assert not failures, f"{len(failures)} of {len(cases)} malformed inputs broke the contract:\n" + "\n".join(failures)
    assert probed_modes == {"predict": None, "eval": None, "train": None}  # so every skipped probe would have said None


@pytest.mark.parametrize("script,overrides,names", [
    ("predict.py", ("rgb=RGB", "depth=DEPTH"), "missing.png"),
    ("eval.py", ("debug=smoke", "data=no_such_option"), "data/no_such_option"),
    ("train.py", ("debug=smoke", "data.batch_size=0"), "data.batch_size"),
])
@pytest.mark.slow
def test_cli_contract_in_real_processes(script, overrides, names, smoke_checkpoint, tmp_path):
    overrides = [
        o.replace("RGB", str(tmp_path / "missing.png")).replace("DEPTH", str(tmp_path / "d.npy")) for o in overrides
    ]
    if script == "predict.py":
        overrides += [f"ckpt_path={smoke_checkpoint}", f"out_dir={tmp_path / 'out'}"]
    else:
        overrides.append(f"hydra.run.dir={tmp_path / 'run'}")
    result = subprocess.run([sys.executable, str(REPO_ROOT / script), *overrides], cwd=REPO_ROOT, capture_output=True,
                            text=True, env=subprocess_env(PYTHONWARNINGS="ignore"), timeout=300)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and names in lines[0], result.stderr
    assert not (tmp_path / "out").exists() and not _written(tmp_path / "run", tmp_path / "out")


def test_export_and_bench_refuse_damaged_checkpoints(smoke_checkpoint, tmp_path, monkeypatch, capsys):
    truncated = tmp_path / "truncated.ckpt"
    truncated.write_bytes(smoke_checkpoint.read_bytes()[:4096])
    foreign = tmp_path / "foreign.ckpt"
    torch.save({"weights": torch.zeros(2)}, foreign)
    for script in ("export.py", "bench.py"):
        for path, problem in ((truncated, "cannot read checkpoint"), (foreign, "is not an htmnet checkpoint")):
            status, stderr = _run_script(monkeypatch, capsys, Case(
                script, (f"ckpt_path={path}", f"hydra.run.dir={tmp_path / 'run'}"), str(path)))
            assert status == 2 and stderr.strip().splitlines() == [stderr.strip()], stderr
            assert stderr.startswith(f"error: {path}") and problem in stderr and "Traceback" not in stderr
    assert not list(tmp_path.glob("*.onnx")) and not _written(tmp_path / "run", tmp_path / "no-out-dir")
