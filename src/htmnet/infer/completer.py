"""Using a trained model: complete the depth of camera frames, from arrays or from files.

* :class:`DepthCompleter` (``htmnet.load(ckpt_path)``) takes one frame as numpy arrays —
  ``(H, W, 3)`` uint8 RGB and ``(H, W)`` float depth in metres, any resolution — and returns the
  completed ``(H, W)`` float32 depth in metres at that same resolution.
* :meth:`DepthCompleter.stream` completes an iterable of :class:`htmnet.infer.frames.CameraFrame`
  (a RealSense camera or recording, :mod:`htmnet.infer.realsense`) frame by frame, as it comes;
  ``predict.py camera=`` / ``recording=`` is :func:`htmnet.infer.stream.predict_stream`.
* :func:`pair_frame_files`, :func:`read_frame` and :func:`predict_files` are what
  ``predict.py`` does with files; :meth:`DepthCompleter.export_onnx` and
  :meth:`DepthCompleter.onnx_max_abs_difference` are ``export.py``.

The network runs at the checkpoint's working size ``data.image_size`` (overridable) and sees its
input prepared as in training (:func:`htmnet.data.transforms.make_sample`): RGB resized
bilinearly, depth and mask by nearest neighbour, and depth that is NaN, Inf, <= 0 or outside the
training range ``[data.depth_min, data.depth_max]`` set to 0, "no reading". How a frame of
another aspect ratio reaches the working size follows the checkpoint's ``data.aspect``:

* ``stretch`` (the file datasets, whose loaders stretch every frame to ``image_size`` in
  training): the frame is stretched to ``image_size``.
* ``keep`` (the built-in scenes, rendered unstretched with a focal length of about one image
  width): the frame is resized by its short side to the short side of ``image_size``, the long
  side rounded to a multiple of 16 (:func:`working_size`). Objects keep their shape and their
  size in pixels per metre: a 1280x720 frame runs at 96x176 and a 640x480 one at 96x128 for a
  96x128 model.

The completed depth is resized back to the input size bilinearly. For a network with a
``completion_and_trust`` method (:class:`htmnet.models.SensorMergeNet`, the default job's) the
completion and its trust in the reading are resized back and blended with the frame's own
readings at the native resolution.

Bad input is refused with :class:`htmnet.core.errors.UserInputError` naming the array or file:
a wrong shape or dtype (an integer depth map is raw sensor units, not metres), RGB and depth of
different sizes, and depth with no usable reading (all zero, all NaN, or nothing inside the
model's depth range — usually a unit mistake).
"""
from __future__ import annotations

import contextlib
import dataclasses
import glob
import io
import logging
import os
import re
import warnings
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn

from htmnet.core.files import atomic_write_bytes
from htmnet.data.io import read_depth_any, read_mask, read_rgb
from htmnet.data.transforms import valid_depth
from htmnet.infer.domain import DomainWatch, TrainingDomain
from htmnet.core.errors import USER_ERRORS, UserInputError
from htmnet.infer.frames import CameraFrame, CompletedFrame
from htmnet.core.camera import parse_intrinsics
from htmnet.train.module import DepthCompletionModule
from htmnet.core.pointcloud import depth_to_points, write_ply
from htmnet.core.visualize import depth_panel

log = logging.getLogger("htmnet")

RGB_SUFFIXES = (".png", ".jpg", ".jpeg")
DEPTH_SUFFIXES = (".png", ".exr", ".npy")
MASK_SUFFIXES = (".png",)
ASPECTS = ("stretch", "keep")
INPUT_MULTIPLE = 16
"""Side lengths of a kept-aspect working size are multiples of this (HTMNet's largest stride)."""
PNG_DEPTH_SCALE = 1000.0
"""Units per metre of the ``<stem>_depth.png`` files predict writes (millimetres)."""


def _resolve_device(device: str | torch.device) -> torch.device:
    if str(device) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        return torch.device(device)
    except RuntimeError as error:
        raise UserInputError(f"device={device!r} is not a torch device; use cpu, cuda, cuda:N or auto") from error


def working_size(frame_hw: Sequence[int], image_size: Sequence[int], aspect: str) -> tuple[int, int]:
    """The ``(h, w)`` a ``frame_hw`` frame runs at, for a network trained at ``image_size``.

    ``stretch``: ``image_size`` itself. ``keep``: scaled by ``min(image_size) / min(frame_hw)``,
    each side rounded to the nearest multiple of :data:`INPUT_MULTIPLE` (at least one).
    """
    if aspect == "stretch":
        return int(image_size[0]), int(image_size[1])
    scale = min(image_size) / min(frame_hw)
    return tuple(max(INPUT_MULTIPLE, INPUT_MULTIPLE * round(side * scale / INPUT_MULTIPLE)) for side in frame_hw)


