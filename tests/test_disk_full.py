"""A full disk is one line, not a traceback; what was written before is kept; a sweep trains such a
job on from its last.ckpt.

The full disk is real: ``train.py`` runs under a file-size limit (``RLIMIT_FSIZE``, with
``SIGXFSZ`` ignored, so a write past it fails with ``EFBIG`` as one into a full disk fails with
``ENOSPC``), and the free-space check meets this machine's real free space.
"""
from __future__ import annotations

import json
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra.core.utils import JobReturn, JobStatus

from htmnet.core.files import DiskFullError
from htmnet.sweeps.callback import SweepTables
from htmnet.sweeps.resume import job_resume_point
from htmnet.train.checkpointing import AtomicCheckpointIO
from tests.helpers import REPO_ROOT, TINY_RUN, subprocess_env
from tests.test_sweeps import fake_job, fake_sweep, job_config

FILE_SIZE_LIMIT = 300_000  # bytes: the tiny run's logs and configs fit, its 640 kB checkpoints do not


def limit_file_size() -> None:
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # inherited through exec: a write past the limit fails instead
    resource.setrlimit(resource.RLIMIT_FSIZE, (FILE_SIZE_LIMIT, FILE_SIZE_LIMIT))


@pytest.mark.slow
def test_a_run_whose_checkpoint_does_not_fit_ends_with_one_line_and_no_half_file(tmp_path: Path):
    result = subprocess.run([sys.executable, str(REPO_ROOT / "train.py"), *TINY_RUN, "logger=none",
                             f"hydra.run.dir={tmp_path}"], cwd=REPO_ROOT, env=subprocess_env(PYTHONWARNINGS="ignore"),
                            capture_output=True, text=True, timeout=600, preexec_fn=limit_file_size)
    last = tmp_path / "checkpoints" / "last.ckpt"
    assert result.returncode == 2, result.stderr[-3000:]
    assert "Traceback" not in result.stderr
    assert result.stderr.strip().splitlines()[-1] == (
        f"error: {last}: cannot be written, file too large (errno EFBIG); the files written before are kept, "
        "last.ckpt included: free space (or write elsewhere) and resume")
    assert list((tmp_path / "checkpoints").iterdir()) == []  # neither a half checkpoint nor its temporary
    assert not (tmp_path / "metrics.json").exists()


def test_a_checkpoint_is_not_started_without_twice_its_size_free(tmp_path: Path):
    path = tmp_path / "last.ckpt"
    io = AtomicCheckpointIO()
    io.save_checkpoint({"global_step": 1, "weights": torch.ones(10)}, path)
    larger_than_the_disk = torch.empty(1 << 50, dtype=torch.uint8, device="meta")  # a petabyte, never allocated
    with pytest.raises(DiskFullError) as error:
        io.save_checkpoint({"global_step": 2, "weights": larger_than_the_disk}, path)
    assert str(error.value).startswith(
        f"{path}: not written, "
    ) and "MB free on its disk and it needs 2251799813.7 MB" in str(error.value)
    assert torch.load(path, weights_only=True)["global_step"] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["last.ckpt"]


def test_a_sweep_job_failed_for_a_full_disk_resumes_from_its_last_checkpoint(tmp_path: Path):
    sweep = fake_sweep(tmp_path / "sweep", "bfm_depth", {"bfm.depth": "2"}, ["sweep=bfm_depth"])
    job = fake_job(sweep, 0, ["bfm.depth=2", "sweep=bfm_depth"], status=None)
    (job / "checkpoints").mkdir()
    (job / "checkpoints" / "last.ckpt").write_bytes(b"the whole state of step 40")
    callback = SweepTables(sweep="bfm_depth")
    config = job_config(sweep, 0, ["bfm.depth=2", "sweep=bfm_depth"])
    callback.on_job_start(config, task_function=None)
    full = DiskFullError(f"{job / 'metrics.json'}: cannot be written, no space left on device (errno ENOSPC)")
    callback.on_job_end(config, JobReturn(status=JobStatus.FAILED, _return_value=full))
    status = json.loads((job / "status.json").read_text())
    assert status["status"] == "FAILED" and status["resumable"] is True

    resumed = job_config(sweep, 0, ["bfm.depth=2", "sweep=bfm_depth", f"sweep.resume={sweep}"])
    resumed.sweep = {"resume": str(sweep)}
    callback.on_job_start(resumed, task_function=None)
    assert not (job / "failed-1").exists()  # not moved aside as a failed attempt would be
    assert job_resume_point(resumed, job) == (None, str(job / "checkpoints" / "last.ckpt"))
    assert (job / "checkpoints" / "last.ckpt").read_bytes() == b"the whole state of step 40"
