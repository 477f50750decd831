"""Killed runs resume to the same result, checkpoints are never half-written, NaN losses stop the run.

The kills are real: ``SIGKILL`` to a sweep's ``train.py`` during a job, and to a process in the
middle of writing a checkpoint (single runs killed, preempted and resumed: tests/test_preemption.py).
"""
from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch
from filelock import FileLock
from omegaconf import OmegaConf

from htmnet.core.errors import UserInputError
from htmnet.core.files import PendingFile, atomic_open, atomic_path, atomic_write_text, temporary_path
from htmnet.data.resumable import EpochShuffleSampler, ResumableDataLoader
from htmnet.models.checkpoint import load_network, read_checkpoint
from htmnet.sweeps.callback import SweepTables
from htmnet.sweeps.resume import check_same_sweep, job_resume_point
from tests.helpers import REPO_ROOT, session_shared_folder, subprocess_env
from tests.helpers.pipeline import run_script
from tests.helpers.resume import assert_same_state, kill_when, logged_losses, saved_step, wait_for_step, wait_until
from tests.test_sweeps import BASIC_SWEEPER, CHEAP, METRICS, fake_job, fake_sweep, job_config, read_markdown_table

# the environment of the shared smoke run (conftest.smoke_run): same threads, so the same float sums
ENV = subprocess_env(PYTHONWARNINGS="ignore", PYTHONUNBUFFERED="1")
# a smaller run where no comparison with the shared smoke run is needed
TINY = ["debug=smoke", "data.image_size=[16,16]", "trainer.limit_val_batches=1", "trainer.limit_test_batches=1",
        "logger=none", "callbacks.validation_images=null"]


# ---------------------------------------------------------------- atomic files

def test_atomic_open_replaces_only_a_whole_file(tmp_path: Path):
    path = atomic_write_text(tmp_path / "status.json", "old")
    with pytest.raises(RuntimeError, match="disk full"):
        with atomic_open(path, "w") as handle:
            handle.write("half of the new")
            raise RuntimeError("disk full")
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["status.json"]  # the temporary is gone
    # a temporary left by a killed process (no such pid) is removed by the next write of that file
    stale = tmp_path / ".status.json.999999999.tmp"
    stale.write_text("half")
    atomic_write_text(path, "new")
    assert path.read_text() == "new" and not stale.exists()
    assert temporary_path(path).name == f".status.json.{os.getpid()}.tmp"


def test_atomic_path_renames_a_whole_file_and_keeps_its_suffix_when_asked(tmp_path: Path):
    video = tmp_path / "completed.mp4"
    video.write_bytes(b"old")
    with pytest.raises(RuntimeError, match="encoder died"):
        with atomic_path(video, keep_suffix=True) as tmp:
            assert tmp.name == f".completed.mp4.{os.getpid()}.tmp.mp4"  # a writer that picks the format by suffix
            tmp.write_bytes(b"half")
            raise RuntimeError("encoder died")
    assert video.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["completed.mp4"]
    stale = tmp_path / ".completed.mp4.999999999.tmp.mp4"  # left by a killed process
    stale.write_bytes(b"half")
    pending = PendingFile(video, keep_suffix=True)  # written piece by piece over a run, renamed at the end
    assert not stale.exists()
    pending.tmp.write_bytes(b"new")
    assert video.read_bytes() == b"old"
    assert pending.commit() == video and video.read_bytes() == b"new"
    assert [p.name for p in tmp_path.iterdir()] == ["completed.mp4"]


