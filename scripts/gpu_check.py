"""Time HTMNet on the machine at hand in one run and write one JSON: the GPU session's script.

For BF-4 (``fusion=bottleneck``, 4 BFM blocks) and LWF (``fusion=layerwise``) at 320x240, batch 8
and 1, it measures with :func:`htmnet.perf.benchmark.benchmark` (inference and one training step):

- fp32 eager, bf16 eager, and bf16 + channels_last + ``torch.compile`` (compile at batch 8 only:
  each compile costs about a minute);
- each of those with the pure-PyTorch parallel scan and, where ``mamba_ssm`` imports, with its
  CUDA kernel.

It prints a Markdown table (the README's GPU table) and writes every record to ``--out``.
``scripts/gpu_check.sh`` runs it on a CUDA machine after the CUDA tests; on a CPU
``--device cpu --quick`` runs the same code at a tiny size (that is what the tests do).

    python scripts/gpu_check.py --out outputs/gpu_check/gpu_check.json [--device cuda] [--quick]
"""
from __future__ import annotations

import argparse
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from htmnet.core.files import write_new_json
from htmnet.models.mamba import mamba_ssm_scan_fn
from htmnet.perf.benchmark import LEVERS, benchmark

REPO_ROOT = Path(__file__).resolve().parents[1]
VARIANTS = {"BF-4": ["fusion=bottleneck", "bfm.depth=4"], "LWF": ["fusion=layerwise"]}
ROWS = ("fp32 eager", "bf16 eager", "bf16 channels_last + compile")
FULL = {"image_size": [240, 320], "batch_sizes": [8, 1], "warmup": 5, "repeats": 20}
QUICK = {"image_size": [32, 48], "batch_sizes": [1], "warmup": 1, "repeats": 1}


def build_network(variant: str, image_size: list[int]):
    """The variant's network as train.py composes it, built for ``image_size``."""
    overrides = VARIANTS[variant] + [f"data.image_size=[{image_size[0]},{image_size[1]}]"]
    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        return instantiate(compose(config_name="train", overrides=overrides).model)


def plan(quick: bool, kernel_available: bool) -> list[dict]:
    """Every measurement of the run: variant, batch, lever row, scan backend."""
    sizes = QUICK if quick else FULL
    backends = ["parallel", "cuda"] if kernel_available else ["parallel"]
    runs = []
    for variant in VARIANTS:
        for batch_size in sizes["batch_sizes"]:
            for row in ROWS:
                compiled = LEVERS[row].get("compile", False)
                if compiled and (quick or batch_size != sizes["batch_sizes"][0]):
                    continue
                runs += [{"variant": variant, "batch_size": batch_size, "lever": row, "scan_backend": backend}
                         for backend in backends]
    return runs


def markdown_table(records: list[dict]) -> str:
    lines = [
        "| variant | batch | lever | scan | inference img/s | ms/batch | train img/s | peak GiB (inference) |",
        "| --- | ---: | --- | --- | ---: | ---: | ---: | ---: |",
    ]
    for record in records:
        inference, training = record["inference"], record["train_step"]
        lines.append(
            f"| {record['variant']} | {record['batch_size']} | {record['lever']} | {record['scan_backend']} | "
            f"{inference['images_per_s']:.1f} | {inference['seconds_per_batch'] * 1e3:.2f} | "
            f"{training['images_per_s']:.1f} | {inference['memory']['peak_bytes'] / 2**30:.2f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="folder of gpu_check.json (never overwritten)")
    parser.add_argument("--device", default="cuda", choices=["cuda", "cpu"])
    parser.add_argument("--quick", action="store_true", help="tiny images and few repeats (a check of the script)")
    args = parser.parse_args()

    sizes = QUICK if args.quick else FULL
    kernel = mamba_ssm_scan_fn() is not None and args.device == "cuda"
    records, networks = [], {}
    for run in plan(args.quick, kernel):
        if run["variant"] not in networks:
            networks[run["variant"]] = build_network(run["variant"], sizes["image_size"])
        settings = {**LEVERS[run["lever"]], "scan_backend": run["scan_backend"]}
        record = benchmark(networks[run["variant"]], image_size=sizes["image_size"], batch_size=run["batch_size"],
                           warmup=sizes["warmup"], repeats=sizes["repeats"], device=args.device, **settings)
        records.append({**record, **run})
        print(f"{run['variant']} batch {run['batch_size']} {run['lever']} scan={run['scan_backend']}: "
              f"{record['inference']['images_per_s']:.1f} img/s", flush=True)
    summary = {"mamba_ssm_kernel": kernel, "image_size": sizes["image_size"], "records": records}
    path = write_new_json(args.out, "gpu_check", summary)
    print(markdown_table(records))
    print(f"written to {path}")


if __name__ == "__main__":
    main()
