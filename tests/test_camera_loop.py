"""The camera loop: capture, network and writing at once (htmnet.infer.stages), the outputs a
stream writes, and the ONNX Runtime backend.

The stream runs on a genuine RealSense recording written by ``tests/helpers/recordings.py``; the
concurrent run is checked against the one-after-the-other run (``queue_size=0``) file by file.
"""
from __future__ import annotations

import csv
import itertools
import logging
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from htmnet.core.errors import UserInputError
from htmnet.core.visualize import trust_to_u8
from htmnet.infer.completer import DepthCompleter
from htmnet.infer.frame_files import FRAME_OUTPUTS, depth_to_png_mm, predict_files
from htmnet.infer.realsense_recording import RealSenseRecording
from htmnet.infer.stages import WriteBehind, read_ahead
from htmnet.infer.stream import DEFAULT_STREAM_OUTPUTS, predict_stream, stream_outputs
from tests.helpers import REPO_ROOT, subprocess_env
from tests.helpers.recordings import RecordingSpec, write_recording
from tests.test_predict import completer  # noqa: F401 (a shared fixture)

SPEC = RecordingSpec(frames=6)


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    return write_recording(tmp_path_factory.mktemp("loop") / "d435.db3", SPEC)


def _files(folder: Path) -> dict[str, bytes]:
    return {path.name: path.read_bytes() for path in sorted(folder.iterdir())}


def _settled(count, quiet_s: float = 0.3, limit_s: float = 10.0) -> int:
    """``count()`` once it has not changed for ``quiet_s`` seconds."""
    value, since, start = count(), time.monotonic(), time.monotonic()
    while time.monotonic() - since < quiet_s and time.monotonic() - start < limit_s:
        time.sleep(0.02)
        if (now := count()) != value:
            value, since = now, time.monotonic()
    return value


# ----------------------------------------------------------------------------- the stages
@pytest.mark.parametrize("capacity", [0, 1, 3])
def test_read_ahead_keeps_order_and_raises_the_error_after_the_items_before_it(capacity):
    def items():
        yield from range(5)
        raise OSError("camera gone")

    seen = []
    with pytest.raises(OSError, match="camera gone"):
        for item in read_ahead(items(), capacity):
            seen.append(item)
    assert seen == [0, 1, 2, 3, 4]


def test_read_ahead_stops_and_closes_its_source_when_the_caller_stops():
    closed = threading.Event()

    def endless():
        try:
            yield from itertools.count()
        finally:
            closed.set()

    before = threading.active_count()
    frames = read_ahead(endless(), 2)
    assert [next(frames) for _ in range(3)] == [0, 1, 2]
    frames.close()
    assert closed.is_set() and threading.active_count() == before  # closed in its thread, which has ended


def test_back_pressure_bounds_the_items_in_flight():
    """A writer that does not write stops capture after 2 x capacity + 3 items: one in each stage's
    hands (capture, network, writing) and ``capacity`` in each of the two queues."""
    capacity, pulled, written = 2, [], []
    release = threading.Event()

    def source():
        for n in itertools.count():
            pulled.append(n)
            yield n

    def write(n):
        release.wait()
        written.append(n)

    behind = WriteBehind(write, capacity)

    def network():  # the caller's stage, in a thread here so that the test can watch it wait
        frames = read_ahead(source(), capacity)
        for n in frames:
            behind.submit(n)
            if n == 20:
                break
        frames.close()

    consumer = threading.Thread(target=network)
    consumer.start()
    assert _settled(lambda: len(pulled)) == 2 * capacity + 3
    assert written == []
    release.set()
    consumer.join(10)
    behind.close()
    assert written == list(range(21))


def test_write_behind_raises_the_writers_error_and_never_blocks_after_it():
    written = []

    def write(n):
        if n == 1:
            raise OSError("disk full")
        written.append(n)

    behind = WriteBehind(write, 1)
    with pytest.raises(OSError, match="disk full"):
        for n in range(50):  # more than the queue holds: the thread keeps taking them
            behind.submit(n)
        behind.close()
    behind.close()  # raised once; the thread has ended
    assert written == [0]


# ----------------------------------------------------------------------------- the stream
ALL_STREAM_OUTPUTS = [*FRAME_OUTPUTS, "video"]


def _stream(smoke_checkpoint, recording, out_dir, **settings) -> dict:
    return predict_stream(str(smoke_checkpoint), str(out_dir), recording=str(recording), **settings)


