"""A writer of genuine RealSense recordings, without a camera.

``pyrealsense2.software_device`` plays a camera with a z16 depth sensor (depth units chosen by
the test: 0.001 m like a D435, 0.00025 m like an L515) and an rgb8 colour sensor of known
intrinsics; ``rs.recorder`` writes what it streams to a rosbag2 ``.db3`` file, as
``rs-record`` and the RealSense Viewer do. Frame ``n``'s depth is a plane at
``plane_m(n)`` metres (exactly representable in both units) with a hole, and its colour is a
solid colour that encodes ``n``, so that order and alignment can be checked after playback.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np


@dataclasses.dataclass(frozen=True)
class RecordingSpec:
    """What a recording holds. Sizes are ``(H, W)``; intrinsics ``(fx, fy, cx, cy)`` in pixels.

    The colour camera sees the same field of view as the depth camera (``fx / W`` and ``fy / H``
    agree), from the same place (identity extrinsics), so aligned depth covers the colour image.
    """

    depth_units: float = 0.001
    frames: int = 4
    depth_size: tuple[int, int] = (48, 64)
    color_size: tuple[int, int] = (60, 80)
    depth_intrinsics: tuple[float, float, float, float] = (56.0, 56.0, 32.0, 24.0)
    color_intrinsics: tuple[float, float, float, float] = (70.0, 70.0, 40.0, 30.0)
    fps: int = 30
    streams: tuple[str, ...] = ("depth", "color")
    depth_first: bool = False
    """Record every depth frame before the first colour frame, as a recorder on a busy computer can."""
    compressed: bool = True
    """Frames stored compressed, librealsense's default (``rs-record``, the Viewer); playing them back
    decodes each frame in librealsense's threads. ``False``: stored as they are, as a camera sends them."""

    def plane_m(self, n: int) -> float:
        """Frame ``n``'s depth, metres: 0.5 m + 0.125 m per frame (whole 0.25 mm steps)."""
        return 0.5 + 0.125 * n

    def rgb(self, n: int) -> np.ndarray:
        """Frame ``n``'s colour image: solid (20 n, 255 - 20 n, 128) mod 256, with a white square at the centre."""
        image = np.empty(self.color_size + (3,), np.uint8)
        image[:] = ((20 * n) % 256, (255 - 20 * n) % 256, 128)
        h, w = self.color_size
        image[h // 3 : 2 * h // 3, w // 3 : 2 * w // 3] = 255
        return image

    def depth_steps(self, n: int) -> np.ndarray:
        """Frame ``n``'s z16 depth: the plane, and a hole (0) in the left quarter of the top rows."""
        steps = np.full(self.depth_size, round(self.plane_m(n) / self.depth_units), np.uint16)
        h, w = self.depth_size
        steps[: h // 4, : w // 4] = 0
        return steps

    def timestamp_ms(self, n: int) -> float:
        return 1000.0 * n / self.fps


def _intrinsics(rs, size_hw, values):
    k = rs.intrinsics()
    k.height, k.width = size_hw
    k.fx, k.fy, k.ppx, k.ppy = values
    k.model = rs.distortion.none
    k.coeffs = [0.0] * 5
    return k


def _video_stream(rs, kind, fmt, uid, size_hw, bpp, intrinsics, fps):
    stream = rs.video_stream()
    stream.type, stream.fmt, stream.index, stream.uid = kind, fmt, 0, uid
    stream.height, stream.width = size_hw
    stream.fps, stream.bpp, stream.intrinsics = fps, bpp, intrinsics
    return stream


def write_recording(path: Path, spec: RecordingSpec = RecordingSpec()) -> Path:
    """Record ``spec.frames`` frames of ``spec.streams`` from a software device to ``path`` (.db3)."""
    import pyrealsense2 as rs

    device = rs.software_device()
    sensors = {}
    if "depth" in spec.streams:
        sensor = device.add_sensor("Depth")
        profile = sensor.add_video_stream(_video_stream(
            rs, rs.stream.depth, rs.format.z16, 0, spec.depth_size, 2,
            _intrinsics(rs, spec.depth_size, spec.depth_intrinsics), spec.fps))
        sensor.add_read_only_option(rs.option.depth_units, spec.depth_units)
        sensors["depth"] = (sensor, profile, spec.depth_steps, 2)
    if "color" in spec.streams:
        sensor = device.add_sensor("Color")
        profile = sensor.add_video_stream(_video_stream(
            rs, rs.stream.color, rs.format.rgb8, 1, spec.color_size, 3,
            _intrinsics(rs, spec.color_size, spec.color_intrinsics), spec.fps))
        sensors["color"] = (sensor, profile, spec.rgb, 3)
    if len(sensors) == 2:
        extrinsics = rs.extrinsics()
        extrinsics.rotation = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]  # the default is all zeros
        extrinsics.translation = [0.0, 0.0, 0.0]
        sensors["depth"][1].register_extrinsics_to(sensors["color"][1], extrinsics)
    recorder = rs.recorder(str(path), device, spec.compressed)
    queue = rs.frame_queue(2 * spec.frames * len(sensors))
    for sensor, profile, _, _ in sensors.values():
        sensor.open(profile)
        sensor.start(queue)
    turns = [(n, kind) for n in range(spec.frames) for kind in sensors]
    if spec.depth_first:
        turns.sort(key=lambda turn: turn[1] != "depth")
    for n, kind in turns:
        sensor, profile, content, bpp = sensors[kind]
        pixels = content(n)
        frame = rs.software_video_frame()
        frame.pixels, frame.bpp, frame.stride = pixels, bpp, pixels.shape[1] * bpp
        frame.timestamp, frame.frame_number = spec.timestamp_ms(n), n
        frame.domain = rs.timestamp_domain.hardware_clock
        frame.profile = profile.as_video_stream_profile()
        sensor.on_video_frame(frame)
    for sensor, _, _, _ in sensors.values():
        sensor.stop()
        sensor.close()
    del recorder  # closes the file
    return path
