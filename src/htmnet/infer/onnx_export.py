"""``export.py``: a checkpoint's network as ONNX, checked against PyTorch through onnxruntime.

* :func:`export_onnx` writes a :class:`~htmnet.infer.completer.DepthCompleter`'s network at its
  working size as one ``.onnx`` file (``rgb``, ``depth`` -> ``depth_completed``, fixed h and w,
  optionally a free batch size), through :func:`export_graph`, which ``backend=onnxruntime``
  (:mod:`htmnet.infer.onnx_runtime`) uses too;
* :func:`onnx_max_abs_difference` is the parity check: the largest ``|PyTorch - onnxruntime|``
  of the completed depth on the same network inputs;
* :func:`export_checkpoint` is ``export.py``: export, then the parity check on a real frame
  (given, else the shared ClearGrasp one) or a synthetic sample; above the tolerance the file is
  removed.
"""
from __future__ import annotations

import contextlib
import importlib.util
import io
import logging
import math
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import torch
from torch import nn

from htmnet.core.errors import ArgumentError, UserInputError
from htmnet.core.files import atomic_path
from htmnet.data.preprocess import out_of_range_readings, valid_depth
from htmnet.infer.completer import DepthCompleter
from htmnet.infer.frame_files import FrameFiles, check_depth_scale, read_frame
from htmnet.models.sensor_merge import output_depth

log = logging.getLogger("htmnet")

EXPORT_PACKAGES = ("onnx", "onnxscript", "onnxruntime")
"""What torch's ONNX exporter and the parity check import: the ``export`` extra."""


def check_export_packages() -> None:
    """Refuse, in one line, to export where the ``export`` extra is not installed."""
    missing = [name for name in EXPORT_PACKAGES if importlib.util.find_spec(name) is None]
    if missing:
        raise UserInputError(f"ONNX export needs {', '.join(missing)}: pip install -e \".[export]\" (dev includes it)")


class RgbDepthGraph(nn.Module):
    """The network as ``(rgb, depth) -> depth``, without the optional mask: what is exported.

    The range handling is inside: ``depth`` is the sensor's at the working size (NaN, Inf,
    <= 0: no reading); what lies outside ``[depth_min, depth_max]`` (by default no finite
    reading: the inputs are already prepared) reaches the network as 0, as in training, and
    comes out as it went in
    (:func:`htmnet.data.preprocess.out_of_range_readings`). The output is the depth alone, also
    for a network that returns more (:func:`htmnet.models.sensor_merge.output_depth`).
    """

    def __init__(self, net: nn.Module, depth_min: float = 0.0, depth_max: float = math.inf) -> None:
        super().__init__()
        self.net = net
        self.depth_min = float(depth_min)
        self.depth_max = float(depth_max)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        inside = torch.where(valid_depth(depth, self.depth_min, self.depth_max), depth, torch.zeros_like(depth))
        completed = output_depth(self.net(rgb, inside))
        return torch.where(out_of_range_readings(depth, self.depth_min, self.depth_max), depth, completed)

    @classmethod
    def of(cls, completer: DepthCompleter) -> RgbDepthGraph:
        """The graph of ``completer``'s network and trained depth range."""
        return cls(completer.net, completer.depth_min, completer.depth_max).eval()


def export_onnx(
    completer: DepthCompleter, path: str | Path, dynamic_batch: bool = False, optimize: bool = True
) -> Path:
    """Export ``completer``'s network at its working size to ONNX: inputs ``rgb``, ``depth``; output
    ``depth_completed`` (:func:`export_graph`)."""
    if completer.device.type != "cpu":
        raise UserInputError(
            f"ONNX export runs on the CPU; build the DepthCompleter with device='cpu', not {completer.device}"
        )
    return export_graph(
        RgbDepthGraph.of(completer), path, completer.image_size, ("depth_completed",), dynamic_batch, optimize
    )


