"""RealSense recordings (``.db3`` / ``.bag``) played back frame by frame, depth and colour paired by time.

librealsense 2.59's recorder writes rosbag2 ``.db3`` files; older versions wrote ROS1 ``.bag``
files, which 2.59 still plays. What every RealSense source shares (depth units, alignment to
colour, the colour stream's intrinsics) is :class:`htmnet.infer.realsense.RealSenseSource`.
"""
from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Iterator
from pathlib import Path

from htmnet.core.errors import UserInputError
from htmnet.infer.frame_pairing import NearestTimestampPairing
from htmnet.infer.frames import CameraFrame
from htmnet.infer.realsense import RealSenseSource, import_pyrealsense2, librealsense_reason, video_streams

log = logging.getLogger("htmnet")


class RealSenseRecording(RealSenseSource):
    """A RealSense recording played back frame by frame, none dropped: a ``.db3`` or ``.bag`` file.

    The recording's sensors are played without librealsense's pipeline: the pipeline pairs frames
    in the order the recorder stored them, and a recording made on a busy computer stores one
    stream's frames ahead of the other's (measured: every colour frame then paired with the last
    depth frame). Each sensor's frames go into a queue instead, and each colour frame is paired
    with the depth frame nearest in time, within half the slower stream's frame period
    (:class:`~htmnet.infer.frame_pairing.NearestTimestampPairing`). Playback is not in real time,
    and librealsense then waits for each frame's callback: while :attr:`READ_AHEAD` frames wait
    for the consumer, the callback waits too, so the file is read no faster than it is used.

    Args:
        path: the recording.
        timeout_s: playback that delivers no frame for this long, without reaching the end, is
            an error.
    """

    POLL_S = 0.05
    READ_AHEAD = 4

    def __init__(self, path: str | Path, timeout_s: float = 5.0) -> None:
        super().__init__(timeout_s)
        self.path = Path(path)
        self.description = f"recording {self.path}"
        self._playback = None
        self._sensors: list = []
        self._queue: queue.Queue = queue.Queue(self.READ_AHEAD)
        self._closing = threading.Event()
        self._putting = threading.Lock()
        self._listening = threading.Event()
        self._tolerance_ms = 0.0
        self._composer = self._composed = self._pair_color = None

    def open(self) -> None:
        """Load the file and start its depth and colour sensors; refuses a file without both streams."""
        rs = self._rs = import_pyrealsense2()
        if not self.path.is_file():
            raise FileNotFoundError(f"recording={self.path}: file not found")
        try:
            device = rs.context().load_device(str(self.path))
        except RuntimeError as error:
            raise UserInputError(
                f"recording={self.path}: not a RealSense recording that librealsense {rs.__version__} reads "
                f"(a .db3 from its recorder, or an older .bag): {librealsense_reason(error)}"
            ) from error
        by_sensor = {
            sensor: video_streams(sensor.get_stream_profiles(), (rs.stream.depth, rs.stream.color))
            for sensor in device.query_sensors()
        }
        streams = {kind: profile for held in by_sensor.values() for kind, profile in held.items()}
        self._check_streams(rs, streams)  # before anything plays
        self._stream_settings(rs, streams, device.first_depth_sensor().get_depth_scale())
        rates = [profile.fps() for profile in streams.values() if profile.fps() > 0]
        self._tolerance_ms = 500.0 / min(rates, default=30)  # half the slower stream's frame period
        self._playback = device.as_playback()
        self._playback.set_real_time(False)
        self._closing.clear()
        self._composer = rs.processing_block(self._compose)
        self._composed = rs.frame_queue(1, keep_frames=True)
        self._composer.start(self._composed)
        self._listening.clear()  # the first sensor started plays at once: its callback waits for the others
        try:
            for sensor, held in by_sensor.items():
                if held:
                    sensor.open(list(held.values()))
                    self._sensors.append(sensor)
                    sensor.start(self._receive)
        except RuntimeError as error:
            self.close()
            raise UserInputError(f"{self.description}: cannot play it: {librealsense_reason(error)}") from error
        self._listening.set()

    def _receive(self, frame) -> None:
        """A sensor's callback (librealsense's thread): queue the frame, waiting while the queue is full.

        Synchronous playback waits for it: a waiting callback holds the file back. It never waits
        while the main thread is inside librealsense (``playback.pause`` / ``resume`` would then
        deadlock, a callback needing the GIL that call holds), only on Python's own queue and event.
        Once :meth:`close` has begun (under ``_putting``) no callback queues a frame any more.
        """
        frame.keep()  # held past the callback, out of librealsense's frame pool
        item = (frame.get_profile().stream_type(), frame)
        while not (self._listening.wait(self.POLL_S) or self._closing.is_set()):
            continue
        while True:
            with self._putting:
                if self._closing.is_set():
                    return
                try:
                    self._queue.put(item, timeout=self.POLL_S)
                    return
                except queue.Full:
                    continue

    def _compose(self, depth_frame, source) -> None:
        """The processing block that makes a frameset of a pair, the input ``rs.align`` takes."""
        source.frame_ready(source.allocate_composite_frame([depth_frame, self._pair_color]))

    def _frameset(self, depth_frame, color_frame):
        self._pair_color = color_frame
        self._composer.invoke(depth_frame)
        return self._composed.wait_for_frame(int(self.timeout_s * 1000)).as_frameset()

    def _next_frame(self):
        """The next ``(stream type, frame)`` of either sensor, or ``None`` at the end of the file."""
        waited = 0.0
        while not self._closing.is_set():
            try:
                return self._queue.get(timeout=self.POLL_S)
            except queue.Empty:
                pass
            if self._playback.current_status() == self._rs.playback_status.stopped:
                try:  # stopped is set once the last frame's callback has returned
                    return self._queue.get_nowait()
                except queue.Empty:
                    return None
            waited += self.POLL_S
            if waited >= self.timeout_s:
                raise UserInputError(
                    f"{self.description}: playback delivered no frame for {self.timeout_s:g} s before its end"
                )
        return None

    def _frames(self) -> Iterator[CameraFrame]:
        rs = self._rs
        pairing = NearestTimestampPairing(self._tolerance_ms)
        ended = False
        while not ended:
            item = self._next_frame()
            if item is None:
                ended = True
            elif item[0] == rs.stream.depth:
                pairing.add_depth(item[1].get_timestamp(), item[1])
            else:
                pairing.add_color(item[1].get_timestamp(), item[1])
            for depth_frame, color_frame in pairing.pairs(ended):
                yield self._camera_frame(self._frameset(depth_frame, color_frame))
        if pairing.skipped_color:
            log.warning(
                "%s: %d colour frames had no depth frame within %.1f ms and were skipped",
                self.description, pairing.skipped_color, self._tolerance_ms,
            )

    def _is_open(self) -> bool:
        return self._playback is not None

    def _release_frames(self) -> None:
        """Give back every librealsense frame this source holds: the queued ones, the colour frame
        of the last pair and the last composed frameset."""
        self._pair_color = None
        while True:
            try:
                self._queue.get_nowait()
            except queue.Empty:
                break
        if self._composed is not None:
            while self._composed.poll_for_frame():
                continue

    def close(self) -> None:
        """Stop and close the sensors, every frame given back first and the device dropped last.

        Stopping a sensor hands work to the playback device's own thread, and dropping the device
        while that thread still runs it aborted the process in librealsense 2.59 ("pure virtual
        method called", or a segmentation fault: two closes in about 600 of a test loop, none in
        600 with this order). So: no callback queues a frame once closing has begun, every frame
        held (kept past its callback with ``frame.keep()``) goes back before the first sensor
        stops, the sensors stop and close, ``playback.pause()`` waits for the playback thread (no
        callback can need the GIL by then, so it cannot deadlock), and only then are the
        processing block, the sensors and the device dropped.
        """
        if self._playback is None:
            return
        with self._putting:  # a callback waiting for room in the queue gives up, and none queues another
            self._closing.set()
        self._release_frames()
        for finish in ("stop", "close"):
            for sensor in self._sensors:
                try:
                    getattr(sensor, finish)()
                except RuntimeError:  # not started (open failed half-way): nothing to stop
                    pass
        try:
            self._playback.pause()  # waits until the playback thread has done what stopping the sensors gave it
        except RuntimeError:  # nothing played (open failed half-way)
            pass
        self._composer = self._composed = None
        self._sensors = []
        self._playback = None
