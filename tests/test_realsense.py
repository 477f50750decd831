"""RealSense in the loop: recordings played back through pyrealsense2, predict.py on a stream.

No camera is needed: ``tests/helpers/recordings.py`` records genuine ``.db3`` files from a
``pyrealsense2.software_device`` (depth units 0.001 m like a D435 and 0.00025 m like an L515,
a depth camera of another resolution than the colour camera), and every test plays them back
through the code a user runs. The bad inputs end with status 2 and one line, as in
test_predict.py.
"""
from __future__ import annotations

import csv
import logging
import re
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from htmnet.core.camera import camera_matrix
from htmnet.core.errors import UserInputError
from htmnet.core.pointcloud import depth_to_points
from htmnet.core.visualize import FILLED_COLOR, change_map
from htmnet.infer.completer import keep_valid_readings
from htmnet.infer.domain import DomainWatch, TrainingDomain
from htmnet.infer.frame_pairing import NearestTimestampPairing
from htmnet.infer.frames import CameraFrame, select_frames
from htmnet.infer.realsense import CameraStoppedError, RealSenseCamera
from htmnet.infer.realsense_recording import RealSenseRecording
from htmnet.infer.video import PanelVideo
from htmnet.pretrained import DIR_VARIABLE
from tests.helpers.recordings import RecordingSpec, write_recording
from tests.test_predict import _read_ply, _run_predict, completer  # noqa: F401 (completer: a shared fixture)

UNITS = {"d435": 0.001, "l515": 0.00025}
HOLE_ROWS, HOLE_COLS = 14, 19
"""The depth hole (top-left 12x16 of the 48x64 depth image) on the 60x80 colour grid: colour =
1.25 x depth pixel coordinates, and rs.align fills each depth pixel's footprint
[(u - 0.5) * 1.25, (u + 0.5) * 1.25); the first valid depth column 16 starts at 19.375 and
row 12 at 14.375, so colour columns 0..18 and rows 0..13 stay empty."""


@pytest.fixture
def htmnet_log(caplog) -> pytest.LogCaptureFixture:
    """caplog on the ``htmnet`` logger itself: Hydra's job logging replaces the root logger's handlers."""
    logger = logging.getLogger("htmnet")
    logger.addHandler(caplog.handler)
    with caplog.at_level(logging.INFO, logger="htmnet"):
        yield caplog
    logger.removeHandler(caplog.handler)


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> dict[str, tuple[Path, RecordingSpec]]:
    folder = tmp_path_factory.mktemp("recordings")
    specs = {name: RecordingSpec(depth_units=units) for name, units in UNITS.items()}
    specs["depth_first"] = RecordingSpec(depth_first=True)
    specs["uncompressed"] = RecordingSpec(compressed=False)
    specs["depth_only"] = RecordingSpec(streams=("depth",), frames=2)
    specs["color_only"] = RecordingSpec(streams=("color",), frames=2)
    return {name: (write_recording(folder / f"{name}.db3", spec), spec) for name, spec in specs.items()}


# ----------------------------------------------------------------------------- playback
@pytest.mark.parametrize("name", [*UNITS, "depth_first", "uncompressed"])
def test_recording_plays_back_metres_aligned_to_colour(recordings, name):
    """Every frame, its depth from the depth frame of its own time; "depth_first" stores all four
    depth frames before the first colour frame (librealsense's pipeline paired each colour frame
    with depth frame 3 then)."""
    path, spec = recordings[name]
    with RealSenseRecording(path) as source:
        frames = list(source)
        assert source.depth_units == pytest.approx(spec.depth_units) and source.fps == 30
    assert [f.number for f in frames] == [0, 1, 2, 3]  # every frame, in order
    assert [f.timestamp_ms for f in frames] == pytest.approx([0.0, 1000 / 30, 2000 / 30, 100.0])
    for n, frame in enumerate(frames):
        assert frame.depth.shape == (60, 80) and frame.depth.dtype == np.float32  # the colour grid, not 48x64
        np.testing.assert_array_equal(frame.rgb, spec.rgb(n))
        np.testing.assert_allclose(frame.intrinsics, camera_matrix(70, 70, 40, 30))  # the colour stream's
        hole = np.zeros((60, 80), bool)
        hole[:HOLE_ROWS, :HOLE_COLS] = True
        assert (frame.depth[hole] == 0).all()
        np.testing.assert_allclose(frame.depth[~hole], spec.plane_m(n), rtol=1e-6)  # steps x units, in metres


