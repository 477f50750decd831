"""Size and speed of a depth-completion network, measured on the machine at hand.

The paper's fusion-methods table reports Param(M) and Throughput(img/s) at 320x240 on an
RTX 4090 (LWF 8.57M / 230 img/s, BF 11.31M / 286 img/s). :func:`benchmark` measures the same
two figures for any network ``forward(rgb, depth, mask) -> depth``, and around them what is
needed to judge them:

- FLOPs per image of one forward pass, counted by :class:`torch.utils.flop_counter.FlopCounterMode`
  (its convention: 2 FLOPs per multiply-accumulate of convolutions, matrix multiplies and
  attention; element-wise work such as norms, activations and the selective scan's recurrence is
  not counted), in total and per top-level sub-module (encoder / fusion / decoder). The CPU's
  fused attention kernel, which FlopCounterMode leaves out, is counted like the CUDA ones.
- Inference images/s: median over ``repeats`` timed batches after ``warmup`` untimed ones.
- The achieved GFLOP/s beside the same device's dense matrix-multiply GFLOP/s (2048x2048, in the
  benchmark's precision), measured in the same process: the distance to the hardware's limit.
- One training step (forward, backward, AdamW update) per batch, timed the same way.
- Peak memory of each phase: CUDA's ``max_memory_allocated``, or on the CPU the process's peak
  resident set size (Linux resets it per phase through ``/proc/self/clear_refs``; elsewhere the
  figure is the peak over the process's lifetime, and the record's ``memory.scope`` says which).

The network passed in is never modified: the benchmark works on copies.
"""
from __future__ import annotations

import copy
import functools
import platform
import resource
import statistics
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode, flop_registry, register_flop_formula

from htmnet.core.device import resolve_device
from htmnet.core.errors import ArgumentError
from htmnet.models.mamba import SCAN_BACKENDS
from htmnet.models.parameters import count_parameters
from htmnet.models.sensor_merge import output_depth
from htmnet.perf import allocator
from htmnet.perf.fold import fold_batch_norms
from htmnet.perf.window_attention import use_window_attention_sdpa

PRECISIONS = {"fp32": torch.float32, "bf16": torch.bfloat16}
# The speed levers `bench.levers=true` measures one by one, each row against the first: which
# memory format, compilation and precision a network runs fastest with on the device at hand.
LEVERS = {
    "fp32 eager": {},
    "fp32 channels_last": {"channels_last": True},
    "fp32 compile": {"compile": True},
    "fp32 channels_last + compile": {"channels_last": True, "compile": True},
    "fp32 fold_bn": {"fold_bn": True},
    "fp32 channels_last + fold_bn": {"channels_last": True, "fold_bn": True},
    "fp32 channels_last + fold_bn + fused_attention": {"channels_last": True, "fold_bn": True, "fused_attention": True},
    "bf16 eager": {"precision": "bf16"},
    "bf16 channels_last": {"precision": "bf16", "channels_last": True},
    "bf16 channels_last + fold_bn": {"precision": "bf16", "channels_last": True, "fold_bn": True},
    "bf16 channels_last + fold_bn + fused_attention": {
        "precision": "bf16",
        "channels_last": True,
        "fold_bn": True,
        "fused_attention": True,
    },
    "fp32 channels_last + fused_attention + frozen compile": {
        "channels_last": True,
        "fused_attention": True,
        "compile": True,
        "freeze": True,
    },
    "bf16 channels_last + fused_attention + frozen compile": {
        "precision": "bf16",
        "channels_last": True,
        "fused_attention": True,
        "compile": True,
        "freeze": True,
    },
    "bf16 channels_last + compile": {"precision": "bf16", "channels_last": True, "compile": True},
    "fp32 channels_last + reuse_freed_memory": {"channels_last": True, "reuse_freed_memory": True},
    "fp32 channels_last + fold_bn + fused_attention + reuse_freed_memory": {
        "channels_last": True,
        "fold_bn": True,
        "fused_attention": True,
        "reuse_freed_memory": True,
    },
    "bf16 channels_last + fold_bn + fused_attention + reuse_freed_memory": {
        "precision": "bf16",
        "channels_last": True,
        "fold_bn": True,
        "fused_attention": True,
        "reuse_freed_memory": True,
    },
}
EAGER_FP32 = {"precision": "fp32", "compile": False, "channels_last": False, "fold_bn": False, "fused_attention": False,
              "freeze": False, "reuse_freed_memory": False}
