"""Inference throughput of the fusion variants, measured interleaved in one process.

Timing BF and LWF in separate runs on a shared or thermally throttled machine compares two
different machine states. Here the networks are built once, each gets one untimed warm-up call,
and then every round times one batch of each network, the order rotating from round to round, so
that a slow-down of the machine hits all variants alike. Printed: parameters and counted forward
GFLOPs per image (:func:`htmnet.perf.benchmark.count_forward_flops`), the img/s of every round, the
median over rounds, and the per-round BF / LWF throughput ratio with its median.

    python scripts/bench_fusions.py [--rounds 5 --batch 2 --height 240 --width 320 --threads 2]
    python scripts/bench_fusions.py --variants bottleneck layerwise --device cuda
"""
from __future__ import annotations

import argparse
import statistics

import torch

from htmnet.core.device import resolve_device
from htmnet.models.parameters import count_parameters
from htmnet.models.variants import VARIANTS
from htmnet.perf.benchmark import count_forward_flops, device_name, synthetic_inputs, time_calls

LABELS = {"bottleneck": "BF", "layerwise": "LWF", "none": "no fusion"}
VARIANT_OF = {"bottleneck": "bf4", "layerwise": "lwf4", "none": "no_fusion"}  # the fusion= option at its default depth


def build(fusion: str, image_size: tuple[int, int], device: torch.device) -> torch.nn.Module:
    return VARIANTS[VARIANT_OF[fusion]].build(image_size).to(device).eval()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="+", default=["bottleneck", "layerwise", "none"], choices=sorted(LABELS))
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--batch", type=int, default=2)
    parser.add_argument("--height", type=int, default=240)
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--device", default="cpu", choices=["auto", "cpu", "cuda"])
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    device = resolve_device(args.device, setting="--device")
    size = (args.height, args.width)
    inputs = synthetic_inputs(args.batch, size, device)
    nets = {name: build(name, size, device) for name in args.variants}
    print(f"{device_name(device)}, {torch.get_num_threads()} threads, fp32, {args.width}x{args.height}, "
          f"batch {args.batch}, {args.rounds} interleaved rounds after 1 warm-up each")
    for name, net in nets.items():
        flops, _ = count_forward_flops(net, tuple(t[:1] for t in inputs))
        print(f"{LABELS[name]:>9}: {count_parameters(net) / 1e6:.2f} M parameters, {flops / 1e9:.1f} GFLOPs/img")

    def call(net: torch.nn.Module):
        def run() -> None:
            with torch.inference_mode():
                net(*inputs)
        return run

    for net in nets.values():
        time_calls(call(net), warmup=1, repeats=0, device=device)
    rates: dict[str, list[float]] = {name: [] for name in nets}
    names = list(nets)
    for round_index in range(args.rounds):
        order = names[round_index % len(names):] + names[: round_index % len(names)]
        for name in order:
            (seconds,) = time_calls(call(nets[name]), warmup=0, repeats=1, device=device)
            rates[name].append(args.batch / seconds)
        print(f"round {round_index + 1}: " + ", ".join(f"{LABELS[n]} {rates[n][-1]:.3f}" for n in names) + " img/s")
    print("median img/s: " + ", ".join(f"{LABELS[n]} {statistics.median(rates[n]):.3f}" for n in names))
    if "bottleneck" in rates and "layerwise" in rates:
        ratios = [bf / lwf for bf, lwf in zip(rates["bottleneck"], rates["layerwise"])]
        print(
            "BF / LWF per round: " + ", ".join(f"{r:.2f}" for r in ratios) + f"; median {statistics.median(ratios):.2f}"
        )


if __name__ == "__main__":
    main()