def test_an_uncompressed_recording_is_larger_and_plays_back_the_same_frames(recordings):
    # catches RecordingSpec.compressed not reaching librealsense's recorder (the same file size)
    (compressed, _), (uncompressed, _) = recordings["d435"], recordings["uncompressed"]
    assert uncompressed.stat().st_size > 1.2 * compressed.stat().st_size
    with RealSenseRecording(compressed) as source:
        expected = list(source)
    with RealSenseRecording(uncompressed) as source:
        frames = list(source)
    assert len(frames) == len(expected) == 4
    for frame, reference in zip(frames, expected):
        assert frame.depth.tobytes() == reference.depth.tobytes() and frame.rgb.tobytes() == reference.rgb.tobytes()


def test_nearest_timestamp_pairing_by_hand():
    pairing = NearestTimestampPairing(tolerance_ms=1000 / 60)
    for t in (0.0, 33.3, 66.7):  # colour first: nothing is certain until depth arrives
        pairing.add_color(t + 2.0, f"c{t:g}")
    assert list(pairing.pairs()) == []
    pairing.add_depth(0.0, "d0")
    assert list(pairing.pairs()) == []  # colour 2.0 may still get a depth frame nearer than 0.0
    same_time = NearestTimestampPairing(tolerance_ms=1.0)
    same_time.add_depth(5.0, "d5")
    same_time.add_color(5.0, "c5")
    assert list(same_time.pairs()) == [("d5", "c5")]  # no later depth frame can be nearer
    pairing.add_depth(33.3, "d33")
    assert list(pairing.pairs()) == [("d0", "c0")]  # |2 - 0| < |2 - 33.3|; colour 35.3 waits for depth 66.7
    pairing.add_depth(100.0, "d100")  # depth 66.7 was lost: colour 68.7 is 31.3 ms from its nearest, too far
    assert list(pairing.pairs()) == [("d33", "c33.3")] and pairing.skipped_color == 1
    pairing.add_color(99.0, "c99")  # before depth 100: no later depth frame can be nearer
    pairing.add_color(140.0, "c140")  # 40 ms after the last depth frame
    assert list(pairing.pairs()) == [("d100", "c99")]  # colour 140 waits: depth 133.3 may still come
    assert list(pairing.pairs(ended=True)) == [] and pairing.skipped_color == 2
    with pytest.raises(UserInputError, match="tolerance_ms must be > 0 milliseconds, got 0"):
        NearestTimestampPairing(0)


@pytest.mark.parametrize(
    "name, message",
    [("depth_only", "no colour stream (it holds: depth)"), ("color_only", "no depth stream (it holds: color)")],
)
def test_recording_without_a_stream_is_refused(recordings, name, message):
    with pytest.raises(UserInputError, match=re.escape(message)):
        RealSenseRecording(recordings[name][0]).open()


def test_camera_that_stops_sending_is_one_error():
    class SilentPipeline:
        def try_wait_for_frames(self, timeout_ms):
            return False, None

    camera = RealSenseCamera(timeout_s=0.2)
    camera._pipeline = SilentPipeline()
    with pytest.raises(CameraStoppedError, match="sent no frame for 0.2 s: unplugged"):
        next(iter(camera))


class _Watched:
    """A recording's sensor or playback device, noting at each call of ``calls`` how many
    librealsense frames the recording still held."""

    def __init__(self, inner, source: RealSenseRecording, held: list, calls: tuple[str, ...]) -> None:
        self._inner, self._source, self._held, self._calls = inner, source, held, calls

    def __getattr__(self, name: str):
        call = getattr(self._inner, name)
        if name not in self._calls:
            return call

        def noted(*args):
            self._held.append((name, self._source._queue.qsize(), self._source._pair_color is not None))
            return call(*args)

        return noted