@pytest.mark.slow
def test_sigkill_while_writing_a_checkpoint_keeps_the_previous_one(tmp_path: Path):
    """A process writes last.ckpt through the Trainer's checkpoint plugin, then starts a second
    write that stalls half-way (a slow disk); SIGKILL then leaves the first checkpoint whole."""
    last = tmp_path / "last.ckpt"
    script = textwrap.dedent(f"""
        import sys, time, torch
        from htmnet.train.checkpointing import AtomicCheckpointIO
        io = AtomicCheckpointIO()
        io.save_checkpoint({{"global_step": 1, "weights": torch.ones(1000)}}, {str(last)!r})
        real_save = torch.save
        def stalled_save(obj, handle):
            handle.write(b"PK half a zip archive")
            handle.flush()
            print("writing", flush=True)
            time.sleep(600)
        torch.save = stalled_save
        io.save_checkpoint({{"global_step": 2, "weights": torch.zeros(1000)}}, {str(last)!r})
    """)
    process = subprocess.Popen([sys.executable, "-c", script], cwd=REPO_ROOT, env={**ENV, "PYTHONPATH": "src"},
                               stdout=subprocess.PIPE, text=True)
    assert process.stdout.readline().strip() == "writing"
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=60)
    kept = torch.load(last, weights_only=False)
    assert kept["global_step"] == 1 and torch.equal(kept["weights"], torch.ones(1000))
    assert (tmp_path / f".last.ckpt.{process.pid}.tmp").read_bytes() == b"PK half a zip archive"


def test_truncated_and_foreign_checkpoints_are_one_line_errors(smoke_checkpoint: Path, tmp_path: Path):
    truncated = tmp_path / "truncated.ckpt"
    truncated.write_bytes(smoke_checkpoint.read_bytes()[: 1 << 20])
    foreign = tmp_path / "foreign.ckpt"
    torch.save({"state_dict": {"w": torch.zeros(2)}}, foreign)
    weights_only = tmp_path / "weights.ckpt"
    full = torch.load(smoke_checkpoint, map_location="cpu", weights_only=False)
    torch.save({k: v for k, v in full.items() if k in ("state_dict", "hyper_parameters")}, weights_only)
    for path, expected in ((truncated, "cannot read checkpoint"), (foreign, "is not an htmnet checkpoint")):
        with pytest.raises(UserInputError, match=expected) as error:
            read_checkpoint(path)
        assert str(path) in str(error.value) and "\n" not in str(error.value)
    assert read_checkpoint(weights_only)["state_dict"]
    with pytest.raises(UserInputError, match="no training state"):
        read_checkpoint(weights_only, resumable=True)


