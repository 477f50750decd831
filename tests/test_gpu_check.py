"""scripts/gpu_check.py's own logic on the CPU: the rows' order (correctness first, timings
after), each record written as its row ends, a failing row recorded with its error and the next
row run, the budget, and one timing row at a tiny size."""
from __future__ import annotations

import importlib.util
import json
import subprocess
import sys

from tests.helpers import REPO_ROOT, subprocess_env

SCRIPT = REPO_ROOT / "scripts" / "gpu_check.py"


def _load():
    spec = importlib.util.spec_from_file_location("gpu_check", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass looks its module up
    spec.loader.exec_module(module)
    return module


def test_plan_runs_the_correctness_checks_before_the_timings(tmp_path):
    rows = _load().plan(tmp_path)
    names = [row.name for row in rows]
    assert names == ["gpu", "cuda_tests", "smoke_htmnet", "smoke_default", "fp16_deterministic", "ddp", "predict",
                     "fp32 eager", "bf16 eager", "bf16 compile", "stream"]
    assert [row.kind for row in rows] == ["check"] * 7 + ["timing"] * 3 + ["check"]
    commands = {row.name: " ".join(row.command) for row in rows}
    assert "model=htmnet" in commands["smoke_htmnet"] and "trainer=gpu" in commands["smoke_htmnet"]
    assert (
        "trainer.precision=16-mixed" in commands["fp16_deterministic"]
        and "trainer.deterministic=true" in commands["fp16_deterministic"]
    )
    assert "trainer=ddp" in commands["ddp"] and "trainer.devices=1" in commands["ddp"]
    assert "scripts.bench_stream" in commands["stream"] and "--device cuda" in commands["stream"]
    assert str(tmp_path / "smoke_default" / "checkpoints" / "last.ckpt") in commands["stream"]
    if _load().shared_frame() is None:  # no shared camera frame: the row says so instead of running predict.py
        assert "no shared camera frame: set HTMNET_SHARED_DATA" in commands["predict"]
    else:
        assert "device=cuda" in commands["predict"] and str(tmp_path / "smoke_default") in commands["predict"]


def test_rows_are_written_one_at_a_time_and_a_failing_row_does_not_stop_the_next(tmp_path):
    gpu_check = _load()
    results = tmp_path / "gpu_check.jsonl"
    rows = gpu_check.dry_run(gpu_check.plan(tmp_path), results)
    failing = gpu_check.Row(
        "cuda_tests", "check", [sys.executable, "-c", "import sys; print('x'); sys.exit('3 failed')"], 30
    )
    rows[1] = failing
    records = gpu_check.run_rows(rows, results, budget_s=300)
    written = [json.loads(line) for line in results.read_text().splitlines()]
    assert written == records and len(written) == 11
    assert written[1]["status"] == "exit 1" and written[1]["error"] == "3 failed"
    seen = [json.loads(record["tail"])["rows_written"] for i, record in enumerate(written) if i != 1]
    assert seen == [0, 2, 3, 4, 5, 6, 7, 8, 9, 10]  # each row ran after the ones before it were written
    table = gpu_check.markdown_table(records)
    assert "| cuda_tests | exit 1 |" in table and table.count("\n") == 12


def test_a_timed_out_row_is_recorded_and_rows_past_the_budget_are_skipped(tmp_path):
    gpu_check = _load()
    results = tmp_path / "gpu_check.jsonl"
    slow = gpu_check.Row(
        "slow", "check", [sys.executable, "-c", "import time; print('started', flush=True); time.sleep(30)"], 1
    )
    late = gpu_check.Row("late", "check", [sys.executable, "-c", "pass"], 30)
    records = gpu_check.run_rows([slow, late], results, budget_s=10.6)  # a row needs 10 s of it left to start
    assert records[0]["status"] == "timeout after 1 s" and "started" in records[0]["tail"]
    assert records[1]["status"] == "skipped" and "budget of 11 s" in records[1]["error"]


def test_dry_run_of_the_script_writes_every_row_and_keeps_an_earlier_record(tmp_path):
    (tmp_path / "gpu_check.jsonl").write_text('{"name": "earlier"}\n')
    done = subprocess.run(
        [sys.executable, str(SCRIPT), "--dry-run", "--out", str(tmp_path)],
        check=False,
        cwd=REPO_ROOT,
        env=subprocess_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert len((tmp_path / "gpu_check.jsonl").read_text().splitlines()) == 11
    assert [p.read_text() for p in tmp_path.glob("gpu_check.*.jsonl")] == ['{"name": "earlier"}\n']
    assert "| bf16 compile | ok |" in done.stdout


def test_one_timing_row_measures_the_papers_network_on_the_cpu():
    gpu_check = _load()
    record = gpu_check.time_lever("fp32 eager", device="cpu", quick=True)
    assert record["lever"] == "fp32 eager" and record["image_size"] == [32, 48]
    assert record["inference_images_per_s"] > 0 and record["train_images_per_s"] > 0