def test_recording_gives_back_every_frame_before_its_sensors_stop(recordings):
    """A source closed mid-recording (the consumer took one frame: the sensors' callbacks have
    queued the next ones, and the last pair's colour frame is held) gives all of them back to
    librealsense before the first sensor stops, and no callback queues another while they stop;
    the playback thread is waited for (``pause``) after the sensors stopped and closed, before the
    device is dropped (dropping it while that thread ran aborted the process)."""
    path, _ = recordings["d435"]
    held: list = []
    with RealSenseRecording(path) as source:
        frames = iter(source)
        assert next(frames).number == 0
        deadline = time.monotonic() + 5
        while source._queue.qsize() == 0 and time.monotonic() < deadline:  # the callbacks run ahead
            time.sleep(0.01)
        assert source._queue.qsize() > 0 and source._pair_color is not None  # something to give back
        source._sensors = [_Watched(sensor, source, held, ("stop", "close")) for sensor in source._sensors]
        source._playback = _Watched(source._playback, source, held, ("pause",))
        frames.close()
    assert [call for call, _, _ in held] == ["stop", "stop", "close", "close", "pause"]
    assert all(queued == 0 and not pair_held for _, queued, pair_held in held), held
    assert source._queue.qsize() == 0 and source._pair_color is None and source._composed is None
    with RealSenseRecording(path) as again:  # the file plays again from its start
        assert [f.number for f in again] == [0, 1, 2, 3]


def test_python_api_streams_completed_frames_with_keep_valid(recordings, completer):
    path, spec = recordings["l515"]
    mask = np.zeros((60, 80), bool)
    mask[20:40, 30:50] = True
    with RealSenseRecording(path) as source:
        done = list(completer.stream(select_frames(source, max_frames=2), mask=mask, keep_valid=True))
    assert [f.number for f in done] == [0, 1]
    for frame in done:
        network = completer.complete(frame.rgb, frame.raw, mask)
        keep = (frame.raw > 0) & ~mask
        np.testing.assert_array_equal(frame.completed[keep], frame.raw[keep])  # the sensor's readings
        np.testing.assert_allclose(frame.completed[~keep], network[~keep], atol=1e-6)  # the network's
    np.testing.assert_array_equal(keep_valid_readings(np.array([0.0, 2.0, 3.0]), np.array([1.0, 1.0, 1.0]),
                                                      np.array([False, False, True])), [1.0, 2.0, 1.0])


# ----------------------------------------------------------------------------- frame selection
def _frames(count: int, step_ms: float = 100.0) -> list[CameraFrame]:
    return [CameraFrame(np.zeros((2, 2, 3), np.uint8), np.ones((2, 2), np.float32), np.eye(3), n * step_ms, n)
            for n in range(count)]


@pytest.mark.parametrize(
    "settings, numbers",
    [
        ({}, list(range(10))),
        ({"skip_frames": 3}, [3, 4, 5, 6, 7, 8, 9]),
        ({"skip_frames": 3, "every": 3}, [3, 6, 9]),
        ({"skip_frames": 1, "every": 2, "max_frames": 2}, [1, 3]),
        ({"skip_frames": 2, "duration_s": 0.3}, [2, 3, 4, 5]),  # 200..500 ms: 0.3 s after the first kept frame
    ],
)
def test_select_frames(settings, numbers):
    assert [f.number for f in select_frames(_frames(10), **settings)] == numbers


def test_select_frames_stops_before_capturing_past_max_frames():
    pulled = []

    def stream():
        for frame in _frames(10):
            pulled.append(frame.number)
            yield frame

    assert len(list(select_frames(stream(), max_frames=3))) == 3 and pulled == [0, 1, 2]