@pytest.mark.slow
def test_inference_loads_a_checkpoint_without_the_lightning_module(smoke_checkpoint: Path):
    """``htmnet.load`` builds the network from the stored config through the one loader: the
    training layer (the LightningModule, its losses and metrics) is not even imported."""
    script = textwrap.dedent(f"""
        import sys, numpy as np, htmnet
        completer = htmnet.load({str(smoke_checkpoint)!r})
        depth = np.full((48, 64), 0.8, np.float32)
        depth[10:20, 10:30] = 0
        completed = completer.complete(np.full((48, 64, 3), 128, np.uint8), depth)
        print(completed.shape, bool(np.isfinite(completed).all()), type(completer.net).__name__,
              sorted(name for name in sys.modules if name.startswith("htmnet.train")))
    """)
    result = subprocess.run([sys.executable, "-c", script], cwd=REPO_ROOT, env={**ENV, "PYTHONPATH": "src"},
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.split() == ["(48,", "64)", "True", "SensorMergeNet", "[]"]


def test_checkpoint_loader_gives_the_trained_weights_and_refuses_other_networks(smoke_checkpoint: Path,
                                                                                 tmp_path: Path):
    from htmnet.train.module import DepthCompletionModule

    full = torch.load(smoke_checkpoint, map_location="cpu", weights_only=False)
    stored = load_network(smoke_checkpoint)
    assert stored.data["image_size"] == [64, 80] and stored.hyper_parameters["metrics_protocol"] == "tdcnet"
    weights = {f"net.{key}": value for key, value in stored.net.state_dict().items()}
    assert weights.keys() == full["state_dict"].keys()
    assert all(torch.equal(value, full["state_dict"][key]) for key, value in weights.items())
    module = DepthCompletionModule.from_checkpoint(smoke_checkpoint)  # eval.py's module wraps the same network
    assert all(torch.equal(value, full["state_dict"][key]) for key, value in module.state_dict().items())

    reshaped = {**full, "state_dict": dict(full["state_dict"])}
    last_bias = [key for key in full["state_dict"] if key.endswith(".bias")][-1]
    reshaped["state_dict"][last_bias] = torch.zeros(3, *full["state_dict"][last_bias].shape)
    foreign_model = {**full, "hyper_parameters": {**full["hyper_parameters"], "config": {
        **full["hyper_parameters"]["config"], "model": {"_target_": "htmnet.models.NoSuchNet"}}}}
    for name, checkpoint, expected in (
        ("reshaped", reshaped, "weights do not match the network its config describes (RuntimeError"),
        ("foreign-model", foreign_model, "its stored model config does not build with this version of htmnet"),
    ):
        path = tmp_path / f"{name}.ckpt"
        torch.save(checkpoint, path)
        with pytest.raises(UserInputError, match=re.escape(expected)) as error:
            load_network(path)
        assert str(error.value).startswith(f"{path}: ") and "\n" not in str(error.value)


# ---------------------------------------------------------------- exact resume

def test_epoch_order_depends_on_seed_and_epoch_only_and_resumes_mid_epoch():
    dataset = list(range(10))
    loader = ResumableDataLoader(dataset, sampler=EpochShuffleSampler(10, seed=7), batch_size=3)
    loader.sampler.set_epoch(2)
    epoch2 = [batch.tolist() for batch in loader]
    assert sorted(sum(epoch2, [])) == dataset and [len(b) for b in epoch2] == [3, 3, 3, 1]
    assert sum(epoch2, []) == EpochShuffleSampler(10, seed=7).order(2).tolist()
    assert sum(epoch2, []) != EpochShuffleSampler(10, seed=7).order(3).tolist()
    assert sum(epoch2, []) != EpochShuffleSampler(10, seed=8).order(2).tolist()

    # a checkpoint after two batches of epoch 2; a new process resumes from its state
    partial = iter(loader)
    first_two = [next(partial).tolist(), next(partial).tolist()]
    state = loader.state_dict()
    assert state == {"epoch": 2, "batches_served": 2, "num_samples": 10, "batch_size": 3, "seed": 7}
    resumed = ResumableDataLoader(dataset, sampler=EpochShuffleSampler(10, seed=7), batch_size=3)
    resumed.load_state_dict(state)
    resumed.sampler.set_epoch(2)  # what Lightning calls as the resumed epoch starts
    rest = [batch.tolist() for batch in resumed]
    assert first_two + rest == epoch2
    assert resumed.state_dict() == {"epoch": 2, "batches_served": 4, "num_samples": 10, "batch_size": 3, "seed": 7}
    resumed.sampler.set_epoch(3)  # the next epoch is whole again
    assert len(list(resumed)) == 4


@pytest.mark.parametrize(("key", "num_samples", "batch_size", "seed", "setting"), [
    ("num_samples", 12, 3, 7, "the training set's length (data.num_train, or the dataset's files)"),
    ("batch_size", 10, 4, 7, "data.batch_size"),
    ("seed", 10, 3, 8, "seed"),
])
def test_a_stored_data_position_is_refused_by_a_loader_that_would_shift_it(key, num_samples, batch_size, seed, setting):
    state = {"epoch": 2, "batches_served": 2, "num_samples": 10, "batch_size": 3, "seed": 7}
    other = ResumableDataLoader(list(range(num_samples)), sampler=EpochShuffleSampler(num_samples, seed=seed),
                                batch_size=batch_size)
    with pytest.raises(UserInputError) as error:
        other.load_state_dict(state)
    assert str(error.value) == (
        f"the checkpoint's place in the training data was stored with {key}={state[key]}, this run has "
        f"{dict(num_samples=num_samples, batch_size=batch_size, seed=seed)[key]}: resuming would serve other samples "
        f"than the interrupted run; resume with {setting} as it was, or train a new run")
    assert other.sampler.start == 0  # nothing restored
    old = {"epoch": 2, "batches_served": 2}  # a checkpoint of before the settings were stored: taken as it is
    other.load_state_dict(old)
    assert (other.sampler.epoch, other.sampler.start) == (2, 2 * batch_size)


def test_a_data_position_that_ddp_cannot_restore_is_said():
    from torch.utils.data.distributed import DistributedSampler

    dataset = list(range(10))
    loader = ResumableDataLoader(dataset, sampler=DistributedSampler(dataset, num_replicas=2, rank=0), batch_size=3)
    with pytest.warns(UserWarning, match=r"place in the training data \(epoch 2, batch 2\) is not restored: under DDP"):
        loader.load_state_dict({"epoch": 2, "batches_served": 2, "num_samples": 10, "batch_size": 3, "seed": 7})


@pytest.mark.slow
def test_resume_refuses_a_checkpoint_of_another_network(smoke_checkpoint: Path, tmp_path: Path, monkeypatch, capsys):
    result = run_script(monkeypatch, capsys, "train.py", *TINY, "bfm.depth=2", f"ckpt_path={smoke_checkpoint}",
                        f"hydra.run.dir={tmp_path}")
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1] == (
        f"error: {smoke_checkpoint} was trained with another network (its stored model config differs from this "
        "run's): resume with the same model / encoder / fusion / decoder / bfm settings as the run that wrote it")
    assert not (tmp_path / "checkpoints").exists()


