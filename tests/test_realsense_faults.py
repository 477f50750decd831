"""librealsense's own failures, as the camera and the recorder raise them (no stand-in exceptions)."""
from __future__ import annotations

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
