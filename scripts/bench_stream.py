"""Frames per second of ``predict.py recording=...`` per stage and end to end, without a camera.

For each frame size a RealSense recording of ``--frames`` frames is written on the fly
(``tests/helpers/recordings.py``: a ``pyrealsense2.software_device`` and its recorder; the
frames are textured, a tilted depth plane with bumps, noise and holes, so that PNG encoding costs
what it costs on real frames), compressed as librealsense's recorder does by default;
``--uncompressed`` stores the frames as they are: librealsense's playback threads then do not
decode each frame (10 ms of CPU a frame at 640x480, 25 ms at 1280x720 on a 2-core EPYC), closer
to what a live camera costs. Then, in this one process:

* **capture**: the recording played back (read, depth aligned to colour, copied out);
* **network**: :meth:`DepthCompleter.complete_frame` on the captured frames in memory, per
  ``--backend`` (torch and onnxruntime in the same process, one after the other): the
  network-only rate (on an otherwise idle machine: another process's load lowers it);
* **outputs**: each output of ``outputs=[...]`` alone, milliseconds per frame (``panel`` and
  ``video`` include drawing the panel);
* **end to end**: :func:`htmnet.infer.stream.predict_stream` with the default stream outputs,
  concurrent (``queue_size=2``) and one stage after the other (``queue_size=0``), and with every
  output, as a fraction of the network-only rate; ``--rounds`` times each, the network alone
  timed again just before each run (a virtual machine's speed drifts by tens of percent within
  minutes), the median of the rounds' fractions printed with their range.

    python -m scripts.bench_stream --ckpt CKPT [--frames 30] [--sizes 480x640 720x1280] \
        [--backend torch onnxruntime] [--threads N] [--rounds 3] [--uncompressed]

(from the repository root). ``CKPT`` is any ``train.py`` checkpoint; the figures of
docs/camera-loop.md are of the default job's. Torch's idle OpenMP threads sleep, as in
``predict.py`` (``OMP_WAIT_POLICY=PASSIVE`` unless the environment sets it);
``GOMP_SPINCOUNT=300000 python -m scripts.bench_stream ...`` times OpenMP's default spinning.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import tempfile
import time

if "torch" not in sys.modules:  # as predict.py does: torch's idle OpenMP threads sleep (docs/camera-loop.md)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from pathlib import Path

import numpy as np
import torch

from htmnet.data.preprocess import working_size
from htmnet.infer.completer import DepthCompleter
from htmnet.infer.realsense_recording import RealSenseRecording
from htmnet.infer.stream import DEFAULT_STREAM_OUTPUTS, STREAM_OUTPUTS, StreamWriter, predict_stream
from tests.helpers.fixtures import random_rgb, smooth_depth
from tests.helpers.recordings import RecordingSpec, write_recording


@dataclasses.dataclass(frozen=True)
class TexturedRecording(RecordingSpec):
    """A recording whose frames look like a camera's: structured colour, a bumpy tilted plane
    0.4..1.2 m (moving 5 mm a frame) with 5% of readings missing."""

    def rgb(self, n: int) -> np.ndarray:
        return random_rgb(np.random.default_rng(n), self.color_size)

    def depth_steps(self, n: int) -> np.ndarray:
        rng = np.random.default_rng(1000 + n)
        metres = smooth_depth(rng, self.depth_size, 0.4, 1.2) + 0.005 * n + rng.normal(0, 0.002, self.depth_size)
        steps = np.round(metres / self.depth_units).astype(np.uint16)
        steps[rng.random(self.depth_size) < 0.05] = 0
        return steps


END_TO_END_RUNS = {
    f"default outputs {list(DEFAULT_STREAM_OUTPUTS)}, concurrent": {"queue_size": 2},
    "default outputs, one stage after the other": {"queue_size": 0},
    "every output, concurrent": {"queue_size": 2, "outputs": list(STREAM_OUTPUTS)},
}
"""The ``predict_stream`` settings timed end to end, by label."""


def recording_spec(size_hw: tuple[int, int], frames: int, compressed: bool = True) -> TexturedRecording:
    """Depth and colour at ``size_hw``, the same field of view (a D435's, about 69 x 42 degrees)."""
    height, width = size_hw
    focal = 0.72 * width
    intrinsics = (focal, focal, width / 2, height / 2)
    return TexturedRecording(
        frames=frames, depth_size=size_hw, color_size=size_hw, depth_intrinsics=intrinsics, color_intrinsics=intrinsics,
        compressed=compressed,
    )


def per_second(count: int, seconds: float) -> str:
    return f"{count / seconds:6.2f} frames/s ({1000 * seconds / count:7.1f} ms a frame)"


def capture(path: Path) -> tuple[list, float]:
    start = time.perf_counter()
    with RealSenseRecording(path) as source:
        frames = list(source)
    return frames, time.perf_counter() - start


def completion_seconds(completer: DepthCompleter, frames: list) -> tuple[list, float]:
    """The completed ``frames`` and the seconds :meth:`DepthCompleter.complete_frame` took over them."""
    start = time.perf_counter()
    done = [completer.complete_frame(frame) for frame in frames]
    return done, time.perf_counter() - start


def network_seconds(completers: dict[str, DepthCompleter], frames: list) -> tuple[list, dict, dict]:
    """Seconds each backend takes over ``frames``, one backend after the other, each warmed up
    first (so that neither runtime's idle threads compete with the other's), the seconds of each
    warm-up (for ONNX Runtime: the graph's export and parity check at this size), both by
    backend, and the completed frames of the last."""
    seconds, warm_up = {}, {}
    for backend, completer in completers.items():
        start = time.perf_counter()
        completer.warm_up(frames[0].depth.shape)
        warm_up[backend] = time.perf_counter() - start
        done, seconds[backend] = completion_seconds(completer, frames)
    return done, seconds, warm_up


def output_seconds(done: list, folder: Path, name: str) -> float:
    """Seconds :class:`StreamWriter` spends on ``name`` alone over ``done`` (and on their frames.csv rows)."""
    writer = StreamWriter(folder, fps=30, outputs=(name,))
    start = time.perf_counter()
    for frame in done:
        writer.write(frame)
    writer.close()
    return time.perf_counter() - start


def end_to_end(ckpt: str, path: Path, folder: Path, **settings) -> dict:
    return predict_stream(ckpt, str(folder), recording=str(path), **settings)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ckpt", required=True)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--sizes", nargs="+", default=["480x640", "720x1280"], help="HxW of the recordings")
    parser.add_argument("--backend", nargs="+", default=["torch", "onnxruntime"], choices=["torch", "onnxruntime"])
    parser.add_argument("--rounds", type=int, default=3, help="network-only + end-to-end pairs per setting")
    parser.add_argument(
        "--threads", type=int, default=None, help="CPU threads of torch and onnxruntime (default: torch's)"
    )
    parser.add_argument("--uncompressed", action="store_true",
                        help="write the recording without librealsense's compression (no decoding at playback)")
    parser.add_argument("--device", default="cpu", help="where the network runs: cpu, cuda, cuda:1 ...")
    args = parser.parse_args()
    if args.device != "cpu" and "onnxruntime" in args.backend:
        parser.error("--backend onnxruntime runs on the CPU; with --device cuda pass --backend torch")
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    waiting = ", ".join(f"{name}={os.environ.get(name, '(unset)')}" for name in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT"))
    print(f"torch {torch.__version__} on {args.device}, {torch.get_num_threads()} threads ({waiting}); "
          f"checkpoint {args.ckpt}; "
          f"{args.frames} frames, {'uncompressed' if args.uncompressed else 'compressed'} recordings")
    completers = {backend: DepthCompleter.from_checkpoint(args.ckpt, backend=backend, device=args.device)
                  for backend in args.backend}
    real_from_checkpoint = DepthCompleter.from_checkpoint
    # predict_stream loads its network: here the one built above (an ONNX graph is exported once per size)
    DepthCompleter.from_checkpoint = classmethod(lambda cls, ckpt, backend="torch", **_: completers[backend])
    try:
        with tempfile.TemporaryDirectory(prefix="bench-stream-") as tmp:
            for size in args.sizes:
                height, width = (int(side) for side in size.split("x"))
                folder = Path(tmp) / size
                spec = recording_spec((height, width), args.frames, compressed=not args.uncompressed)
                path = write_recording(folder.with_suffix(".db3"), spec)
                frames, seconds = capture(path)
                reference = completers[args.backend[0]]
                work = working_size((height, width), reference.image_size, reference.aspect)
                print(f"\n{width}x{height} (the network at {work[1]}x{work[0]})")
                print(f"  capture                        {per_second(len(frames), seconds)}")
                done, network, warm_up = network_seconds(completers, frames)
                for backend, seconds in network.items():
                    print(f"  network ({backend:11s})          {per_second(len(done), seconds)}; "
                          f"warm-up {warm_up[backend]:.1f} s")
                for name in STREAM_OUTPUTS:
                    spent = output_seconds(done, folder / f"output-{name}", name)
                    print(f"  output {name:6s}                  {1000 * spent / len(done):7.1f} ms a frame")
                for backend, completer in completers.items():
                    for label, settings in END_TO_END_RUNS.items():
                        rates, shares = [], []
                        for round_ in range(args.rounds):
                            # the network alone just before each run: a drift of the machine's speed
                            # between the two would otherwise show up as the loop's
                            alone = completion_seconds(completer, frames)[1]
                            result = end_to_end(args.ckpt, path, folder / f"e2e-{backend}-{len(label)}-"
                                                f"{settings['queue_size']}-{round_}", backend=backend, **settings)
                            rates.append(result["fps"])
                            shares.append(result["fps"] * alone / result["frames"])
                        print(
                            f"  end to end ({backend}) {label}: {statistics.median(rates):6.2f} frames/s = "
                            f"{statistics.median(shares):.0%} of the network-only rate "
                            f"(median of {args.rounds}; {min(shares):.0%}-{max(shares):.0%})"
                        )
    finally:
        DepthCompleter.from_checkpoint = real_from_checkpoint


if __name__ == "__main__":
    main()