@pytest.mark.slow
def test_concurrent_stream_writes_the_same_files_as_the_sequential_one(smoke_checkpoint, recording, tmp_path):
    runs = {size: _stream(smoke_checkpoint, recording, tmp_path / str(size), outputs=ALL_STREAM_OUTPUTS,
                          queue_size=size, intrinsics=None) for size in (0, 2)}
    assert runs[0]["frames"] == runs[2]["frames"] == SPEC.frames
    sequential, concurrent = _files(tmp_path / "0"), _files(tmp_path / "2")
    assert sorted(sequential) == sorted(concurrent)
    stems = [f"{n:06d}" for n in range(SPEC.frames)]
    assert sorted(sequential) == sorted(
        ["completed.mp4", "frames.csv"]
        + [
            f"{stem}{suffix}"
            for stem in stems
            for suffix in ("_depth.png", "_depth.npy", "_trust.npy", "_trust.png", "_panel.png", ".ply")
        ]
    )
    for name in sequential:
        if name != "completed.mp4":  # the rest byte for byte: same frames, same order
            assert sequential[name] == concurrent[name], name
    rows = list(csv.DictReader((tmp_path / "2" / "frames.csv").open()))
    assert [(r["stem"], r["frame_number"]) for r in rows] == [(stem, str(n)) for n, stem in enumerate(stems)]
    videos = [cv2.VideoCapture(str(tmp_path / str(size) / "completed.mp4")) for size in (0, 2)]
    assert [v.get(cv2.CAP_PROP_FRAME_COUNT) for v in videos] == [SPEC.frames] * 2


