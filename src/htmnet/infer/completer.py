"""Using a trained model: complete the depth of camera frames given as numpy arrays.

* :class:`DepthCompleter` (``htmnet.load(ckpt_path)``) takes one frame as numpy arrays —
  ``(H, W, 3)`` uint8 RGB and ``(H, W)`` float depth in metres, any resolution — and returns the
  completed ``(H, W)`` float32 depth in metres at that same resolution.
* :meth:`DepthCompleter.stream` completes an iterable of :class:`htmnet.infer.frames.CameraFrame`
  (a RealSense camera or recording, :mod:`htmnet.infer.realsense`) frame by frame, as it comes;
  ``predict.py camera=`` / ``recording=`` is :func:`htmnet.infer.stream.predict_stream`.
* ``predict.py`` on files is :mod:`htmnet.infer.frame_files`; ``export.py`` is
  :mod:`htmnet.infer.onnx_export`.

The network is the checkpoint's own (:func:`htmnet.models.checkpoint.load_network`, no
LightningModule). It runs at the checkpoint's working size ``data.image_size`` (overridable) and
sees its input prepared as in training (:func:`htmnet.data.preprocess.prepare_frame`): RGB resized
bilinearly, depth and mask by nearest neighbour, and depth that is NaN, Inf, <= 0 or outside the
training range ``[data.depth_min, data.depth_max]`` set to 0, "no reading". No reading is
dropped for its range: a valid reading outside the training range is returned as it is, for
every network (:func:`htmnet.data.preprocess.out_of_range_readings`), and so is a reading the
network leaves out as far beyond the frame's table (``model.far_ratio``,
:class:`htmnet.models.SensorMergeNet`, point 6), compared at the native resolution. How a frame of
another aspect ratio reaches the working size follows the checkpoint's ``data.aspect``:

* ``stretch`` (the file datasets, whose loaders stretch every frame to ``image_size`` in
  training): the frame is stretched to ``image_size``.
* ``keep`` (the built-in scenes, rendered unstretched with a focal length of about one image
  width): the frame is resized by its short side to the short side of ``image_size``, the long
  side rounded to a multiple of 16 (:func:`htmnet.data.preprocess.working_size`). Objects keep
  their shape and their size in pixels per metre: a 1280x720 frame runs at 96x176 and a 640x480 one at 96x128 for a
  96x128 model.

The completed depth is resized back to the input size bilinearly. For a network with a
``completion_and_trust`` method (:class:`htmnet.models.SensorMergeNet`, the default job's) the
completion and its trust in the reading are resized back and blended with the frame's own
readings at the native resolution; ``complete(..., return_trust=True)`` returns that trust too
(a :class:`Completion`): per pixel, the probability that the sensor's reading is right.

Bad input is refused with :class:`htmnet.core.errors.UserInputError` naming the array or file:
a wrong shape or dtype (an integer depth map is raw sensor units, not metres), RGB and depth of
different sizes, and depth with no usable reading (all zero, all NaN, or nothing inside the
model's depth range — usually a unit mistake).
"""
from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn

from htmnet.core.device import resolve_device
from htmnet.core.errors import ArgumentError, UserInputError
from htmnet.data.preprocess import (
    ASPECTS,
    network_batch,
    prepare_frame,
    valid_depth,
)
from htmnet.infer.domain import DomainWatch, TrainingDomain, network_readings
from htmnet.infer.frames import CameraFrame, CompletedFrame
from htmnet.models.checkpoint import load_network
from htmnet.models.sensor_merge import MERGE_RULES, check_merge_rule
from htmnet.pretrained import PRETRAINED


@dataclasses.dataclass(frozen=True)
class Completion:
    """One completed frame at its native resolution (``complete(..., return_trust=True)``).

    Attributes:
        depth: ``(H, W)`` float32 completed depth, metres.
        trust: ``(H, W)`` float32 in [0, 1]: where the sensor has a reading inside the trained
            range, the network's probability that the reading is right (within the sensor's
            noise of the true surface, :func:`htmnet.train.losses.trust_target`), which is the
            weight the output gives it; 0 where there is no reading; 1 where a reading outside
            the trained range, or one the network leaves out as far (:class:`htmnet.models.SensorMergeNet`,
            point 6), is returned as it is (not judged). ``None`` for a network without
            a trust (``model=htmnet``).
        completion: ``(H, W)`` float32, metres: the network's completion alone, before the
            readings are merged back by the trust (a reading outside the trained range, or a far
            one, is passed through, as in ``depth``); what the output would be with a trust of 0 everywhere.
            ``None`` for a network without a trust, whose ``depth`` is its completion.
    """

    depth: np.ndarray
    trust: np.ndarray | None
    completion: np.ndarray | None = None