"""The lever keys of the first row, "fp32 eager"; every lever row changes some of them."""
MATMUL_SIZE = 2048
MATMUL_REPEATS = 5

# FlopCounterMode has formulas for the CUDA attention kernels only; the CPU's fused kernel, which
# F.scaled_dot_product_attention runs on the CPU (timm's Swin and Attention use it), would count
# 0 FLOPs. It computes the same two matrix products: count it with the same formula.
_CPU_ATTENTION = torch.ops.aten._scaled_dot_product_flash_attention_for_cpu
if _CPU_ATTENTION not in flop_registry:
    register_flop_formula(_CPU_ATTENTION, get_raw=True)(
        flop_registry[torch.ops.aten._scaled_dot_product_flash_attention]
    )


def device_name(device: torch.device) -> str:
    """A readable name of the device: the GPU's name, or the CPU's model with the threads used."""
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    model = platform.processor() or platform.machine()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    return f"{model} ({torch.get_num_threads()} threads)"


def synthetic_inputs(batch_size: int, image_size: Sequence[int], device: torch.device) -> tuple[torch.Tensor, ...]:
    """Inputs of the tensor contract: rgb in [0,1], depth in metres with 30 % holes, an object mask."""
    height, width = image_size
    generator = torch.Generator().manual_seed(0)
    rgb = torch.rand(batch_size, 3, height, width, generator=generator)
    depth = 0.3 + 1.2 * torch.rand(batch_size, 1, height, width, generator=generator)
    depth = depth * (torch.rand(batch_size, 1, height, width, generator=generator) > 0.3)
    mask = torch.rand(batch_size, 1, height, width, generator=generator) < 0.2
    return rgb.to(device), depth.to(device), mask.to(device)


def count_forward_flops(net: nn.Module, inputs: Sequence[torch.Tensor]) -> tuple[int, dict[str, int]]:
    """FLOPs of one forward pass of ``net`` on ``inputs``: the total and per top-level sub-module."""
    counter = FlopCounterMode(display=False, depth=2)
    with torch.no_grad(), counter:
        net(*inputs)
    counts = counter.get_flop_counts()  # keyed "<root class>.<child name>"
    root = type(net).__name__
    by_module = {name: sum(counts.get(f"{root}.{name}", {}).values()) for name, _ in net.named_children()}
    return counter.get_total_flops(), by_module