def export_graph(
    graph: nn.Module,
    path: str | Path,
    size_hw: tuple[int, int],
    output_names: tuple[str, ...],
    dynamic_batch: bool = False,
    optimize: bool = True,
) -> Path:
    """Export ``graph(rgb, depth)`` (a CPU network's graph, e.g. :class:`RgbDepthGraph`) at ``size_hw`` to ONNX.

    The graph takes the network's tensors (``rgb`` (B,3,h,w) in [0, 1], ``depth`` (B,1,h,w)
    metres, resized as :meth:`DepthCompleter.network_inputs` does) without the optional mask;
    readings outside the trained range come out as they are (:class:`RgbDepthGraph`). ``h, w``
    are fixed: the Mamba scan's reduction depth follows the token count. With
    ``dynamic_batch`` the batch size B is free, else it is 1. ``optimize`` runs onnxscript's
    graph optimiser (constant folding, fewer nodes; it takes most of the export time). The
    file, weights inside it, appears whole or not at all (:func:`htmnet.core.files.atomic_path`).
    """
    height, width = size_hw
    batch = 2 if dynamic_batch else 1
    example = (torch.rand(batch, 3, height, width), torch.rand(batch, 1, height, width) + 0.5)
    dynamic_shapes = None
    if dynamic_batch:
        batch_dim = torch.export.Dim("batch", min=1)
        dynamic_shapes = {"rgb": {0: batch_dim}, "depth": {0: batch_dim}}
    with atomic_path(path, keep_suffix=True) as tmp, _quiet_exporter():
        torch.onnx.export(
            graph.eval(),
            example,
            str(tmp),
            dynamo=True,
            input_names=["rgb", "depth"],
            output_names=list(output_names),
            dynamic_shapes=dynamic_shapes,
            external_data=False,
            optimize=optimize,
        )
    return Path(path)


@torch.inference_mode()
def onnx_max_abs_difference(
    completer: DepthCompleter, onnx_path: str | Path, rgb: torch.Tensor, depth: torch.Tensor
) -> float:
    """Largest ``|PyTorch - onnxruntime|`` of the completed depth (metres) on the network inputs given."""
    import onnxruntime

    options = onnxruntime.SessionOptions()
    options.log_severity_level = 3  # errors only: not the constant-folding notes on unoptimised graphs
    session = onnxruntime.InferenceSession(str(onnx_path), options, providers=["CPUExecutionProvider"])
    (onnx_pred,) = session.run(None, {"rgb": rgb.cpu().numpy(), "depth": depth.cpu().numpy()})
    torch_pred = RgbDepthGraph.of(completer)(rgb.to(completer.device), depth.to(completer.device)).float().cpu().numpy()
    return float(np.abs(onnx_pred - torch_pred).max())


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


CLEARGRASP_CHECK_FRAME = ("000000080-transparent-rgb-img.jpg", "000000080-transparent-depth-img.exr")
"""The frame of the shared ClearGrasp sample (``real-val/d435/``) that ``export.py`` checks on by default."""


def _parity_inputs(
    completer: DepthCompleter, rgb: str | None, depth: str | None, depth_scale: float, shared_data: str | None
) -> tuple[torch.Tensor, torch.Tensor, str]:
    """The network inputs of the parity check and where they came from.

    ``rgb``/``depth`` files when given (both or neither); else the shared ClearGrasp frame when
    ``shared_data`` holds it; else a synthetic tabletop sample at the working size.
    """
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
        optimize: run onnxscript's graph optimiser (see :func:`export_onnx`).
        check_rgb, check_depth, depth_scale, shared_data: the parity frame (see :func:`_parity_inputs`).
        tolerance: the largest acceptable ``|PyTorch - onnxruntime|``, metres.

    Returns ``{"max_abs_diff_m": ...}``; a difference above ``tolerance`` removes the file and raises.
    """
    if ckpt_path is None:
        raise UserInputError("ckpt_path= is required: python export.py ckpt_path=CKPT [output=MODEL.onnx]")
    check_export_packages()
    if (height is None) != (width is None):
        raise UserInputError(
            f"give both height= and width= (or neither, for the trained size), got height={height} width={width}"
        )
    if (check_rgb is None) != (check_depth is None):
        raise ArgumentError(
            "give both {check_rgb}= and {check_depth}= (or neither, for the default frame)", "check_rgb", "check_depth"
        )
    check_depth_scale(depth_scale)
    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float)) or not tolerance >= 0:
        raise ArgumentError(f"{{tolerance}} must be a number of metres >= 0, got {tolerance!r}", "tolerance")
    image_size = None if height is None else (int(height), int(width))
    completer = DepthCompleter.from_checkpoint(ckpt_path, device="cpu", image_size=image_size)
    completer.aspect = "stretch"  # the graph has one fixed input size: the parity frame is brought to it
    output_path = Path(output) if output is not None else Path(ckpt_path).with_suffix(".onnx")
    if not output_path.parent.is_dir():
        raise UserInputError(f"output={output_path}: folder {output_path.parent} does not exist")
    rgb_t, depth_t, source = _parity_inputs(completer, check_rgb, check_depth, depth_scale, shared_data)
    if dynamic:
        rgb_t, depth_t = torch.cat([rgb_t, rgb_t.flip(-1)]), torch.cat([depth_t, depth_t.flip(-1)])
    export_onnx(completer, output_path, dynamic_batch=dynamic, optimize=optimize)
    difference = onnx_max_abs_difference(completer, output_path, rgb_t, depth_t)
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
