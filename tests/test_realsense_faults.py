"""librealsense's own failures, as the camera and the recorder raise them (no stand-in exceptions)."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from htmnet.infer.realsense import CameraStoppedError, RealSenseCamera

rs = pytest.importorskip("pyrealsense2")


def test_librealsense_runtime_error_of_a_stopped_pipeline_is_camera_stopped():
    """A real ``rs.pipeline`` that is not streaming (a camera unplugged and its pipeline stopped) raises
    librealsense's RuntimeError from ``try_wait_for_frames``; the camera turns it into one CameraStoppedError."""
    pipeline = rs.pipeline()
    with pytest.raises(RuntimeError, match="cannot be called before start"):
        pipeline.try_wait_for_frames(50)  # librealsense's own exception, as the camera meets it
    camera = RealSenseCamera(timeout_s=0.05)
    camera._pipeline = pipeline
    with pytest.raises(CameraStoppedError) as error:
        next(iter(camera))
    assert str(error.value) == "RealSense camera stopped streaming: try_wait_for_frames cannot be called before start()"
    assert isinstance(error.value.__cause__, RuntimeError)


def test_librealsense_2_59_cannot_record_a_bag_file(tmp_path: Path):
    """Why no test plays back a genuine ``.bag``: librealsense 2.59's recorder writes rosbag2 ``.db3``
    only, and no older recorder is installed here. Should a later one write ``.bag`` again, this fails:
    then record one with tests.helpers.recordings.write_recording and play it back like the ``.db3`` tests."""
    device = rs.software_device()
    with pytest.raises(RuntimeError, match=r"Output file must have \.db3 extension"):
        rs.recorder(str(tmp_path / "recording.bag"), device)
    assert not (tmp_path / "recording.bag").exists()


@pytest.mark.slow
def test_ctrl_c_during_a_stream_ends_it_with_its_summary_and_whole_files(tmp_path: Path):
    """A real SIGINT to ``predict.py recording=...`` in the middle of the stream: exit status 0, the
    summary line, every frame written so far in frames.csv and completed.mp4, no temporary left."""
    import csv
    import signal
    import subprocess
    import sys
    import time

    import cv2

    from tests.helpers import REPO_ROOT, subprocess_env
    from tests.helpers.recordings import RecordingSpec, write_recording
    from tests.test_checkpoint_files import FORMAT_0

    recording = write_recording(tmp_path / "long.db3", RecordingSpec(frames=150))
    out_dir = tmp_path / "out"
    process = subprocess.Popen(
        [sys.executable, str(REPO_ROOT / "predict.py"), f"ckpt_path={FORMAT_0}", f"recording={recording}",
         "outputs=[depth,npy,video]", f"out_dir={out_dir}"], cwd=REPO_ROOT, env=subprocess_env(PYTHONWARNINGS="ignore"),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 300
    while len(list(out_dir.glob("*_depth.npy"))) < 3 and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    output, _ = process.communicate(timeout=300)
    assert process.returncode == 0, output[-3000:]
    assert "Traceback" not in output and "stopped with Ctrl-C" in output
    completed = sorted(out_dir.glob("*_depth.npy"))
    assert 3 <= len(completed) < 150, "the stream ended by itself, not by the interrupt"
    summary = re.search(r"completed (\d+) frame\(s\) of ", output)
    assert summary is not None and int(summary.group(1)) == len(completed), output[-1500:]
    with open(out_dir / "frames.csv") as handle:
        assert len(list(csv.DictReader(handle))) == len(completed)
    video = cv2.VideoCapture(str(out_dir / "completed.mp4"))
    assert int(video.get(cv2.CAP_PROP_FRAME_COUNT)) == len(completed)
    assert [path.name for path in out_dir.iterdir() if path.name.startswith(".")] == []