# ----------------------------------------------------------------------------- predict.py on a recording
def test_predict_recording_writes_frames_video_and_clouds(recordings, smoke_checkpoint, completer, tmp_path,
                                                          monkeypatch, capsys):
    path, spec = recordings["l515"]
    out_dir = tmp_path / "out"
    status, _ = _run_predict(monkeypatch, capsys, f"ckpt_path={smoke_checkpoint}", f"recording={path}",
                             "skip_frames=1", "outputs=[depth,npy,panel,ply,video]", f"out_dir={out_dir}")
    assert status == 0
    rows = list(csv.DictReader((out_dir / "frames.csv").open()))
    assert [(r["stem"], r["frame_number"]) for r in rows] == [("000000", "1"), ("000001", "2"), ("000002", "3")]
    k = camera_matrix(70, 70, 40, 30)
    for index, n in enumerate((1, 2, 3)):
        stem = f"{index:06d}"
        pred = np.load(out_dir / f"{stem}_depth.npy")
        expected_raw = np.full((60, 80), spec.plane_m(n), np.float32)  # z16 steps x 0.00025 m, aligned to colour
        expected_raw[:HOLE_ROWS, :HOLE_COLS] = 0
        np.testing.assert_allclose(pred, completer.complete(spec.rgb(n), expected_raw), atol=1e-5)
        _, vertices = _read_ply(out_dir / f"{stem}.ply")
        points, colors = depth_to_points(pred, k, spec.rgb(n))  # the colour stream's intrinsics
        np.testing.assert_allclose(np.stack([vertices[c] for c in "xyz"], 1), points, rtol=1e-6)
        panel = cv2.imread(str(out_dir / f"{stem}_panel.png"))
        assert panel.shape == (60, 5 * 80, 3)  # rgb | raw | completed | change | trust
    video = cv2.VideoCapture(str(out_dir / "completed.mp4"))
    frames = []
    while (read := video.read())[0]:
        frames.append(read[1])
    assert len(frames) == 3 and frames[0].shape == (60, 400, 3)
    assert video.get(cv2.CAP_PROP_FPS) == pytest.approx(30)
    panels = [cv2.imread(str(out_dir / f"{index:06d}_panel.png")).astype(int) for index in range(3)]
    distances = np.array([[np.abs(frame.astype(int) - panel).mean() for panel in panels] for frame in frames])
    assert (distances.argmin(axis=1) == [0, 1, 2]).all()  # each video frame is its own frame's panel,
    assert distances.diagonal().max() < 32  # through a lossy codec (mean |error| 15-17 of 255 at this size)
    assert sorted(p.name for p in out_dir.iterdir() if p.name.startswith(".")) == []  # no partial files left


def test_predict_recording_summary_line(recordings, smoke_checkpoint, tmp_path, monkeypatch, capsys, htmnet_log):
    path, _ = recordings["d435"]
    status, _ = _run_predict(monkeypatch, capsys, f"ckpt_path={smoke_checkpoint}", f"recording={path}",
                             "every=2", "outputs=[depth]", f"out_dir={tmp_path / 'out'}")
    assert status == 0
    summary = [r.getMessage() for r in htmnet_log.records if r.getMessage().startswith("completed")]
    assert len(summary) == 1
    assert f"completed 2 frame(s) of recording {path} in " in summary[0]
    for part in ("frames/s end to end", "capture ", "network ", "writing "):
        assert part in summary[0]
    assert not (tmp_path / "out" / "completed.mp4").exists()
    assert [r["frame_number"] for r in csv.DictReader((tmp_path / "out" / "frames.csv").open())] == ["0", "2"]


def test_predict_camera_unplugged_mid_run_keeps_what_was_written(recordings, smoke_checkpoint, tmp_path,
                                                                 monkeypatch, capsys):
    path, _ = recordings["d435"]
    real_next = RealSenseRecording._next_frame
    calls = []

    def unplugged_after_two(self):  # two frames = two depth and two colour frames
        calls.append(1)
        if len(calls) > 4:
            raise CameraStoppedError(f"{self.description} sent no frame for 5 s: unplugged, or its USB link failed")
        return real_next(self)

    monkeypatch.setattr(RealSenseRecording, "_next_frame", unplugged_after_two)
    out_dir = tmp_path / "out"
    status, stderr = _run_predict(monkeypatch, capsys, f"ckpt_path={smoke_checkpoint}", f"recording={path}",
                                  "outputs=[npy,video]", f"out_dir={out_dir}")
    assert status == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "unplugged" in lines[0], stderr
    assert lines[0].endswith(f"the 2 frame(s) completed before it are in {out_dir}")
    assert len(list(out_dir.glob("*_depth.npy"))) == 2
    assert len(list(csv.DictReader((out_dir / "frames.csv").open()))) == 2
    video = cv2.VideoCapture(str(out_dir / "completed.mp4"))
    assert video.get(cv2.CAP_PROP_FRAME_COUNT) == 2  # finished, readable


class _NoLibusb:
    """An import hook that fails like pyrealsense2 on a machine without libusb."""

    def find_spec(self, name, path=None, target=None):
        if name.startswith("pyrealsense2"):
            raise ImportError("libusb-1.0.so.0: cannot open shared object file: No such file or directory")
        return None