class DepthCompleter:
    """A trained depth-completion network that takes and returns numpy frames.

    Args:
        net: ``forward(rgb (B,3,h,w) [0,1], depth (B,1,h,w) metres, mask=None) -> (B,1,h,w)``.
        image_size: the working size ``(h, w)`` every frame is resized to for the network.
        depth_min, depth_max: the depth range the network was trained on, metres; readings
            outside it are given to the network as 0 (no reading), as in training, and returned
            as they are.
        device: ``"cpu"``, ``"cuda"``, ``"cuda:N"`` or ``"auto"``.
        aspect: ``"stretch"`` or ``"keep"``, how a frame is brought to the working size (see
            :func:`htmnet.data.preprocess.working_size`).
        trained_data: the ``data`` config the network was trained on (kept as
            :attr:`trained_data`; :meth:`from_checkpoint` gives the checkpoint's), or ``None``.
        merge: ``"blend"`` or ``"select"``, how a network with a trust merges the frame's
            readings with its completion (:class:`htmnet.models.SensorMergeNet`, point 5);
            ``None``: the network's own rule.
    """

    def __init__(
        self,
        net: nn.Module,
        image_size: Sequence[int],
        depth_min: float,
        depth_max: float,
        device: str | torch.device = "cpu",
        aspect: str = "stretch",
        trained_data: dict | None = None,
        merge: str | None = None,
    ) -> None:
        self.merge = check_merge_rule(getattr(net, "merge", MERGE_RULES[0]) if merge is None else merge)
        self.far_ratio = getattr(net, "far_ratio", None)
        if aspect not in ASPECTS:
            raise UserInputError(f"aspect must be one of {ASPECTS}, got {aspect!r}")
        if len(image_size) != 2 or min(int(s) for s in image_size) < 1:
            raise UserInputError(f"image_size must be [H, W] in pixels, got {list(image_size)}")
        if not 0 <= depth_min < depth_max:
            raise UserInputError(f"need 0 <= depth_min < depth_max, got {depth_min} and {depth_max}")
        self.device = resolve_device(device)
        self.net = net.to(self.device).eval()
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.depth_min = float(depth_min)
        self.depth_max = float(depth_max)
        self.aspect = aspect
        self.trained_data = trained_data
        self.domain = TrainingDomain(self.image_size, self.depth_min, self.depth_max, aspect=aspect,
                                     far_ratio=self.far_ratio)

    @classmethod
    def from_checkpoint(
        cls,
        ckpt_path: str | Path,
        device: str | torch.device = "cpu",
        image_size: Sequence[int] | None = None,
        backend: str = "torch",
        merge: str | None = None,
    ) -> DepthCompleter:
        """The network of a ``train.py`` checkpoint (:func:`htmnet.models.checkpoint.load_network`);
        working size, depth range and aspect rule from its stored data settings (the working size
        from a packed model's ``inference.image_size`` where it has one).

        Args:
            ckpt_path: the ``.ckpt`` file.
            device: where the network runs.
            image_size: ``(h, w)`` to run at instead of the packed model's ``inference.image_size``
                or the trained ``data.image_size``.
            backend: ``"torch"``, or ``"onnxruntime"`` (CPU only): the same network exported to
                ONNX and run by ONNX Runtime (:class:`htmnet.infer.onnx_runtime.OnnxRuntimeNet`).
            merge: ``"blend"`` or ``"select"`` instead of the checkpoint's ``model.merge``.
        """
        if backend not in BACKENDS:
            raise ArgumentError(f"{{backend}} must be one of {', '.join(BACKENDS)}, got {backend!r}", "backend")
        device = resolve_device(device)
        if backend == "onnxruntime" and device.type != "cpu":
            raise ArgumentError(f"{{backend}}=onnxruntime runs on the CPU; use device=cpu, not {device}", "backend")
        stored = load_network(ckpt_path, map_location=device)
        data = stored.data
        if image_size is None:
            image_size = stored.inference.get("image_size")
        needed = ("depth_min", "depth_max") + (("image_size",) if image_size is None else ())
        missing = [key for key in needed if key not in data]
        if missing:
            raise UserInputError(
                f"{ckpt_path}: the config stored in the checkpoint has no data.{missing[0]}; "
                "use a checkpoint written by `python train.py`"
            )
        net = stored.net
        if backend == "onnxruntime":
            from htmnet.infer.onnx_runtime import onnxruntime_network

            net = onnxruntime_network(net)
        return cls(
            net,
            image_size=image_size if image_size is not None else data["image_size"],
            depth_min=data["depth_min"],
            depth_max=data["depth_max"],
            device=device,
            aspect=data.get("aspect", "stretch"),
            trained_data=dict(data),
            merge=merge,
        )

    @property
    def has_trust(self) -> bool:
        """Whether the network gives a trust in the reading (``completion_and_trust``)."""
        return hasattr(self.net, "completion_and_trust")

    def warm_up(self, size_hw: Sequence[int]) -> None:
        """Complete one made-up frame of ``size_hw`` (a tilted plane with a hole), so that the first
        real frame does not wait for what a first call sets up (memory, the ONNX Runtime graph)."""
        height, width = int(size_hw[0]), int(size_hw[1])
        rows = np.linspace(0.25, 0.75, height, dtype=np.float32)[:, None]
        depth = np.broadcast_to(self.depth_min + (self.depth_max - self.depth_min) * rows, (height, width)).copy()
        depth[: height // 4, : width // 4] = 0
        rgb = np.broadcast_to(np.linspace(0, 255, width).astype(np.uint8)[None, :, None], (height, width, 3))
        self.complete(rgb, depth)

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
        depth = finite_float32(depth, finite)  # a new contiguous array, as OpenCV needs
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
            raise UserInputError(
                f"{mask_name}: the mask must be {_wxh(depth.shape)} like the depth, got {_describe(mask)}"
            )
        return rgb, depth, np.ascontiguousarray(mask != 0)

    def network_inputs(
        self,
        rgbs: Sequence[np.ndarray],
        depths: Sequence[np.ndarray],
        masks: Sequence[np.ndarray] | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Checked frames of one size -> the network's ``(rgb, depth, mask)`` batch at their working size."""
        inputs = [
            prepare_frame(rgb, depth, self.image_size, self.depth_min, self.depth_max, aspect=self.aspect, mask=mask)
            for rgb, depth, mask in zip(rgbs, depths, masks or [None] * len(rgbs))
        ]
        rgb_t, depth_t, mask_t = network_batch(inputs)
        return rgb_t.to(self.device), depth_t.to(self.device), None if mask_t is None else mask_t.to(self.device)

    @torch.inference_mode()
    def complete_batch(
        self,
        rgbs: Sequence[np.ndarray],
        depths: Sequence[np.ndarray],
        masks: Sequence[np.ndarray] | None = None,
        keep_valid: bool = False,
        return_trust: bool = False,
    ) -> list[np.ndarray] | list[Completion]:
        """Complete several frames in one forward pass; each may have its own resolution.

        Args:
            rgbs: ``(H_i, W_i, 3)`` uint8 RGB images.
            depths: ``(H_i, W_i)`` float depth in metres (0 / NaN = no reading).
            masks: optional ``(H_i, W_i)`` object masks (bool or 0/1), one per frame.
            keep_valid: return the sensor's reading where it has one and (with masks) outside
                the object mask, the network's depth elsewhere (:func:`keep_valid_readings`).
            return_trust: return a :class:`Completion` (depth and trust) per frame.

        Returns:
            one ``(H_i, W_i)`` float32 completed depth in metres per frame (a :class:`Completion`
            with ``return_trust``). A reading outside the trained range is returned as it is.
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
            return [self.complete(*frame, keep_valid=keep_valid, return_trust=return_trust)
                    for frame in zip(rgbs, depths, masks or [None] * len(rgbs))]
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
            trusts = [None] * len(checked)
        else:
            completion, trust = split(rgb_t, depth_t, mask_t)
            completed, trusts = self._to_native(completion, checked), self._to_native(trust, checked)
        results = []
        for (_, depth, mask), pred, trust in zip(checked, completed, trusts):
            # each map is a new array at the native size (or the network's own output): changed in place,
            # the frame's readings compared with the range once
            # in the range and not far (SensorMergeNet, point 6), judged at the native resolution
            valid = network_readings(depth, self.depth_min, self.depth_max, self.far_ratio)
            passed = (depth > 0) & ~valid  # out of the range (finite) or far: never seen, never changed
            completion = None
            if trust is not None:
                if return_trust:
                    completion = pred.copy()
                    np.copyto(completion, depth, where=passed)
                # the completion and the trust in the reading, resized back, blended with the frame's
                # own readings at its native resolution
                np.copyto(trust, np.float32(0), where=~valid)  # no trust where there is no reading in the range
                pred = (select_reading if self.merge == "select" else blend_reading)(pred, trust, depth)
                np.copyto(trust, np.float32(1), where=passed)
            np.copyto(pred, depth, where=passed)
            if keep_valid:
                pred = keep_valid_readings(depth, pred, mask)
            results.append(Completion(pred, trust, completion) if return_trust else pred)
        return results

    @staticmethod
    def _to_native(maps: torch.Tensor, checked) -> list[np.ndarray]:
        """(B, 1, h, w) network maps -> one float32 array per frame at its own size (bilinear)."""
        maps = maps[:, 0].float().cpu().numpy()
        return [
            cv2.resize(m, (c[1].shape[1], c[1].shape[0]), interpolation=cv2.INTER_LINEAR)
            if m.shape != c[1].shape
            else m
            for m, c in zip(maps, checked)
        ]

    def complete(
        self, rgb: np.ndarray, depth: np.ndarray, mask: np.ndarray | None = None, keep_valid: bool = False,
        return_trust: bool = False,
    ) -> np.ndarray | Completion:
        """Complete one frame: ``(H, W, 3)`` uint8 RGB + ``(H, W)`` metres -> ``(H, W)`` float32 metres
        (with ``return_trust``, a :class:`Completion`: the depth and the trust in each reading)."""
        return self.complete_batch([rgb], [depth], None if mask is None else [mask], keep_valid, return_trust)[0]

    def complete_frame(
        self, frame: CameraFrame, mask: np.ndarray | None = None, keep_valid: bool = False
    ) -> CompletedFrame:
        """Complete one :class:`~htmnet.infer.frames.CameraFrame` (``mask``: an object mask of its size)."""
        completion = self.complete(frame.rgb, frame.depth, mask, keep_valid, return_trust=True)
        return CompletedFrame(
            rgb=frame.rgb,
            raw=finite_float32(frame.depth, np.isfinite(frame.depth)),
            completed=completion.depth,
            intrinsics=frame.intrinsics,
            timestamp_ms=frame.timestamp_ms,
            number=frame.number,
            trust=completion.trust,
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


def finite_float32(depth: np.ndarray, finite: np.ndarray) -> np.ndarray:
    """``depth`` as a new float32 array, 0 where ``finite`` (``np.isfinite(depth)``) is False; a
    plain copy when every value is finite, as a camera's are (one full-size pass instead of two)."""
    return depth.astype(np.float32) if finite.all() else np.where(finite, depth, 0).astype(np.float32)


def blend_reading(completed: np.ndarray, trust: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """:meth:`htmnet.models.SensorMergeNet.merge_reading` on float32 numpy maps, ``completed``
    overwritten: ``trust * depth + (1 - trust) * completed``, the same float32 operations in the same
    order (the same bits). ``trust`` must be 0 where ``depth`` holds no reading, which gives
    ``completed`` there, as the network's ``where`` does."""
    weighted = trust * depth
    kept = np.subtract(np.float32(1), trust)
    np.multiply(kept, completed, out=completed)
    return np.add(weighted, completed, out=completed)


def select_reading(completed: np.ndarray, trust: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """:meth:`htmnet.models.SensorMergeNet.select_reading` on float32 numpy maps, ``completed``
    overwritten: ``depth`` where ``trust > 0.5``, ``completed`` elsewhere (``trust`` is 0 where
    ``depth`` holds no reading, as for :func:`blend_reading`)."""
    np.copyto(completed, depth, where=trust > 0.5)
    return completed


def keep_valid_readings(raw: np.ndarray, completed: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """The sensor's ``raw`` depth where it has a reading (> 0) and lies outside the object ``mask``
    (when given), ``completed`` elsewhere: completion only fills holes and the objects."""
    keep = raw > 0
    if mask is not None:
        keep &= ~mask.astype(bool)
    return np.where(keep, raw, completed).astype(np.float32)


def load(ckpt_path: str | Path = PRETRAINED, device: str | torch.device = "cpu",
         image_size: Sequence[int] | None = None, backend: str = "torch", merge: str | None = None) -> DepthCompleter:
    """The :class:`DepthCompleter` of a ``train.py`` checkpoint (``htmnet.load("best.ckpt").complete(rgb, depth)``),
    of a packed model's ``.safetensors``, or, without a path, of the pretrained model that ships
    with htmnet (:mod:`htmnet.pretrained`); ``backend``, ``merge``: :meth:`DepthCompleter.from_checkpoint`."""
    return DepthCompleter.from_checkpoint(ckpt_path, device=device, image_size=image_size, backend=backend,
                                          merge=merge)


BACKENDS = ("torch", "onnxruntime")
"""What runs the network: PyTorch, or ONNX Runtime on the graph ``export.py`` writes."""
MIN_FRAME_SIDE = 8
"""The smallest frame side (pixels) :meth:`DepthCompleter.check_frame` accepts."""


def _describe(array) -> str:
    return f"{array.dtype} array of shape {array.shape}" if isinstance(array, np.ndarray) else type(array).__name__


def _is_float(array) -> bool:
    return isinstance(array, np.ndarray) and np.issubdtype(array.dtype, np.floating)


def _wxh(shape: Sequence[int]) -> str:
    return f"{shape[1]}x{shape[0]}"

