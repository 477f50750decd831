"""The optimiser step of the main job's network: AdamW's three CPU implementations, timed interleaved.

    PYTHONPATH=src python scripts/bench_optimizer.py [--steps 8] [--threads 1] [train.py overrides ...]

Builds the network ``train.py`` would (the main job's by default) with its parameter groups
(:func:`htmnet.train.module.parameter_groups`), gives every parameter the same seeded gradients
and times ``optimizer.step()`` of ``torch.optim.AdamW`` with the configured settings as the
per-tensor loop (``foreach=False``, PyTorch's CPU default), ``foreach=True`` and ``fused=True``,
the three interleaved step by step in one process, so that a busy machine disturbs them alike.
Times are this process's CPU seconds (less disturbed by other processes than the wall clock).
It also prints the largest difference of the weights from the per-tensor loop's after
``--steps`` steps: what the faster kernels change in the numerics.
"""
from __future__ import annotations

import argparse
import copy
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from omegaconf import OmegaConf

from htmnet.train.module import parameter_groups

REPO_ROOT = Path(__file__).resolve().parents[1]
VARIANTS = {"per-tensor loop": {"foreach": False}, "foreach": {"foreach": True}, "fused": {"fused": True}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=8)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["paths.output_dir=null", *args.overrides])
    torch.manual_seed(0)
    net = instantiate(cfg.model)
    settings = {key: value for key, value in OmegaConf.to_container(cfg.optimizer).items() if not key.startswith("_")}
    nets = {name: copy.deepcopy(net) for name in VARIANTS}
    optimizers = {name: torch.optim.AdamW(parameter_groups(nets[name]), **settings, **variant)
                  for name, variant in VARIANTS.items()}
    seconds = dict.fromkeys(VARIANTS, 0.0)
    for step in range(args.steps + 1):
        generator = torch.Generator().manual_seed(step)
        gradients = [torch.randn(p.shape, generator=generator) * 1e-2 for p in net.parameters()]
        for name, optimizer in optimizers.items():
            for parameter, gradient in zip(nets[name].parameters(), gradients):
                parameter.grad = gradient.clone()
            start = time.process_time()
            optimizer.step()
            if step:  # the first step allocates the state
                seconds[name] += time.process_time() - start
    count = sum(p.numel() for p in net.parameters())
    tensors = len(list(net.parameters()))
    print(f"AdamW step of {type(net).__name__} ({count / 1e6:.2f} M parameters in {tensors} tensors), "
          f"{args.threads} thread(s), CPU ms per step over {args.steps} steps:")
    reference = list(nets["per-tensor loop"].parameters())
    for name in VARIANTS:
        difference = max((a - b).abs().max().item() for a, b in zip(nets[name].parameters(), reference))
        print(f"  {name:16s} {1e3 * seconds[name] / args.steps:8.1f} ms   max |weight - loop's| {difference:.2e}")


if __name__ == "__main__":
    main()