def _stream_bad_inputs(tmp: Path, recordings) -> dict[str, tuple[dict[str, str], str]]:
    garbage = tmp / "not_realsense.db3"
    garbage.write_bytes(b"SQLite format 3\x00" + bytes(200))
    small_mask = tmp / "mask.png"
    cv2.imwrite(str(small_mask), np.ones((30, 40), np.uint8) * 255)
    d435 = str(recordings["d435"][0])
    return {
        "not-realsense": ({"recording": str(garbage)}, f"recording={garbage}: not a RealSense recording"),
        "missing": ({"recording": str(tmp / "missing.db3")}, f"recording={tmp / 'missing.db3'}: file not found"),
        "no-color": ({"recording": str(recordings["depth_only"][0])}, "no colour stream (it holds: depth)"),
        "no-depth": ({"recording": str(recordings["color_only"][0])}, "no depth stream (it holds: color)"),
        "both": ({"recording": d435, "camera": "realsense"}, "give camera=realsense or recording=FILE, not both"),
        "depth-scale": ({"recording": d435, "depth_scale": "4000"}, "depth units come from the device"),
        "intrinsics": ({"recording": d435, "intrinsics": "[1,1,1,1]"}, "the colour stream's intrinsics are used"),
        "every": ({"recording": d435, "every": "0"}, "every must be >= 1"),
        "mask-size": (
            {"recording": d435, "mask": str(small_mask)},
            "the mask is 40x30 but the colour frames are 80x60",
        ),
        "no-ckpt": ({"recording": d435, "ckpt_path": "null"}, "ckpt_path= is required"),
        "camera-size": ({"camera": "realsense", "camera.color_size": "[480]"}, "camera.color_size must be [H, W]"),
    }


STREAM_BAD_INPUTS = ["not-realsense", "missing", "no-color", "no-depth", "both", "depth-scale", "intrinsics", "every",
                     "mask-size", "no-ckpt", "camera-size"]


@pytest.fixture(scope="module")
def stream_bad_inputs(tmp_path_factory, recordings):
    return _stream_bad_inputs(tmp_path_factory.mktemp("stream-bad-inputs"), recordings)


def _assert_one_line_exit_2(status: int, stderr: str, expected: str, out_dir: Path) -> None:
    assert status == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and expected in lines[0], stderr
    assert not out_dir.exists()


@pytest.mark.parametrize("case", STREAM_BAD_INPUTS)
@pytest.mark.slow
def test_predict_stream_bad_input_one_line_exit_2(case, stream_bad_inputs, smoke_checkpoint, tmp_path, monkeypatch,
                                                  capsys):
    changes, expected = stream_bad_inputs[case]
    settings = {"ckpt_path": str(smoke_checkpoint), **changes}
    out_dir = tmp_path / "out"
    monkeypatch.setenv(DIR_VARIABLE, str(tmp_path))  # an install without shipped weights: ckpt_path=null is an error
    status, stderr = _run_predict(monkeypatch, capsys, *(f"{k}={v}" for k, v in settings.items()), f"out_dir={out_dir}")
    _assert_one_line_exit_2(status, stderr, expected, out_dir)


def test_predict_no_camera_connected(smoke_checkpoint, tmp_path, monkeypatch, capsys):
    import pyrealsense2 as rs

    if len(rs.context().query_devices()):
        pytest.skip("a RealSense camera is connected to this machine")
    out_dir = tmp_path / "out"
    status, stderr = _run_predict(monkeypatch, capsys, f"ckpt_path={smoke_checkpoint}", "camera=realsense",
                                  f"out_dir={out_dir}")
    _assert_one_line_exit_2(status, stderr, "no RealSense camera connected: plug a D400-series or L515", out_dir)


@pytest.mark.parametrize(
    "blocker, expected",
    [("missing-extra", 'need pyrealsense2, the camera extra: pip install -e ".[camera]"'),
     ("missing-libusb", "install the Debian package libusb-1.0-0: apt-get install -y libusb-1.0-0")],
)
def test_predict_without_pyrealsense2_or_libusb(blocker, expected, recordings, smoke_checkpoint, tmp_path,
                                                monkeypatch, capsys):
    for name in [m for m in sys.modules if m.startswith("pyrealsense2")]:
        monkeypatch.delitem(sys.modules, name)
    if blocker == "missing-extra":
        monkeypatch.setitem(sys.modules, "pyrealsense2", None)
    else:
        monkeypatch.setattr(sys, "meta_path", [_NoLibusb(), *sys.meta_path])
    out_dir = tmp_path / "out"
    status, stderr = _run_predict(monkeypatch, capsys, f"ckpt_path={smoke_checkpoint}",
                                  f"recording={recordings['d435'][0]}", f"out_dir={out_dir}")
    _assert_one_line_exit_2(status, stderr, expected, out_dir)


