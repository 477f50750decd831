"""The record of :func:`htmnet.perf.benchmark.benchmark` on disk and on screen: ``bench.json``
(written beside a run's ``metrics.json``, read back by the sweep tables) and the lines and
Markdown table ``bench.py`` prints."""
from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from htmnet.core.errors import UserInputError
from htmnet.core.files import write_new_json

BENCH_FILE = "bench.json"


def format_levers_table(records: Sequence[dict[str, Any]]) -> str:
    """The rows of :func:`benchmark_levers` as a Markdown table (gain of each lever visible)."""
    lines = [
        "| lever | inference img/s | x first row | % of matmul bound | train img/s | x first row |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for record in records:
        training, speedup = record["train_step"], record["speedup"]
        train = f"{training['images_per_s']:.2f} | {speedup['train_step']:.2f}" if training else "- | -"
        lines.append(
            f"| {record['lever']} | {record['inference']['images_per_s']:.2f} | {speedup['inference']:.2f} | "
            f"{100 * record['fraction_of_matmul']:.1f} | {train} |"
        )
    return "\n".join(lines)


def write_bench_json(folder: str | Path, record: dict[str, Any]) -> Path:
    """Write ``record`` as ``folder/bench.json`` (never over an existing one: a numbered name instead)."""
    return write_new_json(folder, Path(BENCH_FILE).stem, record)


def read_bench_json(path: str | Path) -> dict[str, Any]:
    """Read a ``bench.json`` written by :func:`write_bench_json`, checking the fields the tables use."""
    path = Path(path)
    try:
        record = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise UserInputError(f"{path}: not valid JSON ({error}); delete it and rerun `python bench.py`") from error
    missing = [key for key in ("params_m", "inference", "device_name", "precision") if key not in record]
    if missing or "images_per_s" not in record.get("inference", {}):
        raise UserInputError(
            f"{path}: not a bench.json of htmnet.perf.benchmark (missing {missing or ['inference.images_per_s']})"
        )
    return record


def _megabytes(memory: dict[str, Any]) -> str:
    return f"{memory['peak_bytes'] / 2**20:.0f} MiB ({memory['scope']})"


def format_bench_report(record: dict[str, Any]) -> str:
    """The record as a few readable lines: device, size, FLOPs, throughput against the matmul peak."""
    height, width = record["image_size"]
    inference = record["inference"]
    matmul = record["matmul"]
    lines = [
        f"device:      {record['device_name']} [{record['device']}], precision {record['precision']}, "
        f"compile={record['compile']}, channels_last={record['channels_last']}, "
        f"fold_bn={record.get('fold_bn', False)}, "
        f"fused_attention={record.get('fused_attention', False)}, freeze={record.get('freeze', False)}, "
        f"reuse_freed_memory={record.get('reuse_freed_memory', False)}, torch {record['torch_version']}",
        f"model:       {record['model']}, {record['params_m']:.3f} M parameters "
        f"({record['trainable_params']:,} trainable)",
        f"input:       {width}x{height}, batch {record['batch_size']}, "
        f"median of {record['repeats']} after {record['warmup']} warm-up",
        f"forward:     {record['gflops_per_image']:.2f} GFLOPs/image (FlopCounterMode)"
        + "".join(f", {name} {value:.2f}" for name, value in record["gflops_by_module"].items()),
        f"inference:   {inference['images_per_s']:.2f} img/s ({inference['seconds_per_batch'] * 1e3:.1f} ms/batch), "
        f"peak memory {_megabytes(inference['memory'])}",
        f"arithmetic:  {record['achieved_gflops_per_s']:.1f} GFLOP/s achieved "
        f"vs {matmul['gflops_per_s']:.1f} GFLOP/s "
        f"dense {matmul['size']}x{matmul['size']} {matmul['dtype']} matmul "
        f"({100 * record['fraction_of_matmul']:.1f} %)",
    ]
    training = record["train_step"]
    if training is None:
        lines.append("training:    not measured (train_step=false or no trainable parameters)")
    else:
        lines.append(
            f"training:    {training['images_per_s']:.2f} img/s ({training['seconds_per_batch'] * 1e3:.1f} ms/step, "
            f"forward+backward+AdamW), peak memory {_megabytes(training['memory'])}"
        )
    if "levers" in record:
        lines += [
            f"levers (the lines above are the fastest, {record['lever']!r}):",
            format_levers_table(record["levers"]),
        ]
    return "\n".join(lines)