def test_stream_default_outputs_are_depth_and_trust_of_the_completer(smoke_checkpoint, recording, completer, tmp_path):
    assert completer.has_trust  # the smoke job's network is the default job's SensorMergeNet
    _stream(smoke_checkpoint, recording, tmp_path / "out", max_frames=2)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "000000_depth.png",
        "000000_trust.png",
        "000001_depth.png",
        "000001_trust.png",
        "frames.csv",
    ]
    with RealSenseRecording(recording) as source:
        frames = list(itertools.islice(source, 2))
    for index, frame in enumerate(frames):
        done = completer.complete_frame(frame)
        assert done.trust.shape == frame.depth.shape and 0 <= done.trust.min() and done.trust.max() <= 1
        stored = cv2.imread(str(tmp_path / "out" / f"{index:06d}_trust.png"), cv2.IMREAD_UNCHANGED)
        assert stored.dtype == np.uint8
        np.testing.assert_array_equal(stored, trust_to_u8(done.trust))
        depth_mm = cv2.imread(str(tmp_path / "out" / f"{index:06d}_depth.png"), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(depth_mm, np.round(done.completed * 1000).astype(np.uint16))


TORCH_IMPORT_PROBE = """
import builtins, os, runpy
seen = []
real_import = builtins.__import__
def noting_import(name, *args, **kwargs):
    if not seen and name.split(".")[0] == "torch":
        seen.append(os.environ.get("OMP_WAIT_POLICY"))
    return real_import(name, *args, **kwargs)
builtins.__import__ = noting_import
runpy.run_path("predict.py")
print(seen[0], os.environ.get("OMP_WAIT_POLICY"))
"""


@pytest.mark.slow
def test_predict_lets_idle_openmp_threads_sleep_before_torch_loads():
    # catches the setting dropped, or placed after an import that loads torch (too late: OpenMP
    # reads it once, when torch loads it)
    env = {key: value for key, value in subprocess_env().items() if key != "OMP_WAIT_POLICY"}
    probe = subprocess.run([sys.executable, "-c", TORCH_IMPORT_PROBE], cwd=REPO_ROOT, env=env, capture_output=True,
                           text=True, timeout=300)
    assert probe.returncode == 0, probe.stderr
    assert probe.stdout.split() == ["PASSIVE", "PASSIVE"]


def test_trust_to_png_by_hand():
    np.testing.assert_array_equal(
        trust_to_u8(np.array([[0.0, 0.5, 1.0, 1.2, -0.1, 0.002]])), [[0, 128, 255, 255, 0, 1]]
    )


def test_depth_to_png_millimetres_by_hand():
    # rounded to the millimetre, clipped to uint16 at both ends (a negative or 70 m value must not wrap)
    depth = np.array([[0.0, 0.0004, 0.0006, 1.234, -1.0, 70.0]], np.float32)
    millimetres = depth_to_png_mm(depth)
    assert millimetres.dtype == np.uint16
    np.testing.assert_array_equal(millimetres, [[0, 0, 1, 1234, 0, 65535]])


def test_stream_output_choice():
    assert stream_outputs(None, has_trust=True) == DEFAULT_STREAM_OUTPUTS == ("depth", "trust")
    assert stream_outputs(None, has_trust=False) == ("depth",)
    assert stream_outputs(["video", "npy", "video"], has_trust=False) == ("video", "npy")
    with pytest.raises(UserInputError, match=r"outputs: trust needs a network with a trust"):
        stream_outputs(["depth", "trust"], has_trust=False)
    with pytest.raises(
        UserInputError, match=r"outputs: 'mesh' is not an output here; choose from \[depth,npy,trust,panel,ply,video\]"
    ):
        stream_outputs(["depth", "mesh"], has_trust=True)
    with pytest.raises(UserInputError, match="must be a list"):
        stream_outputs("depth", has_trust=True)


def test_predict_files_writes_only_the_chosen_outputs(smoke_checkpoint, frame80, tmp_path):
    predict_files(
        str(smoke_checkpoint),
        str(frame80["rgb"]),
        str(frame80["depth"]),
        str(tmp_path / "out"),
        intrinsics=str(frame80["intrinsics"]),
        outputs=["ply", "depth"],
    )
    stem = frame80["rgb"].stem
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [f"{stem}.ply", f"{stem}_depth.png"]
    with pytest.raises(
        UserInputError, match=r"'video' is not an output here; choose from \[depth,npy,trust,panel,ply\]"
    ):
        predict_files(
            str(smoke_checkpoint), str(frame80["rgb"]), str(frame80["depth"]), str(tmp_path / "no"), outputs=["video"]
        )
    assert not (tmp_path / "no").exists()


def test_stream_settings_refused_in_one_line(smoke_checkpoint, recording, tmp_path):
    with pytest.raises(UserInputError, match=r"queue_size must be a number of frames >= 0"):
        _stream(smoke_checkpoint, recording, tmp_path / "out", queue_size=-1)
    with pytest.raises(UserInputError, match=r"backend must be one of torch, onnxruntime, got 'tensorrt'"):
        _stream(smoke_checkpoint, recording, tmp_path / "out", backend="tensorrt")
    assert not (tmp_path / "out").exists()


def test_ctrl_c_in_the_network_stage_ends_with_whole_files_and_the_summary(
    smoke_checkpoint, recording, tmp_path, monkeypatch, caplog
):
    real_complete = DepthCompleter.complete_frame
    calls = []

    def interrupted_at_the_third(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 4:  # the warm-up's frame is not a complete_frame call: this is the stream's third
            raise KeyboardInterrupt
        return real_complete(self, *args, **kwargs)

    monkeypatch.setattr(DepthCompleter, "complete_frame", interrupted_at_the_third)
    logger = logging.getLogger("htmnet")
    logger.addHandler(caplog.handler)
    try:
        with caplog.at_level(logging.INFO, logger="htmnet"):
            result = _stream(smoke_checkpoint, recording, tmp_path / "out", outputs=["depth", "video"], queue_size=2)
    finally:
        logger.removeHandler(caplog.handler)
    out = tmp_path / "out"
    assert result["frames"] == 3
    assert sorted(p.name for p in out.iterdir()) == [
        "000000_depth.png",
        "000001_depth.png",
        "000002_depth.png",
        "completed.mp4",
        "frames.csv",
    ]  # no temporaries
    assert len(list(csv.DictReader((out / "frames.csv").open()))) == 3
    assert cv2.VideoCapture(str(out / "completed.mp4")).get(cv2.CAP_PROP_FRAME_COUNT) == 3
    messages = [record.getMessage() for record in caplog.records]
    assert "stopped with Ctrl-C" in messages
    assert any(m.startswith(f"completed 3 frame(s) of recording {recording}") for m in messages)


# ----------------------------------------------------------------------------- ONNX Runtime
@pytest.mark.slow
def test_onnxruntime_backend_matches_pytorch(small_smoke_checkpoint, recording, caplog):
    """The backend's graph (completion and trust) of the small smoke network (tests.helpers.SMALL_SMOKE_NETWORK:
    every kind of layer, half the export time) against the same checkpoint in PyTorch."""
    from htmnet.infer.onnx_runtime import OnnxRuntimeTrustNet

    completer = DepthCompleter.from_checkpoint(small_smoke_checkpoint)
    ort = DepthCompleter.from_checkpoint(small_smoke_checkpoint, backend="onnxruntime")
    assert isinstance(ort.net, OnnxRuntimeTrustNet) and ort.has_trust
    with RealSenseRecording(recording) as source:
        frames = list(itertools.islice(source, 2))
    with caplog.at_level(logging.INFO, logger="htmnet"):
        done = [(ort.complete_frame(frame), completer.complete_frame(frame)) for frame in frames]
    assert len(ort.net._sessions) == 1  # one graph for the stream's working size, checked once
    assert any("max |PyTorch - onnxruntime|" in record.getMessage() for record in caplog.records)
    for by_ort, by_torch in done:
        assert np.abs(by_ort.completed - by_torch.completed).max() < 1e-3
        assert np.abs(by_ort.trust - by_torch.trust).max() < 1e-3
    assert np.abs(done[0][0].completed - done[1][0].completed).max() > 0.05  # each frame its own depth (0.125 m apart)