def test_stream_settings_without_a_stream_are_refused(smoke_checkpoint, frame80, tmp_path, monkeypatch, capsys):
    out_dir = tmp_path / "out"
    status, stderr = _run_predict(monkeypatch, capsys, f"ckpt_path={smoke_checkpoint}", f"rgb={frame80['rgb']}",
                                  f"depth={frame80['depth']}", "max_frames=3", f"out_dir={out_dir}")
    _assert_one_line_exit_2(status, stderr, "max_frames= applies to a RealSense stream: add camera=realsense", out_dir)


# ----------------------------------------------------------------------------- warnings, pictures, video
def test_training_domain_differences_by_hand():
    domain = TrainingDomain(image_size=(64, 80), depth_min=0.3, depth_max=1.5)
    depth = np.full((64, 80), 1.0, np.float32)
    assert domain.differences(depth) == {}
    depth[:, :24] = 2.0  # 30% of the readings beyond 1.5 m (> 20%)
    assert domain.differences(depth).keys() == {"range"}
    assert domain.differences(depth)["range"].startswith(
        "30% of the depth readings lie outside the trained range [0.3, 1.5] m"
    )
    depth[:, 24:40] = 0.0  # 30% out of range + 20% holes = 50% missing: not yet more than 60%
    assert domain.differences(depth).keys() == {"range"}
    depth[:, 40:48] = np.nan  # + 10%: 60% exactly; one column more is over
    assert "missing" not in domain.differences(depth)
    depth[:, 48] = 0.0
    assert domain.differences(depth)["missing"] == "61% of the pixels have no usable depth reading"
    wide = np.ones((48, 80), np.float32)  # W/H 1.67 against 1.25
    assert domain.differences(wide).keys() == {"aspect"}
    assert domain.differences(np.ones((32, 40), np.float32)).keys() == {"size"}  # 2x upsampling, same aspect
    assert domain.differences(np.ones((60, 76), np.float32)) == {}
    keep = TrainingDomain(image_size=(64, 80), depth_min=0.3, depth_max=1.5, aspect="keep")
    assert keep.differences(wide) == {}  # keeps its aspect: 48 px short side -> 64 is 1.33x, not > 1.5
    assert keep.differences(np.ones((720, 1280), np.float32)) == {}
    assert keep.differences(np.ones((40, 200), np.float32))["size"] == (
        "the 200x40 frame is upsampled 1.6x to the trained 80x64")
    # with the network's cut of far readings (4 x the lower quartile, 0.6 m here): a wall at 3 m over a
    # quarter of the frame is in the range but beyond the cut
    walled = np.full((64, 80), 0.6, np.float32)
    walled[:16] = 3.0
    cut = TrainingDomain(image_size=(64, 80), depth_min=0.1, depth_max=6.0, far_ratio=4.0)
    assert TrainingDomain(image_size=(64, 80), depth_min=0.1, depth_max=6.0).differences(walled) == {}
    assert cut.differences(walled)["range"].startswith(
        "25% of the depth readings lie outside the trained range [0.1, 6] m or beyond 4 times the frame's "
        "lower-quartile reading")


def test_domain_watch_warns_once_per_kind(caplog):
    watch = DomainWatch(TrainingDomain(image_size=(64, 80), depth_min=0.3, depth_max=1.5))
    with caplog.at_level(logging.WARNING, logger="htmnet"):
        for n in range(3):
            watch.check(np.full((64, 80), 3.0, np.float32), f"frame {n}")
    warnings_ = [r.getMessage() for r in caplog.records]
    assert len(warnings_) == 2 and all(w.startswith("frame 0: ") for w in warnings_)  # range and missing
    assert watch.summary() == "range: 3 of 3 frames, missing: 3 of 3 frames"


