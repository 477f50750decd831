"""Where one training step's time goes: encoder / fusion / decoder (forward and backward), loss,
optimiser, from the PyTorch profiler.

Composes train.py's config with the given overrides (the main job's by default), takes real
batches of its training split, runs ``--warmup`` untimed steps and profiles ``--steps`` steps of
forward, loss (paper eq. 9), backward and AdamW. Each component's forward and backward are
``record_function`` range opened and closed by module hooks; each backward node is attributed to
the component whose forward operator has its sequence number (the profiler records both). Prints
a table of milliseconds per step and share of the step, and the step's images/s.

    python scripts/profile_train_step.py [--steps 5 --warmup 2] [--ops 25] [train.py overrides ...]
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from hydra.utils import instantiate
from omegaconf import open_dict
from torch import nn
from torch.autograd.profiler import record_function
from torch.profiler import ProfilerActivity, profile

from htmnet.app.pipeline import build_module

REPO_ROOT = Path(__file__).resolve().parents[1]
COMPONENTS = ("encoder", "fusion", "decoder")


def find_components(net: nn.Module) -> dict[str, nn.Module]:
    """The encoder / fusion / decoder of the HTMNet inside ``net`` (which may wrap it)."""
    for module in net.modules():
        if all(isinstance(getattr(module, name, None), nn.Module) for name in COMPONENTS):
            return {name: getattr(module, name) for name in COMPONENTS}
    raise SystemExit(f"{type(net).__name__} has no encoder/fusion/decoder: profile an HTMNet model")


def add_forward_ranges(name: str, module: nn.Module) -> None:
    """Open a profiler range ``"<name> forward"`` when ``module``'s forward starts, close it at its end."""
    open_range: list[record_function] = []

    def enter(*_):
        open_range.append(record_function(f"{name} forward"))
        open_range[-1].__enter__()

    def leave(*_):
        open_range.pop().__exit__(None, None, None)

    module.register_forward_pre_hook(enter)
    module.register_forward_hook(leave)


def component_of(event) -> str | None:
    """The ``"<component> forward"`` range (or loss) an operator event ran inside, if any."""
    while event is not None:
        head = event.name.split(" ")[0]
        if event.name.endswith(" forward") and head in (*COMPONENTS, "loss"):
            return head
        event = event.cpu_parent
    return None


def attribute(events) -> dict[str, float]:
    """Microseconds per part: forward ops by their range; each backward node (the autograd engine's
    ``evaluate_function`` events) by the forward op of the same sequence number; the optimiser range."""
    forward_part: dict[int, str] = {}
    for event in events:
        if event.sequence_nr >= 0 and not event.name.startswith("autograd::"):
            part = component_of(event)
            if part is not None:
                forward_part.setdefault(event.sequence_nr, part)
    totals: dict[str, float] = {}
    for event in events:
        if event.name.endswith(" forward") and event.name.split(" ")[0] in (*COMPONENTS, "loss"):
            key = event.name
        elif event.name == "optimizer":
            key = "optimizer"
        elif event.name.startswith("autograd::engine::evaluate_function"):
            key = f"{forward_part.get(event.sequence_nr, 'unattributed')} backward"
        else:
            continue
        totals[key] = totals.get(key, 0.0) + event.cpu_time_total
    return totals


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--ops", type=int, default=0, help="also print the N operators of most self CPU time")
    parser.add_argument("overrides", nargs="*", help="train.py overrides, e.g. data.image_size=[240,320]")
    args = parser.parse_args()

    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        cfg = compose(
            config_name="train", overrides=["paths.output_dir=null", *args.overrides], return_hydra_config=True
        )
    HydraConfig.instance().set_config(cfg)  # the config's ${hydra:...} paths resolve against it
    with open_dict(cfg):
        del cfg["hydra"]
    torch.manual_seed(cfg.seed)
    module = build_module(cfg)
    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")
    batches = iter(datamodule.train_dataloader())
    optimizer = module.configure_optimizers()
    optimizer = optimizer["optimizer"] if isinstance(optimizer, dict) else optimizer
    for name, component in find_components(module.net).items():
        add_forward_ranges(name, component)
    module.train()

    def step() -> int:
        batch = next(batches)
        output = module(batch["rgb"], batch["depth"], batch["mask"])
        with record_function("loss forward"):
            loss = module._loss(output, batch)["loss"]  # the training step's loss, every term of it
        loss.backward()
        with record_function("optimizer"):
            optimizer.step()
            optimizer.zero_grad(set_to_none=True)
        return batch["rgb"].shape[0]

    for _ in range(args.warmup):
        step()
    start, images = time.perf_counter(), 0
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(args.steps):
            images += step()
    seconds = time.perf_counter() - start
    totals = {key: us / 1e3 / args.steps for key, us in attribute(prof.events()).items()}
    step_ms = seconds * 1e3 / args.steps
    print(f"{images / seconds:.2f} img/s training ({step_ms:.0f} ms/step, batch {cfg.data.batch_size}, "
          f"{torch.get_num_threads()} threads, profiled)")
    print("| part | ms/step | share of the step |\n| --- | ---: | ---: |")
    for key, ms in sorted(totals.items(), key=lambda item: -item[1]):
        print(f"| {key} | {ms:.0f} | {100 * ms / step_ms:.1f} % |")
    rest = step_ms - sum(totals.values())
    print(f"| rest (data, autograd engine, hooks) | {rest:.0f} | {100 * rest / step_ms:.1f} % |")
    if args.ops:
        print(prof.key_averages(group_by_input_shape=True).table(sort_by="self_cpu_time_total", row_limit=args.ops))


if __name__ == "__main__":
    main()