def _synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def time_calls(fn: Callable[[], Any], warmup: int, repeats: int, device: torch.device) -> list[float]:
    """Seconds of each of ``repeats`` calls of ``fn`` after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    _synchronize(device)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        _synchronize(device)
        times.append(time.perf_counter() - start)
    return times


MATMUL_START_SIZE = 256
MATMUL_CALL_SECONDS = 0.05


@functools.cache
def matmul_gflops_per_s(device: torch.device, dtype: torch.dtype, size: int = MATMUL_SIZE) -> tuple[float, int]:
    """Dense square matrix-multiply GFLOP/s of ``device`` in ``dtype`` (median of 5) and the size
    it was measured at.

    The size doubles from ``MATMUL_START_SIZE`` up to ``size`` while one product takes under
    ``MATMUL_CALL_SECONDS``: hardware that computes ``dtype`` natively is measured at ``size``,
    one that emulates it (bf16 on a CPU without AVX512-BF16 or AMX: about 1 GFLOP/s, a 2048
    product 17 s) at the size where a product takes that long, in seconds instead of minutes.
    Measured once per process for each device and dtype (a sweep's jobs share the figure).
    """
    generator = torch.Generator().manual_seed(0)
    side = min(MATMUL_START_SIZE, size)
    while True:
        a = torch.rand(side, side, generator=generator).to(device=device, dtype=dtype)
        b = torch.rand(side, side, generator=generator).to(device=device, dtype=dtype)
        probe = time_calls(lambda: torch.mm(a, b), warmup=1, repeats=1, device=device)[0]
        if side >= size or probe >= MATMUL_CALL_SECONDS:
            break
        side *= 2
    times = time_calls(lambda: torch.mm(a, b), warmup=0, repeats=MATMUL_REPEATS, device=device)  # warmed by the probe
    return 2 * side**3 / statistics.median(times) / 1e9, side


def _rss_bytes(field: str) -> int | None:
    status = Path("/proc/self/status")
    if not status.is_file():
        return None
    for line in status.read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) * 1024
    return None


class PeakMemory:
    """Peak memory of the work inside ``with PeakMemory(device) as peak:`` (``peak.record`` after).

    CUDA: the caching allocator's ``max_memory_allocated``. CPU: the peak resident set size; on
    Linux it is reset on entry (``/proc/self/clear_refs``) so the figure covers the block only,
    elsewhere it is the process's lifetime peak (``scope`` tells which).
    """

    def __init__(self, device: torch.device) -> None:
        self.device = device
        self.record: dict[str, Any] = {}

    def __enter__(self) -> PeakMemory:
        if self.device.type == "cuda":
            torch.cuda.reset_peak_memory_stats(self.device)
            self.record = {
                "scope": "cuda_max_memory_allocated",
                "before_bytes": torch.cuda.memory_allocated(self.device),
            }
            return self
        try:
            Path("/proc/self/clear_refs").write_text("5")
            scope = "cpu_peak_rss_of_phase"
        except OSError:
            scope = "cpu_peak_rss_of_process"
        self.record = {"scope": scope, "before_bytes": _rss_bytes("VmRSS")}
        return self

    def __exit__(self, *exc_info: object) -> None:
        if self.device.type == "cuda":
            peak = torch.cuda.max_memory_allocated(self.device)
        else:
            peak = _rss_bytes("VmHWM")
            if peak is None:
                scale = 1 if platform.system() == "Darwin" else 1024  # ru_maxrss: bytes on macOS, KiB on Linux
                peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * scale
        self.record["peak_bytes"] = peak


def _check_settings(image_size: Sequence[int], batch_size: int, warmup: int, repeats: int,
                    precision: str, compile: bool, scan_backend: str, freeze: bool = False) -> None:
    if len(image_size) != 2 or any(int(side) <= 0 for side in image_size):
        raise ArgumentError(f"{{image_size}}={list(image_size)}: give [height, width], both positive", "image_size")
    if batch_size < 1:
        raise ArgumentError(f"{{batch_size}}={batch_size}: must be at least 1", "batch_size")
    if warmup < 0 or repeats < 1:
        raise ArgumentError(f"{{warmup}}={warmup}, {{repeats}}={repeats}: need warmup >= 0 and repeats >= 1",
                            "warmup", "repeats")
    if precision not in PRECISIONS:
        raise ArgumentError(f"{{precision}}={precision!r}: choose one of {', '.join(PRECISIONS)}", "precision")
    if compile and warmup < 1:
        raise ArgumentError("{compile}=true needs {warmup} >= 1: the first call compiles the network",
                            "compile", "warmup")
    if freeze and not compile:
        raise ArgumentError("{freeze}=true is a setting of torch.compile: set {compile}=true too", "freeze", "compile")
    if scan_backend not in SCAN_BACKENDS:
        raise ArgumentError(f"{{scan_backend}}={scan_backend!r}: choose one of {', '.join(SCAN_BACKENDS)}",
                            "scan_backend")


def use_fused_attention(net: nn.Module) -> None:
    """Every attention module of ``net`` through the fused kernel (in place): Swin's window
    attention as :class:`~htmnet.perf.window_attention.WindowAttentionSDPA`, any other module
    with timm's ``fused_attn`` flag with the flag on."""
    use_window_attention_sdpa(net)
    for module in net.modules():
        if hasattr(module, "fused_attn"):
            module.fused_attn = True


def _prepare(net: nn.Module, device: torch.device, compile: bool, channels_last: bool,
             scan_backend: str, fold_bn: bool = False, fused_attention: bool = False,
             freeze: bool = False) -> tuple[nn.Module, nn.Module]:
    """A copy of ``net`` on ``device`` (and its compiled form, or the copy itself).

    ``freeze`` compiles with inductor's ``freezing``: the weights become constants of the graph,
    folded (batch norms included) and pre-packed for oneDNN's kernels (inference only).

    ``fold_bn`` merges the batch norms into their convolutions (:func:`htmnet.perf.fold.fold_batch_norms`;
    inference only). ``fused_attention`` runs every attention module of the copy through
    ``F.scaled_dot_product_attention`` (:func:`use_fused_attention`): Swin's window attention,
    which timm leaves on its unfused path (``q @ k^T``, softmax, ``@ v``), with the
    relative-position bias and shift mask as its ``attn_mask`` (the same products,
    :mod:`htmnet.perf.window_attention`).

    ``scan_backend`` other than ``auto`` is set on every module of the copy that has a
    ``scan_backend`` (the Mamba mixers): ``parallel`` times the pure-PyTorch scan where
    mamba_ssm's kernel would be used, ``cuda`` insists on the kernel.
    """
    model = fold_batch_norms(net)[0].to(device) if fold_bn else copy.deepcopy(net).to(device)
    if scan_backend != "auto":
        for module in model.modules():
            if hasattr(module, "scan_backend"):
                module.scan_backend = scan_backend
    if fused_attention:
        use_fused_attention(model)
    if channels_last:
        model = model.to(memory_format=torch.channels_last)
    if not compile:
        return model, model
    return model, torch.compile(model, options={"freezing": True} if freeze else None)


def _timing_record(times: list[float], batch_size: int, memory: dict[str, Any]) -> dict[str, Any]:
    seconds = statistics.median(times)
    return {"seconds_per_batch": seconds, "images_per_s": batch_size / seconds, "times_s": times, "memory": memory}


def benchmark(
    net: nn.Module,
    image_size: Sequence[int] = (240, 320),
    batch_size: int = 8,
    warmup: int = 3,
    repeats: int = 10,
    device: str = "auto",
    precision: str = "fp32",
    compile: bool = False,
    channels_last: bool = False,
    fold_bn: bool = False,
    fused_attention: bool = False,
    freeze: bool = False,
    reuse_freed_memory: bool = False,
    train_step: bool = True,
    scan_backend: str = "auto",
) -> dict[str, Any]:
    """Measure ``net``'s size, counted FLOPs, inference throughput, training step and peak memory.

    Args:
        net: ``forward(rgb (B,3,H,W), depth (B,1,H,W), mask (B,1,H,W)) -> (B,1,H,W)``; not modified.
        image_size: ``[height, width]`` of the inputs (the paper's 240x320).
        batch_size: images per timed call.
        warmup: untimed calls before timing (at least 1 with ``compile``).
        repeats: timed calls; the figures are their median.
        device: ``auto`` (GPU if any), ``cpu`` or ``cuda``.
        precision: ``fp32``, or ``bf16`` autocast.
        compile: run the network through ``torch.compile``.
        channels_last: network and inputs in channels-last memory format.
        fold_bn: fold the batch norms into their convolutions for the inference timing (the
            training step keeps them: their statistics move there).
        fused_attention: every attention module (Swin's window attention included) runs the
            fused scaled-dot-product kernel (see :func:`_prepare`).
        freeze: with ``compile``, inductor's freezing for the inference timing (see
            :func:`_prepare`); the training step is compiled without it.
        reuse_freed_memory: keep freed large blocks in the heap for reuse
            (:func:`htmnet.perf.allocator.reuse_freed_memory`): a process-wide setting that stays
            on for the process's lifetime; the record's ``reuse_freed_memory`` says whether it was
            in effect (False is only honoured while no earlier call set it).
        train_step: also time forward + backward + AdamW step (skipped for a parameter-free net).
        scan_backend: the Mamba mixers' selective scan (:data:`htmnet.models.mamba.SCAN_BACKENDS`): ``auto`` (as
            built), ``parallel``, ``reference`` (the loop over time steps) or ``cuda``.

    Returns:
        The record written as ``bench.json`` (see :func:`htmnet.perf.report.write_bench_json`).
    """
    _check_settings(image_size, batch_size, warmup, repeats, precision, compile, scan_backend, freeze)
    if reuse_freed_memory:
        allocator.reuse_freed_memory()
    image_size = [int(side) for side in image_size]
    target = resolve_device(device)
    dtype = PRECISIONS[precision]
    memory_format = torch.channels_last if channels_last else torch.contiguous_format
    rgb, depth, mask = (
        t.contiguous(memory_format=memory_format) for t in synthetic_inputs(batch_size, image_size, target)
    )

    def autocast():
        return torch.autocast(target.type, dtype=dtype, enabled=dtype != torch.float32)

    model, runner = _prepare(net, target, compile, channels_last, scan_backend, fold_bn, fused_attention, freeze)
    model.eval()
    flops, flops_by_module = count_forward_flops(model, (rgb[:1], depth[:1], mask[:1]))

    def infer() -> None:
        with torch.inference_mode(), autocast():
            runner(rgb, depth, mask)

    with PeakMemory(target) as peak:
        inference_times = time_calls(infer, warmup, repeats, target)
    inference = _timing_record(inference_times, batch_size, peak.record)
    del model, runner

    trainable = count_parameters(net, trainable_only=True)
    training = None
    if train_step and trainable > 0:
        model, runner = _prepare(net, target, compile, channels_last, scan_backend, fused_attention=fused_attention)
        model.train()
        optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-3)
        depth_gt = 0.3 + 1.2 * torch.rand_like(depth)

        def step() -> None:
            with autocast():
                loss = nn.functional.mse_loss(output_depth(runner(rgb, depth, mask)).float(), depth_gt)
            loss.backward()
            optimizer.step()
            optimizer.zero_grad(set_to_none=True)

        with PeakMemory(target) as peak:
            training = _timing_record(time_calls(step, warmup, repeats, target), batch_size, peak.record)
        del model, runner, optimizer

    gflops_per_image = flops / 1e9
    achieved = gflops_per_image * inference["images_per_s"]
    matmul, matmul_size = matmul_gflops_per_s(target, dtype)
    params = count_parameters(net)
    return {
        "model": type(net).__name__,
        "params": params,
        "params_m": round(params / 1e6, 3),
        "trainable_params": trainable,
        "image_size": image_size,
        "batch_size": batch_size,
        "warmup": warmup,
        "repeats": repeats,
        "device": target.type,
        "device_name": device_name(target),
        "precision": precision,
        "compile": bool(compile),
        "channels_last": bool(channels_last),
        "fold_bn": bool(fold_bn),
        "fused_attention": bool(fused_attention),
        "freeze": bool(freeze),
        "reuse_freed_memory": allocator.freed_memory_is_reused(),
        "scan_backend": scan_backend,
        "torch_version": torch.__version__,
        "gflops_per_image": gflops_per_image,
        "gflops_by_module": {name: value / 1e9 for name, value in flops_by_module.items()},
        "inference": inference,
        "achieved_gflops_per_s": achieved,
        "matmul": {"size": matmul_size, "dtype": str(dtype).removeprefix("torch."), "gflops_per_s": matmul},
        "fraction_of_matmul": achieved / matmul,
        "train_step": training,
    }


