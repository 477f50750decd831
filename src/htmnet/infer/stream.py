"""``predict.py camera=realsense`` / ``recording=FILE``: complete a RealSense stream and write it down.

Per frame, named by its place in the run (``000000``, ``000001``, ...): the chosen ``outputs``
(:data:`STREAM_OUTPUTS`; by default :data:`DEFAULT_STREAM_OUTPUTS`, the uint16 mm depth PNG and
the trust PNG) of :func:`htmnet.infer.frame_files.write_frame_outputs` (also the float32 npy, the
panel rgb | raw | completed | change, the coloured ``.ply`` with the colour stream's
intrinsics), one row of ``frames.csv`` (the device's frame number and timestamp), and with
``video`` one frame of ``completed.mp4`` (the panels at the stream's frame rate / ``every``).

Capture, the network and writing run at once (:mod:`htmnet.infer.stages`): frames are captured
in a thread ahead of the network and written in a thread behind it, ``queue_size`` frames
waiting between stages at most, in order; ``queue_size=0`` runs them one after the other. The
run ends with one summary line: frames, frames/s end to end, and how long each stage was busy.

Before anything is written the settings, the checkpoint, the mask and the device or file are
checked. A frame the network cannot use (no depth reading at all, e.g. a covered lens) is
skipped with a warning. A camera that stops mid-run ends it with one line; everything written
until then stays, the video finished. Ctrl-C ends a run as its last frame would: with the
summary line.
"""
from __future__ import annotations

import contextlib
import csv
import logging
import signal
import threading
import time
from collections import defaultdict
from collections.abc import Iterator, Sequence
from pathlib import Path

from htmnet.core.errors import ArgumentError, UserInputError
from htmnet.core.visualize import depth_panel
from htmnet.data.io import read_mask
from htmnet.infer.completer import DepthCompleter
from htmnet.infer.domain import DomainWatch
from htmnet.infer.frame_files import FRAME_OUTPUTS, PNG_DEPTH_SCALE, check_outputs, write_frame_outputs
from htmnet.infer.frames import CameraFrame, CompletedFrame, select_frames
from htmnet.infer.realsense import RealSenseCamera, RealSenseSource
from htmnet.infer.realsense_recording import RealSenseRecording
from htmnet.infer.stages import WriteBehind, read_ahead
from htmnet.infer.video import PanelVideo

log = logging.getLogger("htmnet")

CAMERA_WARMUP_FRAMES = 30
"""Frames a live camera's run skips by default while auto-exposure settles (one second at 30 fps)."""
VIDEO_NAME = "completed.mp4"
FRAMES_CSV = "frames.csv"
STREAM_OUTPUTS = FRAME_OUTPUTS + ("video",)
"""What a stream can write: the per-frame files of :data:`FRAME_OUTPUTS` and ``video``, ``completed.mp4``."""
DEFAULT_STREAM_OUTPUTS = ("depth", "trust")
"""What a stream writes by default: the completed depth and the trust in the reading, the files a
robot reads; both cost a few milliseconds a frame (docs/camera-loop.md), so the loop runs at the
network's rate."""
FILE_ONLY_SETTINGS = {"rgb": None, "depth": None, "gt": None, "intrinsics": None, "intrinsics_size": None,
                      "depth_scale": PNG_DEPTH_SCALE, "batch_size": 1}
"""predict.py settings of file input, at their defaults; a stream takes them from the device."""


