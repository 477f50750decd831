"""Forward and forward+backward time of the selective scan implementations.

Default size: HTMNet's bottleneck, batch 8, d_inner 384 channels (2 x 192), N 16, L 300 tokens
(15 x 20 at 240x320). Times are the best of ``--repeats`` runs after one warm-up; each row also
gives the largest relative error of its output against the sequential reference.

Rows:
- ``reference``: htmnet's sequential loop over L (the semantics of mamba_ssm's selective_scan_ref).
- ``parallel``: htmnet's default, odd-even parallel scan with the reverse-scan custom backward.
- ``log-step, plain autograd``: a Hillis-Steele log-step scan, out of place, differentiated by
  autograd (the alternative to a custom backward, kept here for the comparison).
- ``mambapy pscan``: mambapy's in-place Blelloch scan (pads L to a power of two).
- ``mamba_ssm cuda``: the fused CUDA kernel, where ``mamba_ssm`` imports and a GPU is present.

    python scripts/bench_scan.py [--batch 8 --channels 384 --state 16 --length 300 --repeats 3]
"""
from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import torch
import torch.nn.functional as F
from mambapy.pscan import pscan

from htmnet.models.mamba import mamba_ssm_scan_fn, selective_scan_parallel, selective_scan_reference


def log_step_autograd_scan(u, delta, A, B, C, D, z, delta_bias, delta_softplus):
    """Hillis-Steele scan over time (log2 L steps of O(L) work), differentiated by autograd."""
    delta = delta + delta_bias[:, None]
    if delta_softplus:
        delta = F.softplus(delta)
    delta_t = delta.permute(2, 0, 1)
    decay = torch.exp(delta_t.unsqueeze(-1) * A)
    states = (delta_t * u.permute(2, 0, 1)).unsqueeze(-1) * B.permute(2, 0, 1).unsqueeze(2)
    offset = 1
    while offset < u.shape[-1]:
        states = torch.cat([states[:offset], torch.addcmul(states[offset:], decay[offset:], states[:-offset])])
        decay = torch.cat([decay[:offset], decay[offset:] * decay[:-offset]])
        offset *= 2
    y = torch.einsum("lbdn,lbn->bdl", states, C.permute(2, 0, 1))
    return (y + u * D[:, None]) * F.silu(z)


def mambapy_scan(u, delta, A, B, C, D, z, delta_bias, delta_softplus):
    """mambapy's selective_scan (batch, L, channels, N layout) around its pscan."""
    delta = delta + delta_bias[:, None]
    if delta_softplus:
        delta = F.softplus(delta)
    delta = delta.transpose(1, 2)
    decay = torch.exp(delta.unsqueeze(-1) * A)
    drive = (delta * u.transpose(1, 2)).unsqueeze(-1) * B.transpose(1, 2).unsqueeze(2)
    states = pscan(decay, drive)
    y = (states @ C.transpose(1, 2).unsqueeze(-1)).squeeze(-1).transpose(1, 2)
    return (y + u * D[:, None]) * F.silu(z)


def make_inputs(batch: int, channels: int, state: int, length: int, device: torch.device) -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(0)

    def randn(*shape):
        return torch.randn(*shape, generator=generator).to(device)

    return {
        "u": randn(batch, channels, length),
        "delta": randn(batch, channels, length) * 0.5 - 2.0,
        "A": -torch.arange(1, state + 1, dtype=torch.float32).repeat(channels, 1).to(device),
        "B": randn(batch, state, length),
        "C": randn(batch, state, length),
        "D": torch.ones(channels, device=device),
        "z": randn(batch, channels, length),
        "delta_bias": randn(channels) * 0.1,
    }


def best_time(fn: Callable[[], object], repeats: int, device: torch.device) -> float:
    def synchronise():
        if device.type == "cuda":
            torch.cuda.synchronize()

    fn()
    synchronise()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        synchronise()
        times.append(time.perf_counter() - start)
    return min(times)


def bench_device(device: torch.device, args: argparse.Namespace) -> list[tuple[str, float, float, float]]:
    inputs = make_inputs(args.batch, args.channels, args.state, args.length, device)
    scans = {
        "reference": selective_scan_reference,
        "parallel": selective_scan_parallel,
        "log-step, plain autograd": log_step_autograd_scan,
        "mambapy pscan": mambapy_scan,
    }
    cuda_scan = mamba_ssm_scan_fn()
    if cuda_scan is not None and device.type == "cuda":
        scans["mamba_ssm cuda"] = cuda_scan
    with torch.no_grad():
        expected = selective_scan_reference(**inputs, delta_softplus=True)
    rows = []
    for name, scan in scans.items():
        leaves = {key: value.clone().requires_grad_() for key, value in inputs.items()}
        # the reference's CPU backward takes tens of seconds: time it once
        repeats = 1 if name == "reference" and device.type == "cpu" else args.repeats

        def forward():
            with torch.no_grad():
                return scan(**inputs, delta_softplus=True)

        def forward_backward():
            scan(**leaves, delta_softplus=True).sum().backward()

        error = ((forward() - expected).abs().max() / expected.abs().max()).item()
        rows.append((name, best_time(forward, repeats, device), best_time(forward_backward, repeats, device), error))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--channels", type=int, default=384)
    parser.add_argument("--state", type=int, default=16)
    parser.add_argument("--length", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None, help="CPU threads (default: torch's)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    devices = [torch.device("cpu")] + ([torch.device("cuda")] if torch.cuda.is_available() else [])
    print(
        f"selective scan, batch {args.batch}, channels {args.channels}, N {args.state}, L {args.length}, fp32; "
        f"torch {torch.__version__}, {torch.get_num_threads()} CPU threads, mamba_ssm: "
        f"{'yes' if mamba_ssm_scan_fn() is not None else 'not importable'}"
    )
    print("| device | implementation | forward (ms) | forward+backward (ms) | max rel. error vs reference |")
    print("| --- | --- | ---: | ---: | ---: |")
    for device in devices:
        label = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
        for name, forward_s, forward_backward_s, error in bench_device(device, args):
            print(f"| {label} | {name} | {forward_s * 1e3:.1f} | {forward_backward_s * 1e3:.1f} | {error:.1e} |")


if __name__ == "__main__":
    main()