@pytest.mark.slow
def test_predict_files_warns_about_frames_unlike_training(smoke_checkpoint, frame80, tmp_path, monkeypatch, capsys,
                                                          htmnet_log):
    """The smoke checkpoint keeps the aspect (the built-in scenes' `data.aspect: keep`): the 1280x720
    frame needs no warning; a 24x40 crop of it is upsampled 64/24 = 2.67x, which is warned about."""
    rgb = cv2.imread(str(frame80["rgb"]))
    depth = cv2.resize(cv2.imread(str(frame80["rgb"]), cv2.IMREAD_GRAYSCALE), (40, 24)).astype(np.float32) / 255 + 0.5
    cv2.imwrite(str(tmp_path / "small-rgb.png"), cv2.resize(rgb, (40, 24)))
    np.save(tmp_path / "small-depth.npy", depth)
    status, stderr = _run_predict(monkeypatch, capsys, f"ckpt_path={smoke_checkpoint}", f"rgb={frame80['rgb']}",
                                  f"depth={frame80['depth']}", f"out_dir={tmp_path / 'native'}")
    assert status == 0, stderr
    assert not [r for r in htmnet_log.records if "stretched" in r.getMessage() or "upsampled" in r.getMessage()]
    status, stderr = _run_predict(
        monkeypatch,
        capsys,
        f"ckpt_path={smoke_checkpoint}",
        f"rgb={tmp_path / 'small-rgb.png'}",
        f"depth={tmp_path / 'small-depth.npy'}",
        f"out_dir={tmp_path / 'small'}",
    )
    assert status == 0, stderr
    messages = [r.getMessage() for r in htmnet_log.records]
    assert any(m.startswith(f"{tmp_path / 'small-depth.npy'}: the 40x24 frame is upsampled 2.67x") for m in messages), (
        messages
    )


def test_change_map_by_hand():
    raw = np.array([[1.0, 0.0], [2.0, 0.0]], np.float32)
    pred = np.array([[1.05, 0.8], [2.0, 0.0]], np.float32)
    picture = change_map(raw, pred)  # |d - raw| / raw saturating at 0.1: 0.5 and 0.0 of the colour scale
    inferno = cv2.applyColorMap(np.array([[127, 0]], np.uint8), cv2.COLORMAP_INFERNO)[0, :, ::-1]
    np.testing.assert_array_equal(picture[0, 0], inferno[0])
    np.testing.assert_array_equal(picture[1, 0], inferno[1])
    np.testing.assert_array_equal(picture[0, 1], FILLED_COLOR)  # filled by the network
    np.testing.assert_array_equal(picture[1, 1], [0, 0, 0])  # no reading before or after


def test_panel_video_pads_odd_sizes_and_counts_frames(tmp_path):
    video = PanelVideo(tmp_path / "v.mp4", fps=10)
    for value in (0, 120, 240):
        video.write(np.full((15, 21, 3), value, np.uint8))
    assert video.close() == tmp_path / "v.mp4" and sorted(p.name for p in tmp_path.iterdir()) == ["v.mp4"]
    capture = cv2.VideoCapture(str(tmp_path / "v.mp4"))
    means = []
    while (read := capture.read())[0]:
        assert read[1].shape == (16, 22, 3)
        means.append(read[1][:15, :21].mean())
    assert means == pytest.approx([0, 120, 240], abs=6)


@pytest.mark.slow
def test_predict_ctrl_c_ends_a_stream_with_its_summary(recordings, smoke_checkpoint, tmp_path, monkeypatch, capsys,
                                                       htmnet_log):
    import htmnet.infer.stream

    real_select = htmnet.infer.stream.select_frames

    def interrupted_after_one(*args, **kwargs):
        frames = real_select(*args, **kwargs)
        yield next(frames)
        raise KeyboardInterrupt

    monkeypatch.setattr(htmnet.infer.stream, "select_frames", interrupted_after_one)
    status, stderr = _run_predict(monkeypatch, capsys, f"ckpt_path={smoke_checkpoint}",
                                  f"recording={recordings['d435'][0]}", "outputs=[depth,video]",
                                  f"out_dir={tmp_path / 'out'}")
    assert status == 0, stderr
    assert any(r.getMessage().startswith("completed 1 frame(s) of recording") for r in htmnet_log.records)
    assert cv2.VideoCapture(str(tmp_path / "out" / "completed.mp4")).get(cv2.CAP_PROP_FRAME_COUNT) == 1
