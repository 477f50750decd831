"""The GPU session's one check (``scripts/gpu_check.sh`` runs it): correctness first, timings after.

Rows, in this order, each a subprocess with its own time limit, each appended to
``<out>/gpu_check.jsonl`` the moment it finishes (a failing or timed-out row is recorded with the
tail of its output and the next one runs; rows left when ``--budget-s`` is spent are recorded as
skipped):

correctness
    ``gpu`` (``nvidia-smi``), ``cuda_tests`` (tests/test_cuda.py), ``smoke_htmnet`` (``debug=smoke
    trainer=gpu model=htmnet``: the paper's network, bf16-mixed), ``smoke_default`` (the default
    model, with 2 data-loader workers), ``fp16_deterministic`` (``model=htmnet`` under
    ``16-mixed`` and ``trainer.deterministic=true``), ``ddp`` (``trainer=ddp trainer.devices=1``),
    ``predict`` (``predict.py device=cuda`` on a shared camera frame with smoke_default's checkpoint)
timings
    the paper's network as ``bench.py`` builds it (BF-4, 320x240, batch 8): ``fp32 eager``,
    ``bf16 eager``, ``bf16 compile`` (with its parity against eager bf16); then ``stream``, the
    camera loop with the network on the GPU (``scripts/bench_stream.py --device cuda`` with
    smoke_default's checkpoint: per-stage rates and the end-to-end share of the network-alone rate
    at 640x480 and 1280x720, issue 23; it needs the pyrealsense2 and isal wheels of
    ``scripts/gpu_wheels.sh``).

At the end the rows are printed as a Markdown table (docs/gpu.md's). ``--dry-run`` runs the same
loop with every row's command replaced by a quick stand-in (the tests check the loop on the CPU);
``--time LEVER`` is one timing row (what the timing subprocesses run)::

    python scripts/gpu_check.py --out outputs/gpu_check [--budget-s 450] [--dry-run]
    python scripts/gpu_check.py --time "bf16 compile" [--device cpu --quick]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
TIMINGS = {
    "fp32 eager": {},
    "bf16 eager": {"precision": "bf16"},
    "bf16 compile": {"precision": "bf16", "compile": True},
}
FULL = {"image_size": [240, 320], "batch_size": 8, "warmup": 5, "repeats": 20}
QUICK = {"image_size": [32, 48], "batch_size": 1, "warmup": 1, "repeats": 1}
SMOKE = ["debug=smoke", "trainer=gpu", "logger=none"]
FRAME = Path("camera-frames") / "kitchen-2"


@dataclass(frozen=True)
class Row:
    """One row: ``kind`` is ``check`` or ``timing``; ``command`` runs in the checkout's root."""

    name: str
    kind: str
    command: list[str]
    timeout_s: int


def shared_frame() -> Path | None:
    """The shared camera frame (``$HTMNET_SHARED_DATA`` or ``shared/data`` / ``../shared/data``), if any."""
    roots = [Path(os.environ["HTMNET_SHARED_DATA"])] if os.environ.get("HTMNET_SHARED_DATA") else []
    roots += [REPO_ROOT / "shared" / "data", REPO_ROOT.parent / "shared" / "data"]
    return next((root / FRAME for root in roots if (root / FRAME / "rgb.png").is_file()), None)


