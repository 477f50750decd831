"""``backend=onnxruntime``: a checkpoint's network run by ONNX Runtime on the CPU instead of PyTorch.

The graph is ``export.py``'s (:func:`htmnet.infer.onnx_export.export_graph`), exported from the
very network the checkpoint holds, with a free batch size, when the first input of a working size
comes (an ONNX graph's h and w are fixed: the Mamba scan's reduction depth follows the token
count); ``predict.py`` brings that first input itself before the first frame
(:meth:`~htmnet.infer.completer.DepthCompleter.warm_up`). Before the graph is used, its output on
that input is compared with PyTorch's: a difference above :data:`PARITY_TOLERANCE_M` is an error.
For a network with a trust in the reading (:class:`htmnet.models.SensorMergeNet`) the graph
returns the completion and the trust, so the completer blends them with the reading at the
frame's resolution as it does with PyTorch. The graph files live in a temporary folder for the
life of the network.

Why: on the 2-core AVX2 CPU the default job's network runs markedly faster under ONNX Runtime
(the figures, measured in one process, are in docs/camera-loop.md). The export costs tens of
seconds at start-up there.
"""
from __future__ import annotations

import logging
import tempfile
from pathlib import Path

import numpy as np
import torch
from torch import nn

from htmnet.infer.onnx_export import RgbDepthGraph, check_export_packages, export_graph
from htmnet.models.sensor_merge import sensor_readings

log = logging.getLogger("htmnet")

PARITY_TOLERANCE_M = 1e-3
"""The largest ``|PyTorch - onnxruntime|`` (metres, and of the trust in [0, 1]) accepted at the check."""


class CompletionTrustGraph(nn.Module):
    """A :class:`~htmnet.models.SensorMergeNet` as ``(rgb, depth) -> (completion, trust)``, for ONNX export."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.net.completion_and_trust(rgb, depth)


class OnnxRuntimeNet(nn.Module):
    """``net``'s ``forward(rgb, depth, mask=None)`` run by ONNX Runtime (``mask`` is ignored, as
    by every network htmnet trains). ``net`` stays the PyTorch reference of the parity check."""

    OUTPUTS: tuple[str, ...] = ("depth_completed",)

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net.eval()
        self._folder = tempfile.TemporaryDirectory(prefix="htmnet-onnx-")
        self._sessions: dict[tuple[int, int], object] = {}

    def graph(self) -> nn.Module:
        return RgbDepthGraph(self.net)

    def reference(self, rgb: torch.Tensor, depth: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return (self.net(rgb, depth),)

    def run(self, rgb: torch.Tensor, depth: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """The graph's outputs on the network's inputs (the graph of their size, built at its first input)."""
        size = (int(rgb.shape[-2]), int(rgb.shape[-1]))
        session = self._sessions.get(size)
        if session is None:
            session = self._sessions[size] = self._build(size, rgb, depth)
        return tuple(torch.from_numpy(output) for output in session.run(None, _feeds(rgb, depth)))

    def _build(self, size: tuple[int, int], rgb: torch.Tensor, depth: torch.Tensor):
        import onnxruntime

        path = Path(self._folder.name) / f"network_{size[0]}x{size[1]}.onnx"
        with torch.inference_mode(False), torch.no_grad():  # the exporter traces; it refuses inference tensors
            # without onnxscript's optimiser: three times quicker to export; ONNX Runtime optimises the graph itself
            export_graph(self.graph(), path, size, self.OUTPUTS, dynamic_batch=True, optimize=False)
        options = onnxruntime.SessionOptions()
        options.log_severity_level = 3  # errors only
        options.intra_op_num_threads = torch.get_num_threads()  # the threads PyTorch would use (train.py's threads=)
        session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        got = session.run(None, _feeds(rgb, depth))
        expected = [output.float().numpy() for output in self.reference(rgb, depth)]
        difference = max(float(np.abs(a - b).max()) for a, b in zip(got, expected))
        if not difference <= PARITY_TOLERANCE_M:
            raise RuntimeError(
                f"backend=onnxruntime: the ONNX graph at {size[1]}x{size[0]} differs from PyTorch by {difference:.3g} "
                f"> {PARITY_TOLERANCE_M:g}; use backend=torch"
            )
        log.info("onnxruntime: graph at %dx%d built; max |PyTorch - onnxruntime| = %.3g on its first input",
                 size[1], size[0], difference)
        return session

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        return self.run(rgb, depth)[0]


class OnnxRuntimeTrustNet(OnnxRuntimeNet):
    """A network with ``completion_and_trust`` (:class:`~htmnet.models.SensorMergeNet`) run by ONNX Runtime."""

    OUTPUTS = ("completion", "trust")

    def graph(self) -> nn.Module:
        return CompletionTrustGraph(self.net)

    def reference(self, rgb: torch.Tensor, depth: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return self.net.completion_and_trust(rgb, depth)

    def completion_and_trust(self, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor | None = None):
        return self.run(rgb, depth)

    @property
    def merge(self) -> str:
        """The network's merge rule (:data:`htmnet.models.sensor_merge.MERGE_RULES`)."""
        return self.net.merge

    @property
    def far_ratio(self) -> float | None:
        """The network's cut of far readings (:class:`htmnet.models.SensorMergeNet`, point 6)."""
        return getattr(self.net, "far_ratio", None)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        completion, trust = self.run(rgb, depth)
        readings = sensor_readings(depth)
        return self.net.keep_far(self.net.merged(completion, trust, readings), readings)


def onnxruntime_network(net: nn.Module) -> OnnxRuntimeNet:
    """``net`` (on the CPU) run by ONNX Runtime; one line naming the ``export`` extra where it is missing."""
    check_export_packages()
    return (OnnxRuntimeTrustNet if hasattr(net, "completion_and_trust") else OnnxRuntimeNet)(net)


def _feeds(rgb: torch.Tensor, depth: torch.Tensor) -> dict[str, np.ndarray]:
    return {"rgb": np.ascontiguousarray(rgb.float().cpu().numpy()),
            "depth": np.ascontiguousarray(depth.float().cpu().numpy())}