class StageTimer:
    """Seconds spent per stage of a run (``with timer("network"): ...``) and in total; each stage
    is timed in the one thread that runs it."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self.start = time.perf_counter()

    @contextlib.contextmanager
    def __call__(self, stage: str) -> Iterator[None]:
        begin = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[stage] += time.perf_counter() - begin

    def iterate(self, stage: str, items) -> Iterator:
        """Yield from ``items``, counting the time each ``next`` takes as ``stage``."""
        iterator = iter(items)
        while True:
            with self(stage):
                item = next(iterator, StopIteration)
            if item is StopIteration:
                return
            yield item

    def elapsed(self) -> float:
        return time.perf_counter() - self.start


def _check_settings(file_settings: dict, skip_frames, every, max_frames, duration) -> None:
    for key, default in FILE_ONLY_SETTINGS.items():
        if key in file_settings and file_settings[key] != default:
            reason = {
                "intrinsics": "the colour stream's intrinsics are used",
                "depth_scale": "depth units come from the device",
            }
            raise UserInputError(
                f"{key}={file_settings[key]} is for files; with camera= / recording= "
                + reason.get(key, "the frames come from the device")
            )
    if skip_frames is not None and int(skip_frames) < 0:
        raise UserInputError(f"skip_frames must be >= 0, got {skip_frames}")
    if int(every) < 1:
        raise UserInputError(f"every must be >= 1 (1 = every frame), got {every}")
    if max_frames is not None and int(max_frames) < 1:
        raise UserInputError(f"max_frames must be >= 1 or null, got {max_frames}")
    if duration is not None and not float(duration) > 0:
        raise UserInputError(f"duration must be > 0 seconds or null, got {duration}")


def open_source(camera: dict | None, recording: str | None) -> RealSenseSource:
    """The frame source of ``camera=realsense`` (its settings) or ``recording=FILE`` (not yet open)."""
    if camera is not None and recording is not None:
        raise UserInputError("give camera=realsense or recording=FILE, not both")
    if recording is not None:
        return RealSenseRecording(recording)
    return RealSenseCamera(**camera)


@contextlib.contextmanager
def ctrl_c_after_the_block() -> Iterator[None]:
    """Hold a Ctrl-C (SIGINT) that arrives inside the block until it has finished, then raise it:
    a frame being written is written whole (its files, its frames.csv row, its video frame)."""
    if threading.current_thread() is not threading.main_thread():  # signals reach the main thread only
        yield
        return
    received = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: received.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if received:
        raise KeyboardInterrupt


class StreamWriter:
    """The files of a run: per-frame ``outputs``, ``frames.csv`` and the MP4; ``out_dir`` made at the first frame."""

    def __init__(self, out_dir: Path, fps: float, outputs: Sequence[str]) -> None:
        self.out_dir = out_dir
        self.fps = fps
        self.outputs = tuple(outputs)
        self.frames = 0
        self._csv = None
        self._rows = None
        self._video = None

    def write(self, frame: CompletedFrame) -> None:
        with ctrl_c_after_the_block():
            self._write(frame)

    def _write(self, frame: CompletedFrame) -> None:
        if self._csv is None:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            self._csv = (self.out_dir / FRAMES_CSV).open("w", newline="")
            self._rows = csv.writer(self._csv)
            self._rows.writerow(["stem", "frame_number", "timestamp_ms"])
            self._video = PanelVideo(self.out_dir / VIDEO_NAME, self.fps) if "video" in self.outputs else None
        stem = f"{self.frames:06d}"
        panel = None
        if "panel" in self.outputs or self._video is not None:
            panel = depth_panel(frame.rgb, frame.raw, frame.completed, change=True, trust=frame.trust)
        write_frame_outputs(self.out_dir, stem, frame.rgb, frame.completed, panel, frame.intrinsics, frame.trust,
                            self.outputs)
        if self._video is not None:
            self._video.write(panel)
        self._rows.writerow([stem, frame.number, f"{frame.timestamp_ms:.3f}"])
        self._csv.flush()
        self.frames += 1

    def close(self) -> None:
        if self._csv is not None:
            self._csv.close()
        if self._video is not None:
            self._video.close()


def stream_outputs(outputs: Sequence[str] | None, has_trust: bool) -> tuple[str, ...]:
    """What a stream writes: ``outputs`` (``None``: :data:`DEFAULT_STREAM_OUTPUTS`, without
    ``trust`` for a network that has none); ``trust`` asked of such a network is refused."""
    chosen = check_outputs(outputs, STREAM_OUTPUTS, DEFAULT_STREAM_OUTPUTS)
    if has_trust or "trust" not in chosen:
        return chosen
    if outputs is not None:
        raise ArgumentError("{outputs}: trust needs a network with a trust in the reading (model=sensor_merge, the "
                            "default job's); this checkpoint's has none", "outputs")
    return tuple(name for name in chosen if name != "trust")


def predict_stream(
    ckpt_path: str | None,
    out_dir: str,
    camera: dict | None = None,
    recording: str | None = None,
    mask: str | None = None,
    image_size: Sequence[int] | None = None,
    device: str = "cpu",
    skip_frames: int | None = None,
    every: int = 1,
    max_frames: int | None = None,
    duration: float | None = None,
    keep_valid: bool = False,
    outputs: Sequence[str] | None = None,
    queue_size: int = 2,
    backend: str = "torch",
    merge: str | None = None,
    **file_settings,
) -> dict[str, float]:
    """Complete the frames of a live RealSense camera (``camera``: :class:`RealSenseCamera`'s
    settings) or of a ``recording`` and write them to ``out_dir`` (see the module).

    Args:
        mask: one object mask ``.png`` at the colour resolution, for every frame.
        skip_frames, every, max_frames, duration: which frames (:func:`htmnet.infer.frames.select_frames`;
            ``duration`` in seconds of the stream). ``skip_frames=None``: 30 from a camera, 0
            from a recording.
        keep_valid: see :meth:`DepthCompleter.complete_batch`.
        outputs: what is written (:func:`stream_outputs`).
        queue_size: frames waiting between capture, network and writing at most; 0: the stages
            one after the other in this thread.
        backend: ``torch`` or ``onnxruntime`` (:meth:`DepthCompleter.from_checkpoint`).
        merge: ``blend``, ``select`` or ``None`` (the checkpoint's; :meth:`DepthCompleter.from_checkpoint`).
        file_settings: predict.py's file settings, refused when not at their defaults.

    Returns ``{"frames", "skipped", "fps", "capture_s", "network_s", "writing_s"}`` (the seconds
    each stage was busy).
    """
    if ckpt_path is None:
        raise UserInputError(
            "ckpt_path= is required: python predict.py ckpt_path=CKPT recording=FILE.db3 (or camera=realsense)"
        )
    _check_settings(file_settings, skip_frames, every, max_frames, duration)
    if isinstance(queue_size, bool) or not isinstance(queue_size, int) or queue_size < 0:
        raise ArgumentError(f"{{queue_size}} must be a number of frames >= 0 (0: no threads), got {queue_size!r}",
                            "queue_size")
    check_outputs(outputs, STREAM_OUTPUTS, DEFAULT_STREAM_OUTPUTS)
    source = open_source(camera, recording)
    if skip_frames is None:
        skip_frames = 0 if recording is not None else CAMERA_WARMUP_FRAMES
    object_mask = None if mask is None else read_mask(mask)
    with source:  # the device or file is checked first: quicker than the checkpoint
        completer = DepthCompleter.from_checkpoint(ckpt_path, device=device, image_size=image_size, backend=backend,
                                                     merge=merge)
        writer = StreamWriter(
            Path(out_dir), fps=max(source.fps, 1) / int(every), outputs=stream_outputs(outputs, completer.has_trust)
        )
        completer.warm_up(source.color_size)  # the first frame does not wait for what a first call sets up
        timer = StageTimer()
        watch = DomainWatch(completer.domain)
        skipped = 0

        def write(done: CompletedFrame) -> None:
            with timer("writing"):
                writer.write(done)

        frames = read_ahead(
            timer.iterate("capture", select_frames(source, int(skip_frames), int(every), max_frames, duration)),
            queue_size,
        )
        behind = WriteBehind(write, queue_size)
        try:
            try:
                for frame in frames:
                    with timer("network"):
                        done = _complete(completer, watch, frame, object_mask, mask, keep_valid)
                    if done is None:
                        skipped += 1
                        continue
                    behind.submit(done)
            finally:
                frames.close()  # the capture thread stops
                behind.close()  # what was completed is written
        except KeyboardInterrupt:  # how a live run without max_frames / duration is ended
            log.info("stopped with Ctrl-C")
        except UserInputError as error:
            kept = (
                f"the {writer.frames} frame(s) completed before it are in {writer.out_dir}"
                if writer.frames
                else "nothing was written"
            )
            raise type(error)(f"{error.args[0]}; {kept}") from error
        finally:
            writer.close()
    if writer.frames == 0:
        raise UserInputError(
            f"{source.description}: no frame to complete ({skipped} without usable depth); nothing was written"
        )
    if watch.summary() is not None:
        log.warning("frames unlike the training data: %s", watch.summary())
    return _summary(source, writer, timer, skipped)


def _complete(completer: DepthCompleter, watch: DomainWatch, frame: CameraFrame, mask, mask_path, keep_valid):
    """The completed frame, or ``None`` (with a warning) for a frame the network cannot use."""
    if mask is not None and mask.shape != frame.depth.shape:
        raise UserInputError(
            f"{mask_path}: the mask is {mask.shape[1]}x{mask.shape[0]} but the colour frames are "
            f"{frame.depth.shape[1]}x{frame.depth.shape[0]}"
        )
    watch.check(frame.depth, f"frame {frame.number}")
    try:
        return completer.complete_frame(frame, mask, keep_valid)
    except UserInputError as error:
        log.warning("frame %d skipped: %s", frame.number, error.args[0])
        return None


def _summary(source: RealSenseSource, writer: StreamWriter, timer: StageTimer, skipped: int) -> dict[str, float]:
    total = timer.elapsed()
    spent = {stage: timer.seconds.get(stage, 0.0) for stage in ("capture", "network", "writing")}
    fps = writer.frames / total
    stages = ", ".join(f"{stage} {seconds:.2f} s ({seconds / total:.0%})" for stage, seconds in spent.items())
    log.info(
        "completed %d frame(s) of %s in %.2f s: %.2f frames/s end to end; busy: %s%s; outputs in %s",
        writer.frames,
        source.description,
        total,
        fps,
        stages,
        f"; {skipped} skipped" if skipped else "",
        writer.out_dir,
    )
    return {"frames": writer.frames, "skipped": skipped, "fps": fps, **{f"{k}_s": v for k, v in spent.items()}}
