"""One writer per folder: a second process into a working run folder is refused and the first
completes untouched; stale locks are taken over; result files never replace one another;
predict.py does not write into a folder that holds files unless asked to.

The second processes are real: a ``train.py`` beside a working one, a process killed with a lock.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from htmnet.core import files
from htmnet.core.errors import UserInputError
from htmnet.core.files import write_new_json
from htmnet.core.folder_lock import LOCK_NAME, FolderLock
from tests.helpers import REPO_ROOT, TINY_RUN, subprocess_env
from tests.test_checkpoint_files import FORMAT_0
from tests.test_predict import _run_predict

ENV = subprocess_env(
    PYTHONWARNINGS="ignore", PYTHONPATH=os.pathsep.join([str(REPO_ROOT), os.environ.get("PYTHONPATH", "")])
)


def hold_lock(folder: Path, then: str) -> subprocess.Popen:
    """A second process that takes ``folder``'s lock, prints ``locked`` and then runs the code ``then``."""
    script = textwrap.dedent(f"""
        import os, signal, time
        from htmnet.core.folder_lock import FolderLock
        FolderLock({str(folder)!r}, "hydra.run.dir").acquire()
        print("locked", flush=True)
        {then}
    """)
    process = subprocess.Popen(
        [sys.executable, "-c", script], cwd=REPO_ROOT, env=ENV, stdout=subprocess.PIPE, text=True
    )
    assert process.stdout.readline().strip() == "locked"
    return process


@pytest.mark.slow
def test_a_second_train_into_a_working_run_folder_is_refused_and_the_first_completes(tmp_path: Path):
    folder, go_on = tmp_path / "run", tmp_path / "go-on"
    first = subprocess.Popen(
        [
            sys.executable,
            str(REPO_ROOT / "train.py"),
            *TINY_RUN,
            "trainer.max_epochs=1",
            "logger=none",
            f"hydra.run.dir={folder}",
            "+callbacks.hold._target_=tests.helpers.injection.WaitForFile",
            "+callbacks.hold.at_step=1",
            f"+callbacks.hold.path={go_on}",
        ],
        cwd=REPO_ROOT,
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 300
    while not (folder / "checkpoints" / "last.ckpt").is_file() and first.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)  # the first run is at step 1 now, held there until go_on exists
    owner = json.loads((folder / LOCK_NAME).read_text())
    assert owner["pid"] == first.pid and owner["host"] == socket.gethostname()
    config_before = (folder / ".hydra" / "config.yaml").read_bytes()

    second = subprocess.run(
        [sys.executable, str(REPO_ROOT / "train.py"), *TINY_RUN, "seed=7", f"hydra.run.dir={folder}"],
        cwd=REPO_ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=300,
    )
    go_on.touch()
    assert second.returncode == 2, second.stderr[-3000:]
    owner = f"(pid {first.pid} on {socket.gethostname()}, since "
    assert second.stderr.strip().splitlines()[-1].startswith(
        f"error: {folder}: another htmnet process works in this folder {owner}"
    )
    assert "Traceback" not in second.stderr
    assert (folder / ".hydra" / "config.yaml").read_bytes() == config_before  # nothing of the second run written

    _, stderr = first.communicate(timeout=600)
    assert first.returncode == 0, stderr[-3000:]
    assert [path.name for path in folder.glob("metrics*.json")] == ["metrics.json"]
    assert json.loads((folder / "metrics.json").read_text())["seed"] == 42
    assert not (folder / LOCK_NAME).exists()  # released as the first run ended


