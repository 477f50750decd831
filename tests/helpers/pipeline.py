"""Run train.py's and eval.py's tasks inside the test process: the config composed as the entry
script composes it, the task called directly (no interpreter start-up, no subprocess), or the
entry script itself (:func:`run_script`)."""
from __future__ import annotations

import runpy
import signal
import subprocess
import sys
import traceback
from collections.abc import Sequence
from pathlib import Path

from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

from tests.helpers import REPO_ROOT


def compose_config(config_name: str, overrides: Sequence[str], output_dir: Path) -> DictConfig:
    """The config ``python <config_name>.py *overrides`` runs with, writing to ``output_dir``.

    ``paths.*`` point at the checkout and ``output_dir`` instead of Hydra's runtime folders,
    which exist only inside ``@hydra.main``.
    """
    with initialize_config_dir(version_base="1.3", config_dir=str(REPO_ROOT / "conf")):
        return compose(
            config_name, overrides=[*overrides, f"paths.root_dir={REPO_ROOT}", f"paths.output_dir={output_dir}"]
        )


def run_script(monkeypatch, capsys, script: str, *arguments: str) -> subprocess.CompletedProcess:
    """``python SCRIPT arguments...`` from the checkout's root through the script's entry point in this process (no
    interpreter start-up, no second import of torch and Lightning): its exit status, stdout and stderr as a
    subprocess gives them. ``sys.exit(n)`` is status ``n``, ``sys.exit("message")`` status 1 with the message on
    stderr; an exception that leaves the script is status 1 with its traceback on stderr, as the interpreter ends.
    ``HYDRA_FULL_ERROR`` (which the entry point sets) and the SIGTERM handler (which it installs) are as they were
    afterwards."""
    monkeypatch.setattr(sys, "argv", [script, *arguments])
    monkeypatch.chdir(REPO_ROOT)
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    sigterm = signal.getsignal(signal.SIGTERM)
    status, uncaught = 0, ""
    try:
        runpy.run_path(str(REPO_ROOT / script), run_name="__main__")
    except SystemExit as exit_info:
        # as the interpreter ends: None is 0, an int its status, anything else printed to stderr and status 1
        code = exit_info.code
        status = 0 if code is None else code if isinstance(code, int) else 1
        uncaught = "" if code is None or isinstance(code, int) else f"{code}\n"
    except Exception:
        status, uncaught = 1, traceback.format_exc()
    finally:
        signal.signal(signal.SIGTERM, sigterm)
    captured = capsys.readouterr()
    return subprocess.CompletedProcess([script, *arguments], status, captured.out, captured.err + uncaught)