def benchmark_levers(net: nn.Module, levers: Sequence[str] | None = None, **settings: Any) -> list[dict[str, Any]]:
    """:func:`benchmark` once per lever of :data:`LEVERS` (all by default), in one process.

    ``settings`` are :func:`benchmark`'s other arguments, shared by every row. The lever keys
    (precision, compile, channels_last, fold_bn, fused_attention, freeze, reuse_freed_memory) start from eager
    fp32 in every row, whatever ``settings`` say, and each lever sets its own. Each record gets ``lever`` and
    ``speedup`` (inference and training images/s over the first row's), so the gain of every lever is measured
    on the same machine in the same run.
    ``reuse_freed_memory`` cannot be undone in a process, so the rows with it are measured after all the others (and
    listed in the order asked for).
    """
    names = list(LEVERS) if levers is None else list(levers)
    unknown = [name for name in names if name not in LEVERS]
    if unknown or not names:
        raise ArgumentError(f"{{levers}}={names}: choose among {', '.join(repr(n) for n in LEVERS)}", "levers")
    by_name = {}
    for name in sorted(names, key=lambda name: LEVERS[name].get("reuse_freed_memory", False)):  # stable sort
        by_name[name] = {**benchmark(net, **{**settings, **EAGER_FP32, **LEVERS[name]}), "lever": name}
    records = [by_name[name] for name in names]
    base = records[0]
    for record in records:
        record["speedup"] = {
            "inference": record["inference"]["images_per_s"] / base["inference"]["images_per_s"],
            "train_step": (record["train_step"]["images_per_s"] / base["train_step"]["images_per_s"]
                           if record["train_step"] and base["train_step"] else None),
        }
    return records


def measure(
    net: nn.Module, enabled: bool = True, levers: bool | Sequence[str] = False, **settings: Any
) -> dict[str, Any]:
    """What the ``bench`` config node asks for: one :func:`benchmark` record, or with ``levers``
    (true: every row of :data:`LEVERS`; a list: those rows) the fastest row of
    :func:`benchmark_levers` with every row under ``"levers"``.

    ``enabled`` only says whether a training run benchmarks its network afterwards; it is
    accepted so that the node's keys pass through unchanged.
    """
    if levers is False:
        return benchmark(net, **settings)
    if isinstance(levers, str) or not (levers is True or isinstance(levers, Sequence)):
        raise ArgumentError(f"{{levers}}={levers!r}: give true, false or a list of lever rows", "levers")
    rows = benchmark_levers(net, levers=None if levers is True else list(levers), **settings)
    fastest = max(rows, key=lambda row: row["inference"]["images_per_s"])
    return {**fastest, "levers": rows}
