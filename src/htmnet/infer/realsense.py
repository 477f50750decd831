"""Intel RealSense frames through pyrealsense2: a live camera or a recording (``.db3`` / ``.bag``).

:class:`RealSenseCamera` and :class:`~htmnet.infer.realsense_recording.RealSenseRecording` are iterables of
:class:`htmnet.infer.frames.CameraFrame`, opened with ``with``. They do once the four things that
hand-written capture code gets wrong:

* depth in metres is the z16 value times the device's own depth units
  (``depth_frame.get_units()``: 0.001 m on the D400 series, 0.00025 m on the L515), never a
  hard-coded 1000;
* depth is registered to the colour image with ``rs.align(rs.stream.color)``, so that
  ``frame.depth[v, u]`` is the depth of ``frame.rgb[v, u]``;
* the intrinsics are the colour stream's, the pixel grid the aligned depth lies on (the depth
  stream's own intrinsics belong to the unaligned image);
* a recording is played back not in real time, so that no frame is dropped however slow the
  network is, and its depth and colour frames are paired by their timestamps, not by the order
  the recorder happened to store them in (:mod:`htmnet.infer.realsense_recording`).

pyrealsense2 is the ``camera`` extra (``pip install -e ".[camera]"``) and needs the system
library libusb-1.0 (Debian package ``libusb-1.0-0``); it is imported when a source is opened,
and its absence is one :class:`~htmnet.core.errors.UserInputError` line saying what to install.
librealsense 2.59's recorder writes rosbag2 ``.db3`` files; older versions wrote ROS1 ``.bag``
files, which 2.59 still plays.
"""
from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence

import cv2
import numpy as np

from htmnet.core.camera import camera_matrix
from htmnet.core.errors import ArgumentError, UserInputError
from htmnet.infer.frames import CameraFrame

log = logging.getLogger("htmnet")

CAMERA_EXTRA = 'pip install -e ".[camera]"'
LIBUSB_PACKAGE = "libusb-1.0-0"
COLOR_TO_RGB = {
    "rgb8": None,
    "bgr8": cv2.COLOR_BGR2RGB,
    "rgba8": cv2.COLOR_RGBA2RGB,
    "bgra8": cv2.COLOR_BGRA2RGB,
    "yuyv": cv2.COLOR_YUV2RGB_YUYV,
}
"""Colour formats a source reads (the ``rs.format`` name) and their OpenCV conversion to RGB."""


class CameraStoppedError(UserInputError):
    """A live camera stopped delivering frames (unplugged, or its USB link failed)."""


def import_pyrealsense2():
    """``pyrealsense2``, or one line naming what to install: the extra, or the libusb package."""
    try:
        import pyrealsense2
    except ImportError as error:
        if "libusb" in str(error):
            raise UserInputError(
                f"pyrealsense2 cannot load the system library libusb-1.0 ({error}); install the Debian package "
                f"{LIBUSB_PACKAGE}: apt-get install -y {LIBUSB_PACKAGE} (`make install` does it)"
            ) from error
        raise UserInputError(
            f"RealSense cameras and recordings need pyrealsense2, the camera extra: {CAMERA_EXTRA}"
        ) from error
    return pyrealsense2


def librealsense_reason(error: RuntimeError) -> str:
    """The useful part of a librealsense error ("... was invalid, Reason: <this>")."""
    text = str(error)
    return text.split("Reason: ", 1)[-1]


def video_streams(profiles, kinds=None) -> dict:
    """The first video profile of each stream type in ``profiles`` (of the types in ``kinds``, if given)."""
    streams = {}
    for profile in profiles:
        if profile.is_video_stream_profile() and (kinds is None or profile.stream_type() in kinds):
            streams.setdefault(profile.stream_type(), profile.as_video_stream_profile())
    return streams


