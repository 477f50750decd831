"""Where one forward pass's time goes, module by module: a tree of milliseconds and shares.

Builds a paper variant (``htmnet.models.variants``), runs ``--warmup`` untimed forward passes on
random inputs and times ``--repeats`` more with forward hooks on every module down to ``--depth``
levels of the module tree (``--under``: below the top level, only that module's subtree;
inclusive times: a module's row holds its children's). Prints one row
per module with its median milliseconds per pass and its share of the whole pass, then the
pass's images/s. CPU timings; on CUDA each hook synchronises, which slows the pass a little.

    python scripts/profile_forward.py --variant lwf4 \
        [--size 240 320 --batch 1 --under fusion --depth 5 --fused-attention]
"""
from __future__ import annotations

import argparse
import statistics
import time

import torch
from torch import nn

from htmnet.models.variants import VARIANTS
from htmnet.perf.benchmark import synthetic_inputs, use_fused_attention


def add_timers(net: nn.Module, depth: int, under: str, device: torch.device) -> dict[str, list[float]]:
    """Forward hooks that add each module's elapsed seconds per pass to the returned lists, by name,
    in the order of the module tree: the top-level modules, and those down to ``depth`` levels whose
    name starts with ``under``."""
    elapsed: dict[str, list[float]] = {}
    for name, module in net.named_modules():
        level = name.count(".") + 1
        if not name or level > depth or (level > 1 and not name.startswith(under)):
            continue
        elapsed[name] = []
        starts: list[float] = []

        def start(*_, starts=starts):
            if device.type == "cuda":
                torch.cuda.synchronize(device)
            starts.append(time.perf_counter())

        def stop(*_, name=name, starts=starts):
            if device.type == "cuda":
                torch.cuda.synchronize(device)
            elapsed[name].append(time.perf_counter() - starts.pop())

        module.register_forward_pre_hook(start)
        module.register_forward_hook(stop)
    return elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--variant", default="lwf4", choices=sorted(VARIANTS))
    parser.add_argument("--size", type=int, nargs=2, default=(240, 320), metavar=("H", "W"))
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--depth", type=int, default=3, help="levels of the module tree to time")
    parser.add_argument("--under", default="", help="time levels below the first only under this name (e.g. fusion)")
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--device", default="cpu")
    parser.add_argument(
        "--fused-attention",
        action="store_true",
        help="every attention module through the fused kernel, Swin's as WindowAttentionSDPA (bench.fused_attention)",
    )
    args = parser.parse_args()

    device = torch.device(args.device)
    net = VARIANTS[args.variant].build().eval().to(device)
    if args.fused_attention:
        use_fused_attention(net)
    inputs = synthetic_inputs(args.batch, args.size, device)
    with torch.inference_mode():
        for _ in range(args.warmup):
            net(*inputs)
        elapsed = add_timers(net, args.depth, args.under, device)
        totals = []
        for _ in range(args.repeats):
            begin = time.perf_counter()
            net(*inputs)
            if device.type == "cuda":
                torch.cuda.synchronize(device)
            totals.append(time.perf_counter() - begin)

    total = statistics.median(totals)
    print(f"{VARIANTS[args.variant].name}, {args.size[1]}x{args.size[0]}, batch {args.batch}, "
          f"{torch.get_num_threads()} threads, fused_attention={args.fused_attention}, "
          f"median of {args.repeats} passes after {args.warmup}")
    print("| module | ms / pass | share |")
    print("| --- | ---: | ---: |")
    for name, seconds in elapsed.items():
        if not seconds:  # a container that is never called (a ModuleList)
            continue
        per_pass = sum(seconds) / args.repeats  # a module called twice per pass counts both calls
        print(f"| {'  ' * name.count('.')}{name} | {1e3 * per_pass:.1f} | {100 * per_pass / total:.1f}% |")
    print(f"| whole pass | {1e3 * total:.1f} | 100% |")
    print(f"{args.batch / total:.3f} img/s")


if __name__ == "__main__":
    main()