def test_resume_takes_either_merge_rule_and_a_checkpoint_written_before_the_key(smoke_checkpoint: Path,
                                                                                 tmp_path: Path):
    from htmnet.app.pipeline import check_resumable

    checkpoint = torch.load(smoke_checkpoint, map_location="cpu", weights_only=False)
    cfg = OmegaConf.create(checkpoint["hyper_parameters"]["config"])
    assert cfg.model.merge == "blend"
    del checkpoint["hyper_parameters"]["config"]["model"]["merge"]  # as a run of before model.merge wrote it
    torch.save(checkpoint, tmp_path / "before-merge.ckpt")
    check_resumable(cfg, tmp_path / "before-merge.ckpt")
    cfg.model.merge = "select"  # training always blends: the rule changes nothing a resume restores
    check_resumable(cfg, smoke_checkpoint)
    cfg.model.object_gate = not cfg.model.object_gate  # a setting of the network itself is still refused
    with pytest.raises(UserInputError, match="was trained with another network"):
        check_resumable(cfg, tmp_path / "before-merge.ckpt")


# ---------------------------------------------------------------- non-finite loss

@pytest.mark.slow
def test_non_finite_loss_stops_the_run_and_keeps_the_last_good_checkpoint(tmp_path: Path, monkeypatch, capsys):
    result = run_script(
        monkeypatch,
        capsys,
        "train.py",
        *TINY,
        "callbacks.last_checkpoint.every_n_train_steps=1",
        "+callbacks.poison._target_=tests.helpers.injection.PoisonBatch",
        "+callbacks.poison.at_step=4",
        f"hydra.run.dir={tmp_path}",
    )
    assert result.returncode == 2, result.stderr[-3000:]
    assert "Traceback" not in result.stderr
    line = result.stderr.strip().splitlines()[-1]
    assert line.startswith("error: training loss term '") and " at step 4 (epoch 1, batch 1); the run stops" in line
    term = line.split("'")[1]
    assert term != "loss"  # the term of eq. 9 that went non-finite, not only the total
    last = torch.load(tmp_path / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    assert last["global_step"] == 4  # the state after step 3, the last good one
    assert all(torch.isfinite(v).all() for v in last["state_dict"].values() if v.is_floating_point())
    assert not (tmp_path / "metrics.json").exists()


# ---------------------------------------------------------------- sweeps: resume, and submitit's local executor

def sweep_arguments(sweep_dir_override: str, *extra: str, rows: str = "bf2,bf4,bf6") -> list[str]:
    """``train.py``'s arguments for a bfm_depth smoke sweep of the BF ``rows`` (three jobs) of two 2-step epochs per
    job, last.ckpt after every step."""
    steps = [override for override in CHEAP if not override.startswith(("trainer.max_epochs", "trainer.limit_train"))]
    return ["--multirun", "sweep=bfm_depth", f"sweep/bfm_depth_variant={rows}", "debug=smoke", *steps,
            "trainer.max_epochs=2", "trainer.limit_train_batches=2", "callbacks.last_checkpoint.every_n_train_steps=1",
            sweep_dir_override, *extra]


def sweep_command(sweep_dir_override: str, *extra: str, rows: str = "bf2,bf4,bf6") -> list[str]:
    """:func:`sweep_arguments`'s sweep as its own ``train.py`` process."""
    return [sys.executable, str(REPO_ROOT / "train.py"), *sweep_arguments(sweep_dir_override, *extra, rows=rows)]


def table_rows(sweep_dir: Path) -> list[dict[str, str]]:
    return read_markdown_table(sweep_dir / "table.md")


@pytest.fixture(scope="session")
def uninterrupted_sweep(tmp_path_factory) -> Path:
    """The folder of one uninterrupted :func:`sweep_command` sweep: what the killed and resumed sweeps must end as.
    Run once per test session and shared by the pytest-xdist workers under a file lock (as ``smoke_run``)."""
    root = session_shared_folder(tmp_path_factory)
    full, done = root / "uninterrupted-sweep", root / "uninterrupted-sweep.done"
    with FileLock(str(root / "uninterrupted-sweep.lock")):
        if not done.is_file():
            shutil.rmtree(full, ignore_errors=True)  # a sweep that failed in another worker
            result = subprocess.run(sweep_command(f"hydra.sweep.dir={full}"), cwd=REPO_ROOT, env=ENV,
                                    capture_output=True, text=True, timeout=900)
            assert result.returncode == 0, result.stderr[-3000:]
            done.touch()
    return full


def assert_job_resumed_like_the_uninterrupted_one(job: Path, reference: Path, from_step: int) -> None:
    """The resumed job ``job`` logged no step before ``from_step`` and ended with ``reference``'s weights, optimiser
    and scheduler state bit for bit, its losses at the steps it logged and its test metrics."""
    resumed, expected = (torch.load(folder / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
                         for folder in (job, reference))
    for key in ("state_dict", "optimizer_states", "lr_schedulers"):
        assert_same_state(resumed[key], expected[key], key)
    assert recorded_metrics(job) == recorded_metrics(reference)
    full_log = logged_losses(reference)
    assert sorted(full_log) == [0, 1, 2, 3]
    assert logged_losses(job) == {step: loss for step, loss in full_log.items() if step >= from_step}


def recorded_metrics(job: Path) -> dict[str, float]:
    return json.loads((job / "metrics.json").read_text())["metrics"]


def job_states(sweep: Path) -> dict[int, str]:
    """``{job number: status}`` of the jobs of a sweep folder that have a status.json."""
    return {int(path.parent.name): json.loads(path.read_text())["status"] for path in sweep.glob("*/status.json")}


@pytest.mark.slow
def test_sweep_killed_during_job_2_resumes_to_the_uninterrupted_table(uninterrupted_sweep: Path, tmp_path: Path,
                                                                      monkeypatch, capsys):
    full, killed = uninterrupted_sweep, tmp_path / "killed"
    process = subprocess.Popen(sweep_command(f"hydra.sweep.dir={killed}"), cwd=REPO_ROOT, env=ENV,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    held = kill_when(process, killed / "1" / "checkpoints" / "last.ckpt", step=2)
    assert job_states(killed) == {0: "COMPLETED", 1: "RUNNING"} and not (killed / "2").exists()
    done = (killed / "0" / "metrics.json").read_bytes()

    result = run_script(monkeypatch, capsys, "train.py", *sweep_arguments(f"sweep.resume={killed}"))
    assert result.returncode == 0, result.stderr[-3000:]
    log = (killed / "0" / "train.log").read_text() + (killed / "1" / "train.log").read_text()
    assert "job already completed (status.json); skipped" in log
    assert f"resuming the unfinished job from {killed / '1' / 'checkpoints' / 'last.ckpt'}" in log
    assert (killed / "0" / "metrics.json").read_bytes() == done and not (killed / "0" / "metrics-1.json").exists()
    assert table_rows(killed) == table_rows(full)
    assert all(row["Status"] == "" for row in table_rows(killed))
    assert "jobs: 3 completed, 0 failed, 0 unfinished." in (killed / "table.md").read_text()
    # job 1 went on from where it was killed (logged no step before it) and ended as in the uninterrupted sweep
    assert_job_resumed_like_the_uninterrupted_one(killed / "1", full / "1", from_step=held)


@pytest.mark.slow
def test_sigterm_to_a_running_sweep_saves_its_job_s_step_and_the_resume_ends_like_the_uninterrupted_sweep(
    uninterrupted_sweep: Path, tmp_path: Path, monkeypatch, capsys
):
    stopped, go_on, waiting = tmp_path / "stopped", tmp_path / "go-on", tmp_path / "waiting"
    hold = ["+callbacks.hold._target_=tests.helpers.injection.WaitForFile", "+callbacks.hold.at_step=2",
            "+callbacks.hold.job=1", f"+callbacks.hold.path={go_on}", f"+callbacks.hold.announce={waiting}"]
    process = subprocess.Popen(sweep_command(f"hydra.sweep.dir={stopped}", *hold), cwd=REPO_ROOT, env=ENV,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    wait_until(waiting.exists, process)  # job 1 waits at the start of step 2
    os.killpg(process.pid, signal.SIGTERM)  # the sweep's whole process group, as SLURM or `kill -- -PGID` does
    go_on.touch()  # the step in progress finishes
    _, stderr = process.communicate(timeout=600)
    last = stopped / "1" / "checkpoints" / "last.ckpt"
    assert process.returncode == 143, stderr[-3000:]
    assert "Traceback" not in stderr
    assert stderr.strip().splitlines()[-1] == (
        f"stopped: training stopped by SIGTERM at step 3; its whole state is saved in {last}: resume with "
        f"sweep.resume={stopped}"
    )
    assert saved_step(last) == 3
    assert job_states(stopped) == {0: "COMPLETED", 1: "RUNNING"} and not (stopped / "2").exists()  # not FAILED

    result = run_script(monkeypatch, capsys, "train.py", *sweep_arguments(f"sweep.resume={stopped}", *hold))
    assert result.returncode == 0, result.stderr[-3000:]
    assert f"resuming the unfinished job from {last}" in (stopped / "1" / "train.log").read_text()
    assert job_states(stopped) == {0: "COMPLETED", 1: "COMPLETED", 2: "COMPLETED"}
    assert "jobs: 3 completed, 0 failed, 0 unfinished." in (stopped / "table.md").read_text()
    assert_job_resumed_like_the_uninterrupted_one(stopped / "1", uninterrupted_sweep / "1", from_step=3)
    assert_job_resumed_like_the_uninterrupted_one(stopped / "2", uninterrupted_sweep / "2", from_step=0)


def test_resume_of_a_failed_job_moves_its_attempt_aside(tmp_path: Path):
    sweep = fake_sweep(tmp_path / "sweep", "bfm_depth", {"bfm.depth": "2,4"}, ["sweep=bfm_depth"])
    fake_job(sweep, 0, ["bfm.depth=2", "sweep=bfm_depth"], {"rmse": 0.3})
    failed = fake_job(sweep, 1, ["bfm.depth=4", "sweep=bfm_depth"], status="FAILED", error="MemoryError: out of memory")
    (failed / "checkpoints").mkdir()
    (failed / "checkpoints" / "last.ckpt").write_bytes(b"weights of the failed attempt")
    callback = SweepTables(sweep="bfm_depth")
    for num, overrides in enumerate([["bfm.depth=2", "sweep=bfm_depth"], ["bfm.depth=4", "sweep=bfm_depth"]]):
        config = job_config(sweep, num, [*overrides, f"sweep.resume={sweep}"])
        config.sweep = {"resume": str(sweep)}
        callback.on_job_start(config, task_function=None)
        assert job_resume_point(config, sweep / str(num)) == (({"rmse": 0.3, **{k: 0.5 for k in METRICS[1:]}}, None)
                                                              if num == 0 else (None, None))
    assert json.loads((sweep / "0" / "status.json").read_text())["status"] == "COMPLETED"
    assert json.loads((failed / "status.json").read_text())["status"] == "RUNNING"
    assert json.loads((failed / "failed-1" / "status.json").read_text())["error"] == "MemoryError: out of memory"
    assert (failed / "failed-1" / "checkpoints" / "last.ckpt").read_bytes() == b"weights of the failed attempt"
    assert not (failed / "checkpoints").exists()


def test_resume_refuses_a_folder_that_ran_other_jobs(tmp_path: Path):
    sweep = fake_sweep(tmp_path / "sweep", "bfm_depth", {"bfm.depth": "2,4,6"}, ["sweep=bfm_depth"])
    config = OmegaConf.create({"sweep": {"resume": str(sweep)}, "hydra": {"sweeper": {
        "_target_": BASIC_SWEEPER, "params": {"bfm.depth": "2,4"}}, "overrides": {"task": ["sweep=bfm_depth"]}}})
    with pytest.raises(UserInputError, match=r"that sweep ran 3 jobs \(bfm.depth=2 sweep=bfm_depth, ...\) but this "
                                             r"command expands to 2"):
        check_same_sweep(config)
    config.sweep.resume = str(tmp_path / "elsewhere")
    with pytest.raises(UserInputError, match="no multirun.yaml there"):
        check_same_sweep(config)


def submitit_controllers(sweep: Path) -> list[str]:
    """The submitit job folders of a submitit_local sweep (``<sweep>/.submitit/<pid>``): one per job process, each
    named by the pid of the controller that ran it."""
    return sorted(path.name for path in (sweep / ".submitit").iterdir() if path.name.isdigit())


def process_children(pid: str) -> list[str]:
    """The pids of a process's children (Linux: /proc/<pid>/task/<pid>/children); none once it has ended."""
    try:
        return Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except FileNotFoundError:
        return []


def process_open_files(pid: str) -> list[str]:
    """The paths a process holds open (Linux: /proc/<pid>/fd); none once it has ended."""
    try:
        descriptors = list(Path(f"/proc/{pid}/fd").iterdir())
    except FileNotFoundError:
        return []
    paths = []
    for descriptor in descriptors:
        with contextlib.suppress(FileNotFoundError):  # closed since the listing
            paths.append(os.readlink(descriptor))
    return paths


def submitit_job_process(sweep: Path, job: int) -> int:
    """The pid of the running sweep job ``job`` of a submitit_local sweep: the child of one of submitit's controller
    processes that holds the job's ``train.log`` open."""
    log = str(sweep / str(job) / "train.log")
    found = [int(child) for controller in submitit_controllers(sweep) for child in process_children(controller)
             if log in process_open_files(child)]
    assert len(found) == 1, f"{len(found)} processes hold {log} open"
    return found[0]


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux's /proc")
def test_a_submitit_local_sweep_with_a_job_killed_mid_job_resumes_to_the_uninterrupted_sweep(
    uninterrupted_sweep: Path, tmp_path: Path
):
    """hydra/launcher=submitit_local runs each job as its own submitit process, as the SLURM launcher does on its
    nodes: job 1 is SIGKILLed mid-job while job 0 completes; the resume skips job 0 and takes job 1 on from its last
    checkpoint, in new job processes; both jobs end bit for bit as in the uninterrupted sweep. (The launcher waits for
    job 0's result before job 1's: job 0 always completes before the sweep fails on job 1.)"""
    sweep = tmp_path / "submitit"
    last = sweep / "1" / "checkpoints" / "last.ckpt"
    command = ["hydra/launcher=submitit_local", "hydra.launcher.timeout_min=20"]
    process = subprocess.Popen(sweep_command(f"hydra.sweep.dir={sweep}", *command, rows="bf2,bf4"), cwd=REPO_ROOT,
                               env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_for_step(process, last, step=2)
    os.kill(submitit_job_process(sweep, job=1), signal.SIGKILL)
    process.wait(timeout=600)
    assert process.returncode != 0, "the sweep ended as a success with its job killed"
    held = saved_step(last)
    assert held < 4 and job_states(sweep) == {0: "COMPLETED", 1: "RUNNING"}
    assert not (sweep / "1" / "metrics.json").exists()
    first = submitit_controllers(sweep)
    assert len(first) == 2  # one submitit job process per sweep point
    done = (sweep / "0" / "metrics.json").read_bytes()

    result = subprocess.run(sweep_command(f"sweep.resume={sweep}", *command, rows="bf2,bf4"), cwd=REPO_ROOT, env=ENV,
                            capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    resumed = [job for job in submitit_controllers(sweep) if job not in first]
    assert len(resumed) == 2  # new job processes, one per sweep point, each with its result
    assert all((sweep / ".submitit" / job / f"{job}_0_result.pkl").is_file() for job in resumed)
    assert "job already completed (status.json); skipped" in (sweep / "0" / "train.log").read_text()
    assert (sweep / "0" / "metrics.json").read_bytes() == done
    assert f"resuming the unfinished job from {last}" in (sweep / "1" / "train.log").read_text()
    for num in (0, 1):
        status = json.loads((sweep / str(num) / "status.json").read_text())
        assert status["status"] == "COMPLETED" and status["return_value"] > 0
    rows = table_rows(sweep)
    assert [row["Num."] for row in rows] == ["2", "4"] and all(row["Status"] == "" for row in rows)
    assert "jobs: 2 completed, 0 failed, 0 unfinished." in (sweep / "table.md").read_text()
    assert_job_resumed_like_the_uninterrupted_one(sweep / "0", uninterrupted_sweep / "0", from_step=0)
    assert_job_resumed_like_the_uninterrupted_one(sweep / "1", uninterrupted_sweep / "1", from_step=held)


# ---------------------------------------------------------------- predict.py on folders: streaming, skip_bad

def write_frames(folder: Path, count: int, bad: set[int] = frozenset(), hw: tuple[int, int] = (48, 64)) -> Path:
    """``count`` frames ``NNNN-rgb.png`` / ``NNNN-depth.png`` (uint16 mm); frames in ``bad`` have all-zero depth."""
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(1)
    for number in range(count):
        cv2.imwrite(str(folder / f"{number:04d}-rgb.png"), rng.integers(0, 256, (*hw, 3), dtype=np.uint8))
        depth = np.zeros(hw, np.uint16) if number in bad else rng.integers(500, 1200, hw).astype(np.uint16)
        cv2.imwrite(str(folder / f"{number:04d}-depth.png"), depth)
    return folder


def test_predict_streams_a_folder_batch_by_batch(smoke_checkpoint: Path, tmp_path: Path, monkeypatch):
    from htmnet.infer import frame_files as inference

    frames = write_frames(tmp_path / "frames", 7)
    events = []
    read, write = inference.read_frame, inference.write_frame_outputs
    monkeypatch.setattr(inference, "read_frame", lambda *a: events.append("read") or read(*a))
    monkeypatch.setattr(inference, "write_frame_outputs", lambda *a: events.append("write") or write(*a))
    result = inference.predict_files(str(smoke_checkpoint), str(frames / "*-rgb.png"), str(frames / "*-depth.png"),
                                     out_dir=str(tmp_path / "out"), batch_size=3)
    assert result == {"frames": 7, "skipped": 0}
    # every frame is checked first; then each batch of 3 is read, completed and written before the next is read
    assert events == ["read"] * 7 + ["read"] * 3 + ["write"] * 3 + ["read"] * 3 + ["write"] * 3 + ["read", "write"]
    assert len(list((tmp_path / "out").glob("*_depth.npy"))) == 7


@pytest.mark.slow
def test_predict_bad_frame_stops_before_writing_or_is_skipped(smoke_checkpoint: Path, tmp_path: Path, monkeypatch,
                                                             capsys):
    frames = write_frames(tmp_path / "frames", 4, bad={2})
    command = ["predict.py", f"ckpt_path={smoke_checkpoint}", f"rgb={frames / '*-rgb.png'}",
               f"depth={frames / '*-depth.png'}"]
    result = run_script(monkeypatch, capsys, *command, f"out_dir={tmp_path / 'strict'}")
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"error: {frames / '0002-depth.png'}: depth is all zero (no sensor reading); nothing to complete"]
    assert not (tmp_path / "strict").exists()

    result = run_script(monkeypatch, capsys, *command, f"out_dir={tmp_path / 'lenient'}", "skip_bad=true")
    assert result.returncode == 0, result.stderr[-2000:]
    assert f"skipped frame 0002-rgb: {frames / '0002-depth.png'}: depth is all zero" in result.stdout
    assert "completed 3 frame(s) at 80x64, skipped 1 bad one(s)" in result.stdout
    assert sorted(p.name for p in (tmp_path / "lenient").glob("*_depth.npy")) == [
        f"{n:04d}-rgb_depth.npy" for n in (0, 1, 3)]