def test_a_live_process_keeps_its_lock_and_a_killed_one_leaves_it_to_the_next(tmp_path: Path):
    folder = tmp_path / "run"
    live = hold_lock(folder, "time.sleep(600)")
    try:
        with pytest.raises(UserInputError) as refused:
            FolderLock(folder, "hydra.run.dir").acquire()
        assert f"(pid {live.pid} on {socket.gethostname()}, since " in str(refused.value)
        assert str(refused.value).endswith(
            f"choose another hydra.run.dir, or wait for it to end (if it is gone, delete {folder / LOCK_NAME})"
        )
    finally:
        live.send_signal(signal.SIGKILL)
        live.wait(timeout=60)
    assert json.loads((folder / LOCK_NAME).read_text())["pid"] == live.pid  # SIGKILL: no clean-up ran
    lock = FolderLock(folder, "hydra.run.dir").acquire()  # a dead process of this host: taken over
    assert json.loads((folder / LOCK_NAME).read_text())["pid"] == os.getpid()
    lock.release()
    assert not (folder / LOCK_NAME).exists() and sorted(p.name for p in folder.iterdir()) == []


def test_a_lock_of_another_host_is_kept_unless_it_is_an_earlier_run_of_this_slurm_job(tmp_path: Path, monkeypatch):
    (tmp_path / LOCK_NAME).write_text(
        json.dumps({"host": "node-17", "pid": 4242, "slurm_job": "9001", "since": "2026-12-21 08:00:00"})
    )
    with pytest.raises(UserInputError, match=r"another htmnet process works in this folder \(pid 4242 on node-17, "):
        FolderLock(tmp_path, "hydra.run.dir").acquire()
    monkeypatch.setenv("SLURM_JOB_ID", "9001")  # the same job, requeued onto another node
    FolderLock(tmp_path, "hydra.run.dir").acquire().release()


def test_a_process_ending_with_an_error_releases_its_lock(tmp_path: Path):
    process = hold_lock(tmp_path, "raise SystemExit(2)")
    assert process.wait(timeout=60) == 2
    assert not (tmp_path / LOCK_NAME).exists()


def test_result_files_written_at_the_same_instant_never_replace_one_another(tmp_path: Path, monkeypatch):
    """Another process's metrics.json appears while this one writes its own (between the check for a
    free name and the file's arrival): both survive."""
    real_fsync = os.fsync

    def other_writer_finishes_first(descriptor: int) -> None:
        real_fsync(descriptor)
        if not (tmp_path / "metrics.json").exists():
            (tmp_path / "metrics.json").write_text('{"writer": "other"}\n')

    monkeypatch.setattr(files.os, "fsync", other_writer_finishes_first)
    path = write_new_json(tmp_path, "metrics", {"writer": "this"})
    assert path.name == "metrics-1.json" and json.loads(path.read_text()) == {"writer": "this"}
    assert json.loads((tmp_path / "metrics.json").read_text()) == {"writer": "other"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics-1.json", "metrics.json"]  # no temporary left


def test_predict_into_a_folder_that_holds_files_is_refused_unless_overwrite(tmp_path: Path, monkeypatch, capsys):
    import cv2

    cv2.imwrite(str(tmp_path / "0001-rgb.png"), np.full((32, 32, 3), 90, np.uint8))
    cv2.imwrite(str(tmp_path / "0001-depth.png"), np.full((32, 32), 800, np.uint16))
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    (out_dir / "frames.csv").write_text("an earlier run's frames\n")
    command = [
        f"ckpt_path={FORMAT_0}",
        f"rgb={tmp_path / '0001-rgb.png'}",
        f"depth={tmp_path / '0001-depth.png'}",
        f"out_dir={out_dir}",
    ]
    status, stderr = _run_predict(monkeypatch, capsys, *command)
    assert status == 2
    assert stderr.strip().splitlines()[-1] == (
        f"error: out_dir={out_dir} already holds 1 files (e.g. frames.csv); refused, so that they are neither "
        "overwritten nor mixed with this run's: choose a new out_dir, or pass overwrite=true"
    )
    assert sorted(p.name for p in out_dir.iterdir()) == ["frames.csv"]
    status, stderr = _run_predict(monkeypatch, capsys, *command, "overwrite=true")
    assert status == 0, stderr
    assert (out_dir / "0001-rgb_depth.npy").is_file() and (
        out_dir / "frames.csv"
    ).read_text() == "an earlier run's frames\n"