class RealSenseSource:
    """A RealSense device or recording streaming depth and colour, depth aligned to colour.

    Subclasses open the device (:meth:`open`) and give out its frames (:meth:`_frames`); they
    share the checks of what is streamed and the copy of a frame pair out of librealsense's
    buffers. Use as ``with source: for frame in source: ...``.

    Attributes (once open):
        description: the device or file, for messages.
        fps: the colour stream's frame rate.
        color_size: ``(H, W)`` of the colour stream, the size of every frame.
        depth_units: metres per z16 step of the depth stream.
    """

    def __init__(self, timeout_s: float = 5.0) -> None:
        if not timeout_s > 0:
            raise UserInputError(f"timeout_s must be > 0 seconds, got {timeout_s}")
        self.timeout_s = float(timeout_s)
        self.description = type(self).__name__
        self.fps = 0
        self.color_size = (0, 0)
        self.depth_units = 0.0
        self._rs = None
        self._align = None

    def open(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def _is_open(self) -> bool:
        raise NotImplementedError

    def _frames(self) -> Iterator[CameraFrame]:
        raise NotImplementedError

    def __enter__(self) -> RealSenseSource:
        self.open()
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def __iter__(self) -> Iterator[CameraFrame]:
        if not self._is_open():
            raise RuntimeError(f"{self.description} is not open: iterate inside `with source:`")
        return self._frames()

    def _check_streams(self, rs, streams: dict) -> None:
        """Refuse ``streams`` (video profiles by stream type) without a z16 depth and a readable colour stream."""
        held = ", ".join(sorted(str(kind).split(".")[-1] for kind in streams)) or "no video stream"
        for kind, name in ((rs.stream.depth, "depth"), (rs.stream.color, "colour")):
            if kind not in streams:
                raise UserInputError(
                    f"{self.description}: no {name} stream (it holds: {held}); "
                    "record / stream depth and colour together"
                )
        depth, color = streams[rs.stream.depth], streams[rs.stream.color]
        if depth.format() != rs.format.z16:
            raise UserInputError(f"{self.description}: depth stream is {depth.format()}, expected z16")
        color_format = str(color.format()).split(".")[-1]
        if color_format not in COLOR_TO_RGB:
            raise UserInputError(
                f"{self.description}: colour stream is {color_format}; readable: {', '.join(COLOR_TO_RGB)}"
            )

    def _stream_settings(self, rs, streams: dict, depth_units: float) -> None:
        """Take the colour frame rate and the depth units of the streams that will play, and log them."""
        depth, color = streams[rs.stream.depth], streams[rs.stream.color]
        self.fps = color.fps()
        self.color_size = (color.height(), color.width())
        self.depth_units = float(depth_units)
        log.info(
            "%s: depth %dx%d z16 x %.6g m, colour %dx%d %s at %d fps; depth aligned to colour",
            self.description, depth.width(), depth.height(), self.depth_units, color.width(), color.height(),
            str(color.format()).split(".")[-1], self.fps,
        )
        self._align = rs.align(rs.stream.color)

    def _camera_frame(self, frameset) -> CameraFrame | None:
        """``frameset`` aligned to colour and copied out of librealsense's buffers; ``None`` without both streams."""
        aligned = self._align.process(frameset)
        depth_frame, color_frame = aligned.get_depth_frame(), aligned.get_color_frame()
        if not (depth_frame and color_frame):  # a live frameset can lack one stream while the other starts
            return None
        depth = np.asanyarray(depth_frame.get_data()).astype(np.float32) * np.float32(depth_frame.get_units())
        color = np.asanyarray(color_frame.get_data())
        conversion = COLOR_TO_RGB[str(color_frame.get_profile().format()).split(".")[-1]]
        rgb = color.copy() if conversion is None else cv2.cvtColor(color, conversion)
        k = color_frame.get_profile().as_video_stream_profile().get_intrinsics()
        return CameraFrame(
            rgb=rgb,
            depth=depth,
            intrinsics=camera_matrix(k.fx, k.fy, k.ppx, k.ppy),
            timestamp_ms=float(color_frame.get_timestamp()),
            number=int(color_frame.get_frame_number()),
        )


class RealSenseCamera(RealSenseSource):
    """A live RealSense camera (D400 series, L515), depth z16 and colour rgb8.

    Args:
        serial: the camera's serial number (``rs-enumerate-devices`` lists it); ``None``: the
            first camera connected.
        color_size, depth_size: ``(H, W)`` of each stream; ``None``: the camera's default mode.
        fps: frames per second of both streams.
        timeout_s: a camera that sends no frame for this long has stopped (unplugged).
    """

    def __init__(
        self,
        serial: str | None = None,
        color_size: Sequence[int] | None = None,
        depth_size: Sequence[int] | None = None,
        fps: int = 30,
        timeout_s: float = 5.0,
    ) -> None:
        super().__init__(timeout_s)
        for key, size in (("color_size", color_size), ("depth_size", depth_size)):
            if size is not None and (len(size) != 2 or min(int(s) for s in size) < 1):
                raise ArgumentError(f"{{{key}}} must be [H, W] in pixels or null, got {list(size)}", key)
        self.serial = None if serial is None else str(serial)
        self.color_size = color_size
        self.depth_size = depth_size
        self.fps_wanted = int(fps)
        self.description = "RealSense camera"
        self._pipeline = None

    def _configure(self, rs, pipeline, config) -> None:
        devices = {d.get_info(rs.camera_info.serial_number): d for d in rs.context().query_devices()}
        if not devices:
            raise UserInputError(
                "no RealSense camera connected: plug a D400-series or L515 camera into a USB 3 port "
                "(`rs-enumerate-devices` lists what librealsense sees), or play a recording with recording=FILE.db3"
            )
        if self.serial is not None and self.serial not in devices:
            raise ArgumentError(
                f"{{serial}}={self.serial}: no such camera connected; connected: {', '.join(devices)}", "serial"
            )
        serial = self.serial or next(iter(devices))
        self.description = f"RealSense {devices[serial].get_info(rs.camera_info.name)} (serial {serial})"
        config.enable_device(serial)
        for stream, fmt, size in (
            (rs.stream.depth, rs.format.z16, self.depth_size),
            (rs.stream.color, rs.format.rgb8, self.color_size),
        ):
            if size is None:
                config.enable_stream(stream, fmt, self.fps_wanted)
            else:
                config.enable_stream(stream, int(size[1]), int(size[0]), fmt, self.fps_wanted)
        if not config.can_resolve(rs.pipeline_wrapper(pipeline)):
            raise UserInputError(
                f"{self.description} has no mode with depth {self.depth_size or 'default'} and colour "
                f"{self.color_size or 'default'} ([H, W]) at {self.fps_wanted} fps; "
                "`rs-enumerate-devices` lists its modes"
            )

    def open(self) -> None:
        """Start the camera's pipeline (``rs.pipeline`` pairs its depth and colour frames live)."""
        rs = self._rs = import_pyrealsense2()
        pipeline, config = rs.pipeline(), rs.config()
        self._configure(rs, pipeline, config)
        try:
            profile = pipeline.start(config)
        except RuntimeError as error:
            raise UserInputError(f"{self.description}: cannot start streaming: {librealsense_reason(error)}") from error
        self._pipeline = pipeline
        streams = video_streams(profile.get_streams())
        try:
            self._check_streams(rs, streams)
        except UserInputError:
            self.close()
            raise
        self._stream_settings(rs, streams, profile.get_device().first_depth_sensor().get_depth_scale())

    def close(self) -> None:
        if self._pipeline is not None:
            pipeline, self._pipeline = self._pipeline, None
            pipeline.stop()

    def _is_open(self) -> bool:
        return self._pipeline is not None

    def _frames(self) -> Iterator[CameraFrame]:
        while True:
            try:
                ok, frameset = self._pipeline.try_wait_for_frames(int(self.timeout_s * 1000))
            except RuntimeError as error:
                raise CameraStoppedError(
                    f"{self.description} stopped streaming: {librealsense_reason(error)}"
                ) from error
            if not ok:
                raise CameraStoppedError(
                    f"{self.description} sent no frame for {self.timeout_s:g} s: unplugged, or its USB link failed"
                )
            if (frame := self._camera_frame(frameset)) is not None:
                yield frame