def plan(out: Path) -> list[Row]:
    """Every row of the check, correctness first."""
    python = sys.executable
    train = [python, "train.py", *SMOKE]
    checkpoint = out / "smoke_default" / "checkpoints" / "last.ckpt"
    frame = shared_frame()
    predict = (
        [
            python,
            "predict.py",
            f"ckpt_path={checkpoint}",
            f"rgb={frame / 'rgb.png'}",
            f"depth={frame / 'raw_depth.png'}",
            "device=cuda",
            f"hydra.run.dir={out / 'predict'}",
        ]
        if frame is not None
        else [python, "-c", "raise SystemExit('no shared camera frame: set HTMNET_SHARED_DATA')"]
    )
    rows = [
        Row("gpu", "check", ["nvidia-smi", "--query-gpu=name,memory.total,driver_version", "--format=csv"], 30),
        Row("cuda_tests", "check", [python, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/test_cuda.py"], 150),
        Row("smoke_htmnet", "check", [*train, "model=htmnet", f"hydra.run.dir={out / 'smoke_htmnet'}"], 90),
        Row("smoke_default", "check", [*train, "data.num_workers=2", f"hydra.run.dir={out / 'smoke_default'}"], 90),
        Row(
            "fp16_deterministic",
            "check",
            [
                *train,
                "model=htmnet",
                "trainer.precision=16-mixed",
                "trainer.deterministic=true",
                f"hydra.run.dir={out / 'fp16_deterministic'}",
            ],
            90,
        ),
        Row(
            "ddp",
            "check",
            [
                python,
                "train.py",
                "debug=smoke",
                "logger=none",
                "trainer=ddp",
                "trainer.accelerator=gpu",
                "trainer.devices=1",
                f"hydra.run.dir={out / 'ddp'}",
            ],
            90,
        ),
        Row("predict", "check", predict, 60),
    ]
    rows += [Row(lever, "timing", [python, str(Path(__file__).resolve()), "--time", lever], 120) for lever in TIMINGS]
    stream = [python, "-m", "scripts.bench_stream", "--ckpt", str(checkpoint), "--device", "cuda", "--backend", "torch",
              "--rounds", "3", "--uncompressed"]
    rows.append(Row("stream", "check", stream, 240))  # its figures are the printed table, kept in the record's tail
    return rows


def dry_run(rows: list[Row], results: Path) -> list[Row]:
    """The rows with stand-in commands: each prints, as JSON, how many rows ``results`` holds when it runs."""
    count = (
        f"import json, pathlib; p = pathlib.Path({str(results)!r}); "
        "print(json.dumps({'rows_written': len(p.read_text().splitlines()) if p.exists() else 0}))"
    )
    return [Row(row.name, row.kind, [sys.executable, "-c", count], 30) for row in rows]


def run_rows(rows: list[Row], results: Path, budget_s: float, env: dict[str, str] | None = None) -> list[dict]:
    """Run ``rows`` one after another, appending each record to ``results`` (JSON lines) as it ends."""
    start = time.monotonic()
    records = []
    for row in rows:
        left = budget_s - (time.monotonic() - start)
        record = {"name": row.name, "kind": row.kind, "command": " ".join(row.command)}
        if left < 10:
            record.update(status="skipped", seconds=0.0, error=f"the check's budget of {budget_s:.0f} s was spent")
        else:
            began = time.monotonic()
            try:
                done = subprocess.run(
                    row.command,
                    check=False,
                    cwd=REPO_ROOT,
                    env=env,
                    capture_output=True,
                    text=True,
                    timeout=min(row.timeout_s, left),
                )
                output, status = done.stdout + done.stderr, "ok" if done.returncode == 0 else f"exit {done.returncode}"
            except subprocess.TimeoutExpired as error:
                output = "".join(
                    part.decode() if isinstance(part, bytes) else (part or "") for part in (error.stdout, error.stderr)
                )
                status = f"timeout after {error.timeout:.0f} s"
            except OSError as error:  # the command does not exist (no nvidia-smi)
                output, status = str(error), "not run"
            record.update(status=status, seconds=round(time.monotonic() - began, 1), tail=output[-3000:])
            if status != "ok":
                record["error"] = next((line for line in reversed(output.strip().splitlines()) if line.strip()), status)
            elif row.kind == "timing":
                record["timing"] = json.loads(output.strip().splitlines()[-1])
        with results.open("a") as file:
            file.write(json.dumps(record) + "\n")
        print(f"{row.name}: {record['status']} ({record['seconds']} s)", flush=True)
        records.append(record)
    return records


def time_lever(lever: str, device: str, quick: bool) -> dict:
    """One timing row: :func:`htmnet.perf.benchmark.benchmark` of the paper's network as bench.py
    builds it, and for the compiled row the relative difference of its output from eager's."""
    import torch
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate

    from htmnet.perf.benchmark import benchmark

    sizes = QUICK if quick else FULL
    height, width = sizes["image_size"]
    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="bench", overrides=[f"data.image_size=[{height},{width}]"])
    torch.manual_seed(0)
    net = instantiate(cfg.model)
    settings = TIMINGS[lever]
    record = benchmark(
        net,
        image_size=sizes["image_size"],
        batch_size=sizes["batch_size"],
        warmup=sizes["warmup"],
        repeats=sizes["repeats"],
        device=device,
        **settings,
    )
    summary = {
        "lever": lever,
        "device_name": record.get("device_name"),
        "image_size": sizes["image_size"],
        "batch_size": sizes["batch_size"],
        "inference_images_per_s": record["inference"]["images_per_s"],
        "train_images_per_s": record["train_step"]["images_per_s"],
        "peak_gib": record["inference"]["memory"]["peak_bytes"] / 2**30,
    }
    if settings.get("compile"):
        summary["compile_vs_eager"] = compiled_parity(net.to(device).eval(), sizes["image_size"], device)
    return summary


def compiled_parity(net, image_size: list[int], device: str) -> float:
    """max |compiled - eager| / max |eager| of one bf16-autocast forward pass."""
    import torch

    generator = torch.Generator().manual_seed(3)
    rgb = torch.rand(1, 3, *image_size, generator=generator).to(device)
    depth = (0.4 + torch.rand(1, 1, *image_size, generator=generator)).to(device)
    mask = torch.zeros_like(depth, dtype=torch.bool)
    with torch.no_grad(), torch.autocast(torch.device(device).type, dtype=torch.bfloat16):
        eager = net(rgb, depth, mask).float()
        compiled = torch.compile(net)(rgb, depth, mask).float()
    return float((compiled - eager).abs().max() / eager.abs().max())


def markdown_table(records: list[dict]) -> str:
    lines = ["| row | status | s | result |", "| --- | --- | ---: | --- |"]
    for record in records:
        timing = record.get("timing", {})
        result = record.get("error", "")
        if "inference_images_per_s" in timing:
            result = (
                f"{timing['inference_images_per_s']:.1f} img/s inference, {timing['train_images_per_s']:.1f} img/s "
                f"training, {timing['peak_gib']:.2f} GiB"
            )
            if "compile_vs_eager" in timing:
                result += f", compiled vs eager {timing['compile_vs_eager']:.1e}"
        lines.append(f"| {record['name']} | {record['status']} | {record['seconds']} | {result.replace('|', '/')} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO_ROOT / "outputs" / "gpu_check", help="folder of the records")
    parser.add_argument(
        "--budget-s", type=float, default=450.0, help="wall time for all rows (the device's limit is 10 min)"
    )
    parser.add_argument(
        "--dry-run", action="store_true", help="the loop with stand-in commands (a check of the script)"
    )
    parser.add_argument("--time", choices=list(TIMINGS), help="run one timing row and print its record")
    parser.add_argument("--device", default="cuda", choices=["cuda", "cpu"], help="with --time")
    parser.add_argument("--quick", action="store_true", help="with --time: a tiny image, one repeat")
    args = parser.parse_args()
    if args.time:
        print(json.dumps(time_lever(args.time, args.device, args.quick)))
        return
    args.out.mkdir(parents=True, exist_ok=True)
    results = args.out / "gpu_check.jsonl"
    if results.exists():
        results.rename(results.with_name(f"gpu_check.{time.strftime('%Y%m%d-%H%M%S')}.jsonl"))  # kept, not overwritten
    rows = plan(args.out)
    records = run_rows(dry_run(rows, results) if args.dry_run else rows, results, args.budget_s)
    print(markdown_table(records))
    print(f"written to {results}")
    sys.exit(0 if all(record["status"] == "ok" for record in records) else 1)


if __name__ == "__main__":
    main()