class _RgbDepthGraph(nn.Module):
    """The network as ``(rgb, depth) -> depth``, without the optional mask, for ONNX export."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        return self.net(rgb, depth)


class DepthCompleter:
    """A trained depth-completion network that takes and returns numpy frames.

    Args:
        net: ``forward(rgb (B,3,h,w) [0,1], depth (B,1,h,w) metres, mask=None) -> (B,1,h,w)``.
        image_size: the working size ``(h, w)`` every frame is resized to for the network.
        depth_min, depth_max: the depth range the network was trained on, metres; readings
            outside it are given to the network as 0 (no reading), as in training.
        device: ``"cpu"``, ``"cuda"``, ``"cuda:N"`` or ``"auto"``.
        aspect: ``"stretch"`` or ``"keep"``, how a frame is brought to the working size (see
            :func:`working_size`).
    """

    def __init__(
        self,
        net: nn.Module,
        image_size: Sequence[int],
        depth_min: float,
        depth_max: float,
        device: str | torch.device = "cpu",
        aspect: str = "stretch",
    ) -> None:
        if aspect not in ASPECTS:
            raise UserInputError(f"aspect must be one of {ASPECTS}, got {aspect!r}")
        if len(image_size) != 2 or min(int(s) for s in image_size) < 1:
            raise UserInputError(f"image_size must be [H, W] in pixels, got {list(image_size)}")
        if not 0 <= depth_min < depth_max:
            raise UserInputError(f"need 0 <= depth_min < depth_max, got {depth_min} and {depth_max}")
        self.device = _resolve_device(device)
        self.net = net.to(self.device).eval()
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.depth_min = float(depth_min)
        self.depth_max = float(depth_max)
        self.aspect = aspect
        self.domain = TrainingDomain(self.image_size, self.depth_min, self.depth_max, aspect=aspect)

    @classmethod
    def from_checkpoint(
        cls, ckpt_path: str | Path, device: str | torch.device = "cpu", image_size: Sequence[int] | None = None
    ) -> "DepthCompleter":
        """Rebuild the network of a ``train.py`` checkpoint; working size and depth range from its config.

        Args:
            ckpt_path: the ``.ckpt`` file.
            device: where the network runs.
            image_size: ``(h, w)`` to run at instead of the trained ``data.image_size``.
        """
        device = _resolve_device(device)
        module = DepthCompletionModule.from_checkpoint(ckpt_path, map_location=device)
        data = (module.hparams.get("config") or {}).get("data") or {}
        needed = ("depth_min", "depth_max") + (("image_size",) if image_size is None else ())
        missing = [key for key in needed if key not in data]
        if missing:
            raise UserInputError(
                f"{ckpt_path}: the config stored in the checkpoint has no data.{missing[0]}; "
                "use a checkpoint written by `python train.py`"
            )
        return cls(
            module.net,
            image_size=image_size if image_size is not None else data["image_size"],
            depth_min=data["depth_min"],
            depth_max=data["depth_max"],
            device=device,
            aspect=data.get("aspect", "stretch"),
        )

    def check_frame(
        self,
        rgb: np.ndarray,
        depth: np.ndarray,
        mask: np.ndarray | None = None,
        *,
        rgb_name: str = "rgb",
        depth_name: str = "depth",
        mask_name: str = "mask",
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Validate one frame; returns ``(rgb, depth, mask)`` with depth float32 (NaN/Inf -> 0), mask bool.

        The ``*_name`` arguments name the arrays (their files, for ``predict.py``) in errors.
        """
        if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise UserInputError(
                f"{rgb_name}: expected an (H, W, 3) uint8 RGB image, got {_describe(rgb)}"
                + ("; convert [0, 1] floats with (rgb * 255).round().astype(np.uint8)" if _is_float(rgb) else "")
            )
        if not isinstance(depth, np.ndarray) or depth.ndim != 2:
            raise UserInputError(f"{depth_name}: expected an (H, W) depth map in metres, got {_describe(depth)}")
        if not np.issubdtype(depth.dtype, np.floating):
            raise UserInputError(
                f"{depth_name}: depth must be float metres, got {depth.dtype}; "
                "convert sensor units first (e.g. depth_mm / 1000.0)"
            )
        if depth.shape != rgb.shape[:2]:
            raise UserInputError(
                f"{depth_name}: depth is {_wxh(depth.shape)} but the RGB image ({rgb_name}) is {_wxh(rgb.shape)}; "
                "give both at the same resolution"
            )
        if min(depth.shape) < MIN_FRAME_SIDE:
            raise UserInputError(
                f"{depth_name}: the frame is {_wxh(depth.shape)}, too small to complete "
                f"(at least {MIN_FRAME_SIDE}x{MIN_FRAME_SIDE} pixels)"
            )
        finite = np.isfinite(depth)
        if not finite.any():
            raise UserInputError(f"{depth_name}: depth has no finite value (all NaN / Inf)")
        depth = np.where(finite, depth, 0).astype(np.float32)  # a new contiguous array, as OpenCV needs
        if not (depth > 0).any():
            raise UserInputError(f"{depth_name}: depth is all zero (no sensor reading); nothing to complete")
        if not valid_depth(depth, self.depth_min, self.depth_max).any():
            positive = depth[depth > 0]
            raise UserInputError(
                f"{depth_name}: no reading inside the model's depth range [{self.depth_min:g}, {self.depth_max:g}] m "
                f"(readings span {positive.min():g}..{positive.max():g}); wrong units? A depth PNG is divided by "
                "depth_scale (1000 = millimetres); .exr and .npy depth must hold metres"
            )
        rgb = np.ascontiguousarray(rgb)
        if mask is None:
            return rgb, depth, None
        if not isinstance(mask, np.ndarray) or mask.shape != depth.shape:
            raise UserInputError(f"{mask_name}: the mask must be {_wxh(depth.shape)} like the depth, got {_describe(mask)}")
        return rgb, depth, np.ascontiguousarray(mask != 0)

    def network_inputs(
        self,
        rgbs: Sequence[np.ndarray],
        depths: Sequence[np.ndarray],
        masks: Sequence[np.ndarray] | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Checked frames of one size -> the network's ``(rgb, depth, mask)`` batch at their working size."""
        height, width = working_size(depths[0].shape, self.image_size, self.aspect)
        size = (width, height)
        rgb = np.stack([cv2.resize(image, size, interpolation=cv2.INTER_LINEAR) for image in rgbs])
        depth = np.stack([cv2.resize(d, size, interpolation=cv2.INTER_NEAREST) for d in depths])
        depth = np.where(valid_depth(depth, self.depth_min, self.depth_max), depth, np.float32(0))
        rgb_t = torch.from_numpy(rgb).permute(0, 3, 1, 2).float().div_(255.0)
        depth_t = torch.from_numpy(np.ascontiguousarray(depth))[:, None]
        mask_t = None
        if masks is not None:
            mask = np.stack([cv2.resize(m.view(np.uint8), size, interpolation=cv2.INTER_NEAREST) for m in masks])
            mask_t = torch.from_numpy(mask.astype(bool))[:, None].to(self.device)
        return rgb_t.to(self.device), depth_t.to(self.device), mask_t

    @torch.inference_mode()
    def complete_batch(
        self,
        rgbs: Sequence[np.ndarray],
        depths: Sequence[np.ndarray],
        masks: Sequence[np.ndarray] | None = None,
        keep_valid: bool = False,
    ) -> list[np.ndarray]:
        """Complete several frames in one forward pass; each may have its own resolution.

        Args:
            rgbs: ``(H_i, W_i, 3)`` uint8 RGB images.
            depths: ``(H_i, W_i)`` float depth in metres (0 / NaN = no reading).
            masks: optional ``(H_i, W_i)`` object masks (bool or 0/1), one per frame.
            keep_valid: return the sensor's reading where it has one and (with masks) outside
                the object mask, the network's depth elsewhere (:func:`keep_valid_readings`).

        Returns:
            one ``(H_i, W_i)`` float32 completed depth in metres per frame.
        """
        if len(rgbs) != len(depths) or (masks is not None and len(masks) != len(rgbs)):
            raise UserInputError(
                f"complete_batch: got {len(rgbs)} RGB images, {len(depths)} depth maps"
                + ("" if masks is None else f" and {len(masks)} masks") + "; give one of each per frame"
            )
        if not rgbs:
            return []
        if len({depth.shape for depth in depths}) > 1 and self.aspect == "keep":
            # frames of several sizes have several working sizes: one forward pass each
            return [self.complete(*frame, keep_valid=keep_valid) for frame in zip(rgbs, depths, masks or [None] * len(rgbs))]
        checked = [
            self.check_frame(
                rgb, depth, None if masks is None else masks[i],
                rgb_name=f"rgb[{i}]", depth_name=f"depth[{i}]", mask_name=f"mask[{i}]",
            )
            for i, (rgb, depth) in enumerate(zip(rgbs, depths))
        ]
        rgb_t, depth_t, mask_t = self.network_inputs(
            [c[0] for c in checked], [c[1] for c in checked], None if masks is None else [c[2] for c in checked]
        )
        split = getattr(self.net, "completion_and_trust", None)
        if split is None:
            completed = self._to_native(self.net(rgb_t, depth_t, mask_t), checked)
        else:
            # the completion and the trust in the reading are resized back, then blended with the
            # frame's own readings at its native resolution
            completion, trust = split(rgb_t, depth_t, mask_t)
            readings = [np.where(valid_depth(c[1], self.depth_min, self.depth_max), c[1], np.float32(0)) for c in checked]
            completed = [
                self.net.merge_reading(torch.from_numpy(d), torch.from_numpy(t), torch.from_numpy(r)).numpy()
                for d, t, r in zip(self._to_native(completion, checked), self._to_native(trust, checked), readings)
            ]
        if not keep_valid:
            return completed
        return [keep_valid_readings(c[1], p, c[2]) for c, p in zip(checked, completed)]

    @staticmethod
    def _to_native(maps: torch.Tensor, checked) -> list[np.ndarray]:
        """(B, 1, h, w) network maps -> one float32 array per frame at its own size (bilinear)."""
        maps = maps[:, 0].float().cpu().numpy()
        return [
            cv2.resize(m, (c[1].shape[1], c[1].shape[0]), interpolation=cv2.INTER_LINEAR) if m.shape != c[1].shape else m
            for m, c in zip(maps, checked)
        ]

    def complete(
        self, rgb: np.ndarray, depth: np.ndarray, mask: np.ndarray | None = None, keep_valid: bool = False
    ) -> np.ndarray:
        """Complete one frame: ``(H, W, 3)`` uint8 RGB + ``(H, W)`` metres -> ``(H, W)`` float32 metres."""
        return self.complete_batch([rgb], [depth], None if mask is None else [mask], keep_valid)[0]

    def complete_frame(
        self, frame: CameraFrame, mask: np.ndarray | None = None, keep_valid: bool = False
    ) -> CompletedFrame:
        """Complete one :class:`~htmnet.infer.frames.CameraFrame` (``mask``: an object mask of its size)."""
        completed = self.complete(frame.rgb, frame.depth, mask, keep_valid)
        return CompletedFrame(
            rgb=frame.rgb,
            raw=np.where(np.isfinite(frame.depth), frame.depth, 0).astype(np.float32),
            completed=completed,
            intrinsics=frame.intrinsics,
            timestamp_ms=frame.timestamp_ms,
            number=frame.number,
        )

    def stream(
        self, frames: Iterable[CameraFrame], mask: np.ndarray | None = None, keep_valid: bool = False
    ) -> Iterator[CompletedFrame]:
        """Complete a stream of frames as they come: a RealSense camera or recording
        (:mod:`htmnet.infer.realsense`) or any iterable of :class:`~htmnet.infer.frames.CameraFrame`.

        ``mask`` is one object mask applied to every frame. Frames unlike the training data are
        warned about once per kind (:class:`htmnet.infer.domain.DomainWatch`)::

            with RealSenseCamera() as camera:
                for frame in htmnet.load("last.ckpt").stream(camera):
                    frame.completed, frame.intrinsics, frame.timestamp_ms
        """
        watch = DomainWatch(self.domain)
        for frame in frames:
            watch.check(frame.depth, f"frame {frame.number}")
            yield self.complete_frame(frame, mask, keep_valid)

    def export_onnx(self, path: str | Path, dynamic_batch: bool = False, optimize: bool = True) -> Path:
        """Export the network at the working size to ONNX: inputs ``rgb``, ``depth``; output ``depth_completed``.

        The graph takes the network's tensors (``rgb`` (B,3,h,w) in [0, 1], ``depth`` (B,1,h,w)
        metres, already prepared as :meth:`network_inputs` does) without the optional mask.
        ``h, w`` are fixed: the Mamba scan's reduction depth follows the token count. With
        ``dynamic_batch`` the batch size B is free, else it is 1. ``optimize`` runs onnxscript's
        graph optimiser (constant folding, fewer nodes; it takes most of the export time). The
        file is written under a temporary name and moved into place, weights inside it.
        """
        path = Path(path)
        if self.device.type != "cpu":
            raise UserInputError(f"ONNX export runs on the CPU; build the DepthCompleter with device='cpu', not {self.device}")
        height, width = self.image_size
        batch = 2 if dynamic_batch else 1
        example = (torch.rand(batch, 3, height, width), torch.rand(batch, 1, height, width) + 0.5)
        dynamic_shapes = None
        if dynamic_batch:
            batch_dim = torch.export.Dim("batch", min=1)
            dynamic_shapes = {"rgb": {0: batch_dim}, "depth": {0: batch_dim}}
        tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
        try:
            with _quiet_exporter():
                torch.onnx.export(
                    _RgbDepthGraph(self.net).eval(),
                    example,
                    str(tmp),
                    dynamo=True,
                    input_names=["rgb", "depth"],
                    output_names=["depth_completed"],
                    dynamic_shapes=dynamic_shapes,
                    external_data=False,
                    optimize=optimize,
                )
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        return path

    @torch.inference_mode()
    def onnx_max_abs_difference(self, onnx_path: str | Path, rgb: torch.Tensor, depth: torch.Tensor) -> float:
        """Largest ``|PyTorch - onnxruntime|`` of the completed depth (metres) on the network inputs given."""
        import onnxruntime

        options = onnxruntime.SessionOptions()
        options.log_severity_level = 3  # errors only: not the constant-folding notes on unoptimised graphs
        session = onnxruntime.InferenceSession(str(onnx_path), options, providers=["CPUExecutionProvider"])
        (onnx_pred,) = session.run(None, {"rgb": rgb.cpu().numpy(), "depth": depth.cpu().numpy()})
        torch_pred = self.net(rgb.to(self.device), depth.to(self.device)).float().cpu().numpy()
        return float(np.abs(onnx_pred - torch_pred).max())


def keep_valid_readings(raw: np.ndarray, completed: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """The sensor's ``raw`` depth where it has a reading (> 0) and lies outside the object ``mask``
    (when given), ``completed`` elsewhere: completion only fills holes and the objects."""
    keep = raw > 0
    if mask is not None:
        keep &= ~mask.astype(bool)
    return np.where(keep, raw, completed).astype(np.float32)


def load(ckpt_path: str | Path, device: str | torch.device = "cpu", image_size: Sequence[int] | None = None) -> DepthCompleter:
    """The :class:`DepthCompleter` of a ``train.py`` checkpoint (``htmnet.load("best.ckpt").complete(rgb, depth)``)."""
    return DepthCompleter.from_checkpoint(ckpt_path, device=device, image_size=image_size)


MIN_FRAME_SIDE = 8
"""The smallest frame side (pixels) :meth:`DepthCompleter.check_frame` accepts."""


def _describe(array) -> str:
    return f"{array.dtype} array of shape {array.shape}" if isinstance(array, np.ndarray) else type(array).__name__


def _is_float(array) -> bool:
    return isinstance(array, np.ndarray) and np.issubdtype(array.dtype, np.floating)


def _wxh(shape: Sequence[int]) -> str:
    return f"{shape[1]}x{shape[0]}"


@contextlib.contextmanager
def _quiet_exporter() -> Iterator[None]:
    """Keep the ONNX exporter's progress lines off stdout (they go to the debug log) and its
    graph passes' per-node INFO records out of the log."""
    buffer = io.StringIO()
    pass_loggers = [logging.getLogger(name) for name in ("onnx_ir", "onnxscript")]
    levels = [logger.level for logger in pass_loggers]
    for logger in pass_loggers:
        logger.setLevel(logging.WARNING)
    try:
        with contextlib.redirect_stdout(buffer), warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="# The axis name")  # rgb and depth share the batch axis
            yield
    finally:
        for logger, level in zip(pass_loggers, levels):
            logger.setLevel(level)
        for line in buffer.getvalue().splitlines():
            log.debug(line)


# ----------------------------------------------------------------------------- frames on disk
@dataclasses.dataclass(frozen=True)
class FrameFiles:
    """The files of one frame; ``stem`` (the RGB file's stem) names its outputs."""

    stem: str
    rgb: Path
    depth: Path
    mask: Path | None = None
    gt: Path | None = None


def _is_pattern(spec: str) -> bool:
    return any(char in spec for char in "*?[")


def _file_set(key: str, spec: str, suffixes: Sequence[str]) -> list[Path] | None:
    """The sorted files of a folder or glob ``spec`` with one of ``suffixes``; ``None`` for one file."""
    if _is_pattern(spec):
        files = [Path(p) for p in glob.glob(spec)]
    elif Path(spec).is_dir():
        files = list(Path(spec).iterdir())
    else:
        return None
    files = sorted(p for p in files if p.is_file() and p.suffix.lower() in suffixes)
    if not files:
        raise UserInputError(f"{key}={spec}: no {'/'.join(suffixes)} files there")
    return files


def frame_number(path: Path) -> int | None:
    """The frame number of a file name: the first run of digits in its stem (``000000080-...`` -> 80)."""
    match = re.search(r"\d+", path.stem)
    return None if match is None else int(match.group())


def _numbered(key: str, spec: str, files: Sequence[Path]) -> dict[int, Path]:
    by_number: dict[int, Path] = {}
    for path in files:
        number = frame_number(path)
        if number is None:
            raise UserInputError(f"{key}={spec}: {path.name} has no frame number (digits) in its name to pair it by")
        if number in by_number:
            raise UserInputError(
                f"{key}={spec}: frame {number} matches both {by_number[number].name} and {path.name}; "
                f"narrow it with a glob, e.g. {key}='FOLDER/*-transparent-rgb-img.jpg'"
            )
        by_number[number] = path
    return by_number


def pair_frame_files(rgb: str, depth: str, mask: str | None = None, gt: str | None = None) -> list[FrameFiles]:
    """The frames named by ``rgb=``, ``depth=`` (and ``mask=``, ``gt=``): files, folders or globs.

    One file each gives one frame. A folder or glob (``*``, ``?``, ``[``) gives every file in it
    with a matching extension (RGB .png/.jpg/.jpeg, depth and gt .png/.exr/.npy, mask .png);
    then all four must be folders or globs, and files are paired by frame number, the first
    run of digits in the name (``000000080-transparent-rgb-img.jpg`` and
    ``000000080-transparent-depth-img.exr`` are frame 80, so are ``rgb80.png`` and
    ``depth0080.npy``). Every RGB frame needs its depth (and mask / gt when given); files
    without an RGB frame are ignored.
    """
    specs = {"rgb": (rgb, RGB_SUFFIXES), "depth": (depth, DEPTH_SUFFIXES), "mask": (mask, MASK_SUFFIXES), "gt": (gt, DEPTH_SUFFIXES)}
    given = {key: (str(spec), suffixes) for key, (spec, suffixes) in specs.items() if spec is not None}
    sets = {key: _file_set(key, spec, suffixes) for key, (spec, suffixes) in given.items()}
    if sets["rgb"] is None:
        several = [key for key, files in sets.items() if files is not None]
        if several:
            raise UserInputError(
                f"rgb={rgb} is one file but {several[0]}={given[several[0]][0]} is a folder or glob; "
                "give one file each, or folders / globs for all of them"
            )
        paths = {key: Path(spec) for key, (spec, _) in given.items()}
        return [FrameFiles(stem=paths["rgb"].stem, **paths)]
    singles = [key for key, files in sets.items() if files is None]
    if singles:
        raise UserInputError(
            f"rgb={rgb} is a folder or glob but {singles[0]}={given[singles[0]][0]} is not one (or does not exist); "
            "give folders / globs for all of them, paired by frame number"
        )
    numbered = {key: _numbered(key, given[key][0], files) for key, files in sets.items()}
    frames = []
    for number, rgb_path in sorted(numbered["rgb"].items()):
        paths = {"rgb": rgb_path}
        for key in ("depth", "mask", "gt"):
            if key in numbered:
                if number not in numbered[key]:
                    raise UserInputError(f"{key}={given[key][0]}: no file for frame {number} ({rgb_path.name})")
                paths[key] = numbered[key][number]
        frames.append(FrameFiles(stem=rgb_path.stem, **paths))
    return frames


@dataclasses.dataclass(frozen=True)
class FrameData:
    """One frame read from disk and checked: ``rgb`` uint8, ``depth`` / ``gt`` float32 metres (0 = none)."""

    files: FrameFiles
    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray | None
    gt: np.ndarray | None


def read_frame(completer: DepthCompleter, files: FrameFiles, depth_scale: float) -> FrameData:
    """Read and check one frame's files (``depth_scale``: units per metre of a depth / gt PNG)."""
    rgb = read_rgb(files.rgb)
    depth = read_depth_any(files.depth, depth_scale)
    mask = None if files.mask is None else read_mask(files.mask)
    gt = None if files.gt is None else read_depth_any(files.gt, depth_scale)
    rgb, depth, mask = completer.check_frame(
        rgb, depth, mask, rgb_name=str(files.rgb), depth_name=str(files.depth), mask_name=str(files.mask)
    )
    if gt is not None:
        if gt.shape != depth.shape:
            raise UserInputError(
                f"{files.gt}: ground truth is {_wxh(gt.shape)} but the frame ({files.rgb}) is {_wxh(depth.shape)}"
            )
        gt = np.where(np.isfinite(gt), gt, 0).astype(np.float32)
    return FrameData(files, rgb, depth, mask, gt)


def _png_bytes(image: np.ndarray) -> bytes:
    ok, encoded = cv2.imencode(".png", image)
    if not ok:
        raise RuntimeError(f"OpenCV could not encode a {image.dtype} {image.shape} image as PNG")
    return encoded.tobytes()


def depth_to_png_mm(depth: np.ndarray) -> np.ndarray:
    """Metres -> uint16 millimetres (rounded; clipped to 0..65535, i.e. at most 65.5 m)."""
    return np.clip(np.round(depth * PNG_DEPTH_SCALE), 0, np.iinfo(np.uint16).max).astype(np.uint16)


def write_frame_outputs(
    out_dir: Path, stem: str, rgb: np.ndarray, pred: np.ndarray, panel: np.ndarray, intrinsics: np.ndarray | None
) -> list[Path]:
    """Write ``<stem>_depth.png`` (uint16 mm), ``<stem>_depth.npy`` (float32 m), ``<stem>_panel.png``
    (the RGB ``panel``) and, with intrinsics, ``<stem>.ply`` (coloured by ``rgb``); each under a
    temporary name, then moved into place."""
    written = [out_dir / f"{stem}_depth.png", out_dir / f"{stem}_depth.npy", out_dir / f"{stem}_panel.png"]
    atomic_write_bytes(written[0], _png_bytes(depth_to_png_mm(pred)))
    buffer = io.BytesIO()
    np.save(buffer, pred.astype(np.float32))
    atomic_write_bytes(written[1], buffer.getvalue())
    atomic_write_bytes(written[2], _png_bytes(cv2.cvtColor(panel, cv2.COLOR_RGB2BGR)))
    if intrinsics is not None:
        points, colors = depth_to_points(pred, intrinsics, rgb)
        written.append(write_ply(out_dir / f"{stem}.ply", points, colors))
    return written


def predict_files(
    ckpt_path: str | None,
    rgb: str | None,
    depth: str | None,
    out_dir: str,
    mask: str | None = None,
    gt: str | None = None,
    depth_scale: float = 1000.0,
    intrinsics: str | Sequence[float] | None = None,
    intrinsics_size: Sequence[int] | None = None,
    image_size: Sequence[int] | None = None,
    device: str = "cpu",
    batch_size: int = 1,
    keep_valid: bool = False,
    skip_bad: bool = False,
) -> dict[str, int]:
    """``predict.py``: complete every frame named by ``rgb``/``depth`` and write its outputs to ``out_dir``.

    Everything is checked first — the settings, the checkpoint, every frame's files and, with
    intrinsics, their fit to every frame — so that a bad input stops the run before anything is
    written; frames unlike the training data are warned about then (:class:`DomainWatch`); with
    ``skip_bad`` a bad frame is reported (one warning line naming its file) and left out instead,
    and only a folder without one good frame stops the run. Frames are read, completed and
    written ``batch_size`` at a time, so memory does not grow with their number. See
    :func:`pair_frame_files` for folders / globs, :meth:`DepthCompleter.complete_batch` for
    ``keep_valid`` and :func:`write_frame_outputs` for the files. Returns ``{"frames": written,
    "skipped": bad frames left out}``.
    """
    for key, value in (("ckpt_path", ckpt_path), ("rgb", rgb), ("depth", depth)):
        if value is None:
            raise UserInputError(f"{key}= is required: python predict.py ckpt_path=CKPT rgb=RGB depth=DEPTH [out_dir=DIR]")
    if isinstance(depth_scale, bool) or not isinstance(depth_scale, (int, float)) or not depth_scale > 0:
        raise UserInputError(f"depth_scale must be > 0 (depth PNG units per metre, 1000 = millimetres), got {depth_scale!r}")
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise UserInputError(f"batch_size must be an integer >= 1, got {batch_size!r}")
    camera = None if intrinsics is None else parse_intrinsics(intrinsics, intrinsics_size)
    frames = pair_frame_files(rgb, depth, mask, gt)
    stems = [frame.stem for frame in frames]
    if len(set(stems)) != len(stems):
        duplicate = next(stem for stem in stems if stems.count(stem) > 1)
        raise UserInputError(f"rgb={rgb}: two frames are named {duplicate!r}; their outputs would overwrite each other")
    completer = DepthCompleter.from_checkpoint(ckpt_path, device=device, image_size=image_size)
    watch = DomainWatch(completer.domain)
    good = []
    for files in frames:
        try:
            frame = read_frame(completer, files, depth_scale)
            if camera is not None:
                camera.for_size(frame.depth.shape)
        except USER_ERRORS as error:
            if not skip_bad:
                raise
            log.warning("skipped frame %s: %s", files.stem, error)
            continue
        watch.check(frame.depth, str(files.depth))
        good.append(files)
    if not good:
        raise UserInputError(f"rgb={rgb}: none of the {len(frames)} frame(s) could be read (see the warnings above)")
    skipped, frames = len(frames) - len(good), good

    from rich.progress import Progress

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with Progress(transient=True) as progress:
        task = progress.add_task("completing depth", total=len(frames))
        for start in range(0, len(frames), int(batch_size)):
            batch = [read_frame(completer, files, depth_scale) for files in frames[start : start + int(batch_size)]]
            masks = None if batch[0].mask is None else [f.mask for f in batch]
            preds = completer.complete_batch([f.rgb for f in batch], [f.depth for f in batch], masks, keep_valid)
            for frame, pred in zip(batch, preds):
                matrix = None if camera is None else camera.for_size(pred.shape)
                panel = depth_panel(frame.rgb, frame.depth, pred, frame.gt)
                write_frame_outputs(out, frame.files.stem, frame.rgb, pred, panel, matrix)
            progress.advance(task, len(batch))
    log.info("completed %d frame(s) at %dx%d%s; outputs in %s", len(frames), *completer.image_size[::-1],
             f", skipped {skipped} bad one(s)" if skipped else "", out)
    return {"frames": len(frames), "skipped": skipped}


CLEARGRASP_CHECK_FRAME = ("000000080-transparent-rgb-img.jpg", "000000080-transparent-depth-img.exr")
"""The frame of the shared ClearGrasp sample (``real-val/d435/``) that ``export.py`` checks on by default."""


def _parity_inputs(
    completer: DepthCompleter, rgb: str | None, depth: str | None, depth_scale: float, shared_data: str | None
) -> tuple[torch.Tensor, torch.Tensor, str]:
    """The network inputs of the parity check and where they came from.

    ``rgb``/``depth`` files when given; else the shared ClearGrasp frame when ``shared_data``
    holds it; else a synthetic tabletop sample at the working size.
    """
    if (rgb is None) != (depth is None):
        raise UserInputError("give both check.rgb= and check.depth= (or neither, for the default frame)")
    if rgb is None and shared_data is not None:
        folder = Path(shared_data).resolve() / "cleargrasp-sample" / "real-val" / "d435"
        if all((folder / name).is_file() for name in CLEARGRASP_CHECK_FRAME):
            rgb, depth = (str(folder / name) for name in CLEARGRASP_CHECK_FRAME)
    if rgb is not None:
        frame = read_frame(completer, FrameFiles(Path(rgb).stem, Path(rgb), Path(depth)), depth_scale)
        rgb_t, depth_t, _ = completer.network_inputs([frame.rgb], [frame.depth])
        return rgb_t, depth_t, f"{rgb} + {depth}"
    from htmnet.data.synthetic import SyntheticTabletopDataset

    sample = SyntheticTabletopDataset(
        1, completer.image_size, split="test", depth_min=completer.depth_min, depth_max=completer.depth_max
    )[0]
    return sample["rgb"][None], sample["depth"][None], f"synthetic sample {sample['name']}"


def export_checkpoint(
    ckpt_path: str | None,
    output: str | None = None,
    height: int | None = None,
    width: int | None = None,
    dynamic: bool = False,
    optimize: bool = True,
    check_rgb: str | None = None,
    check_depth: str | None = None,
    depth_scale: float = 1000.0,
    tolerance: float = 1e-3,
    shared_data: str | None = None,
) -> dict[str, float]:
    """``export.py``: the checkpoint's network as ONNX, checked against PyTorch through onnxruntime.

    Args:
        ckpt_path: the ``.ckpt``; ``output`` defaults to it with the suffix ``.onnx``.
        height, width: the fixed input size (default: the trained ``data.image_size``).
        dynamic: a free batch dimension (checked with a batch of two: the frame and its mirror).
        optimize: run onnxscript's graph optimiser (see :meth:`DepthCompleter.export_onnx`).
        check_rgb, check_depth, depth_scale, shared_data: the parity frame (see :func:`_parity_inputs`).
        tolerance: the largest acceptable ``|PyTorch - onnxruntime|``, metres.

    Returns ``{"max_abs_diff_m": ...}``; a difference above ``tolerance`` removes the file and raises.
    """
    if ckpt_path is None:
        raise UserInputError("ckpt_path= is required: python export.py ckpt_path=CKPT [output=MODEL.onnx]")
    if (height is None) != (width is None):
        raise UserInputError(f"give both height= and width= (or neither, for the trained size), got height={height} width={width}")
    image_size = None if height is None else (int(height), int(width))
    completer = DepthCompleter.from_checkpoint(ckpt_path, device="cpu", image_size=image_size)
    completer.aspect = "stretch"  # the graph has one fixed input size: the parity frame is brought to it
    output_path = Path(output) if output is not None else Path(ckpt_path).with_suffix(".onnx")
    if not output_path.parent.is_dir():
        raise UserInputError(f"output={output_path}: folder {output_path.parent} does not exist")
    rgb_t, depth_t, source = _parity_inputs(completer, check_rgb, check_depth, depth_scale, shared_data)
    if dynamic:
        rgb_t, depth_t = torch.cat([rgb_t, rgb_t.flip(-1)]), torch.cat([depth_t, depth_t.flip(-1)])
    completer.export_onnx(output_path, dynamic_batch=dynamic, optimize=optimize)
    difference = completer.onnx_max_abs_difference(output_path, rgb_t, depth_t)
    height, width = completer.image_size
    print(
        f"exported {output_path} ({'batch B' if dynamic else 'batch 1'} x {height}x{width}); "
        f"parity on {source}: max |PyTorch - onnxruntime| = {difference:.3g} m"
    )
    if not difference <= tolerance:
        output_path.unlink()
        raise RuntimeError(
            f"ONNX export of {ckpt_path} differs from PyTorch by {difference:.3g} m > tolerance {tolerance:g} m; "
            f"{output_path} was removed"
        )
    return {"max_abs_diff_m": difference}
