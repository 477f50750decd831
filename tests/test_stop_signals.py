"""SIGTERM outside Lightning's loops (htmnet.core.stop_signals): during train.py's start-up and as its test ends,
one ``stopped:`` line, exit status 143, the files whole. The signals are real (``os.kill``); the handler in
training itself and resumes: tests/test_preemption.py; a whole sweep: tests/test_reliability.py."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from htmnet.core.errors import RunStopped
from htmnet.core.stop_signals import StopHandler
from tests.helpers import REPO_ROOT, TINY_RUN, subprocess_env
from tests.helpers.resume import wait_until

ENV = subprocess_env(
    PYTHONWARNINGS="ignore", PYTHONPATH=os.pathsep.join([str(REPO_ROOT), os.environ.get("PYTHONPATH", "")])
)


@pytest.fixture
def handler():
    """A :class:`StopHandler` installed for SIGTERM in this process, the previous handler put back afterwards."""
    previous = signal.getsignal(signal.SIGTERM)
    handler = StopHandler()
    handler.install("training stopped by {signal} before its first step")
    yield handler
    signal.signal(signal.SIGTERM, previous)


def test_sigterm_raises_run_stopped_at_the_standing_of_the_moment(handler: StopHandler):
    with pytest.raises(RunStopped, match=r"^training stopped by SIGTERM before its first step$") as stopped:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # not reached: the handler raises as soon as the signal is delivered
    assert stopped.value.exit_status == 143
    handler.standing = lambda: "sweep stopped by {signal}; resume it"  # said when the signal comes
    with pytest.raises(RunStopped, match=r"^sweep stopped by SIGTERM; resume it$"):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)


def test_a_sigterm_inside_held_waits_for_the_block_then_stops_with_the_standing_it_left(handler: StopHandler,
                                                                                      tmp_path: Path):
    written = tmp_path / "metrics.json"
    with pytest.raises(RunStopped, match=f"^stopped by SIGTERM after training; its test results are in {written}$"):
        with handler.held():
            os.kill(os.getpid(), signal.SIGTERM)
            written.write_text('{"rmse": 0.1}\n')  # the block goes on after the signal
            handler.standing = f"stopped by {{signal}} after training; its test results are in {written}"
    assert json.loads(written.read_text()) == {"rmse": 0.1}
    with handler.held():  # no signal: nothing raised, and the next signal is not held any more
        pass
    with pytest.raises(RunStopped):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)


def test_the_handler_leaves_a_signal_to_the_handler_installed_over_it(handler: StopHandler):
    received = []
    signal.signal(signal.SIGTERM, lambda signum, frame: (received.append(signum), handler(signum, frame)))
    os.kill(os.getpid(), signal.SIGTERM)  # as Lightning's handlers, which call the one they replaced after their own
    assert received == [signal.SIGTERM]


def train(*overrides: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(REPO_ROOT / "train.py"), *TINY_RUN, *overrides], cwd=REPO_ROOT,
                            env=ENV, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def handles_sigterm(pid: int) -> bool:
    """Whether process ``pid`` has a handler for SIGTERM (Linux: the SigCgt mask of /proc/<pid>/status)."""
    caught = next(line for line in Path(f"/proc/{pid}/status").read_text().splitlines() if line.startswith("SigCgt:"))
    return bool(int(caught.split()[1], 16) & (1 << (signal.SIGTERM - 1)))


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="needs Linux's /proc")
@pytest.mark.parametrize("moment", ["as the entry point starts", "while Hydra builds the trainer"])
def test_sigterm_during_start_up_is_one_line_and_exit_143_with_nothing_half_written(tmp_path: Path, moment: str):
    run = tmp_path / "run"
    if moment == "as the entry point starts":  # as soon as the handler is there, before Hydra composes the config
        process = train(f"hydra.run.dir={run}")
        wait_until(lambda: handles_sigterm(process.pid), process)
    else:  # after the data and the network, inside Hydra's instantiate (which wraps what a constructor raises)
        announce = tmp_path / "building"
        process = train(f"hydra.run.dir={run}", "+callbacks.hold._target_=tests.helpers.injection.HoldWhileBuilt",
                        f"+callbacks.hold.announce={announce}")
        wait_until(announce.exists, process)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=300)
    assert process.returncode == 143, stderr[-3000:]
    assert "Traceback" not in stderr
    assert stderr.strip().splitlines()[-1] == (
        "stopped: training stopped by SIGTERM before its first step; nothing was saved: run it again"
    )
    written = sorted(path.relative_to(run).as_posix() for path in run.rglob("*")) if run.exists() else []
    assert not [name for name in written if name.startswith("checkpoints") or name.endswith((".json", ".tmp"))]
    assert ".htmnet.lock" not in written  # the folder's lock is released: run it again there
    for config in run.glob(".hydra/*.yaml"):  # what Hydra wrote before the signal is whole
        assert config.read_text().endswith("\n"), config


@pytest.mark.slow
def test_sigterm_as_the_test_ends_writes_the_results_whole_then_stops_with_exit_143(tiny_run: Path, tmp_path: Path):
    process = train(f"hydra.run.dir={tmp_path}", "+callbacks.signal._target_=tests.helpers.injection.SignalAtTestEnd",
                    f"+callbacks.signal.signum={int(signal.SIGTERM)}")
    _, stderr = process.communicate(timeout=600)
    assert process.returncode == 143, stderr[-3000:]
    assert "Traceback" not in stderr
    assert stderr.strip().splitlines()[-1] == (
        f"stopped: stopped by SIGTERM after training; its test results are in {tmp_path / 'metrics.json'}"
    )
    # whole, and the same results as the run that was not signalled
    assert json.loads((tmp_path / "metrics.json").read_text())["metrics"] == (
        json.loads((tiny_run / "metrics.json").read_text())["metrics"]
    )
    assert [path.name for path in tmp_path.rglob(".*.tmp*")] == []
