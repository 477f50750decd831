"""The entry scripts' command-line handling, without Lightning: ``predict.py`` and ``export.py``
run through it as ``train.py``, ``eval.py`` and ``bench.py`` do.

:func:`run_entry_point` runs a script's ``@hydra.main`` function and :func:`run_cli` its task: a
user error becomes one line on stderr and exit status 2, restated with the config key that set
the refused value.
"""
from __future__ import annotations

import copy
import os
import re
import sys
from collections.abc import Callable
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.errors import InstantiationException
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from htmnet.app.resolvers import register_resolvers
from htmnet.core.errors import USER_ERRORS, ArgumentError, RunStopped, UserInputError, named_by_config
from htmnet.core.folder_lock import release_all
from htmnet.core.precision import benchmark_precision
from htmnet.core.stop_signals import Standing, stop_handler

# conf/ resolves ${htmnet.*} when the entry scripts compose their config, and again inside a
# launcher's job process (submitit, joblib), which unpickles the task and imports this module
# without running the script's __main__: registered on import, so that both find them.
register_resolvers()


def config_value_errors() -> tuple[type[BaseException], ...]:
    """What a component's constructor raises for wrong values in its config node: Python's own
    types, and Lightning's ``MisconfigurationException`` once Lightning is loaded (a run that never
    imported Lightning cannot have raised it)."""
    lightning = sys.modules.get("lightning.fabric.utilities.exceptions")
    return (ValueError, TypeError, ImportError) + ((lightning.MisconfigurationException,) if lightning else ())


def in_multirun() -> bool:
    """Whether this process runs a job of a ``--multirun`` sweep."""
    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


def run_cli(task: Callable[[DictConfig], dict[str, float]], cfg: DictConfig) -> float | None:
    """Run ``task``; a user error becomes one line on stderr and exit status 2, not a traceback.

    In a multirun the error is raised instead, so that Hydra records the job as failed (the
    sweep's table marks it) and goes on with the other jobs. Returns the test RMSE (what a
    Hydra sweeper optimises), or None when there is none.
    """
    multirun = in_multirun()
    composed = copy.deepcopy(cfg)  # the interpolations as written: instantiating resolves nodes of ``cfg`` in place
    try:
        if cfg.get("sweep") and cfg.sweep.get("resume") and not multirun:
            raise UserInputError(f"sweep.resume={cfg.sweep.resume} resumes a --multirun sweep; a single run "
                                 "resumes with ckpt_path=<its checkpoints/last.ckpt>")
        results = task(cfg)
    except InstantiationException as error:
        cause = error.__cause__
        if multirun or cause is None:
            raise
        lines = str(error).splitlines()
        key = next((line.split(":", 1)[1].strip() for line in lines if line.startswith("full_key:")), "")
        if isinstance(cause, ArgumentError):  # a constructor named its refused arguments: name their config keys
            _exit_user_error(UserInputError(cause.naming(argument_keys(composed, key, cause.arguments))))
        if isinstance(cause, USER_ERRORS):
            _exit_user_error(cause)
        if isinstance(cause, config_value_errors()):  # a constructor refused the values of a config node
            _exit_user_error(UserInputError(f"{key or 'config'}: {one_line(cause)}; {config_settings(composed, key)}"))
        raise
    except USER_ERRORS as error:
        if multirun:
            raise
        _exit_user_error(error)
    except RunStopped as stop:  # also in a multirun: the whole sweep stops, the job stays unfinished (resumable)
        _exit_stopped(stop)
    return results.get("rmse") if results else None


def source_key(cfg: DictConfig, key: str) -> str:
    """The key a user sets for the config value at ``key``: ``key`` itself, or, where the value (or
    a node above it) is an interpolation, the key it reads (``model.net.fusion.num_blocks`` ->
    ``fusion.num_blocks`` -> ``bfm.depth``; a relative one from its node: ``bfm.block.head_dim``
    is ``${..head_dim}``, so ``bfm.head_dim``)."""
    parent_key, _, name = key.rpartition(".")
    parent_key = source_key(cfg, parent_key) if parent_key else ""
    parent = OmegaConf.select(cfg, parent_key) if parent_key else cfg
    value = OmegaConf.to_container(parent, resolve=False).get(name) if isinstance(parent, DictConfig) else None
    interpolated = re.fullmatch(r"\$\{(\.*)(\w[\w.]*)\}", value) if isinstance(value, str) else None
    if not interpolated:
        return ".".join(filter(None, (parent_key, name)))
    dots, read = interpolated.groups()
    if dots:  # ${.x}: a key of the same node, ${..x}: of the node above it, ...
        node = parent_key.split(".") if parent_key else []
        read = ".".join([*node[: max(len(node) + 1 - len(dots), 0)], read])
    return source_key(cfg, read)


def argument_keys(cfg: DictConfig, key: str, arguments: tuple[str, ...]) -> dict[str, str]:
    """The config key that sets each of ``arguments`` of the component built from node ``key``."""
    return {name: source_key(cfg, ".".join(filter(None, (key, name)))) for name in arguments}


def bench_settings(cfg: DictConfig) -> dict[str, Any]:
    """The ``bench`` node as :func:`htmnet.perf.benchmark.measure`'s arguments: its precision
    (Lightning's strings, as ``trainer.precision``) in the benchmark's names."""
    settings = OmegaConf.to_container(cfg.bench, resolve=True)
    with named_by_config({"precision": "bench.precision"}):
        settings["precision"] = benchmark_precision(settings["precision"])
    return settings


def measure_as_configured(net: Any, cfg: DictConfig) -> dict[str, Any]:
    """:func:`htmnet.perf.benchmark.measure` of ``net`` with the ``bench`` node's settings: a refused
    setting named by its key (``bench.batch_size=0: must be at least 1``)."""
    from htmnet.perf.benchmark import measure  # the network's wings: not for the entry points that never measure

    with named_by_config({name: f"bench.{name}" for name in cfg.bench}):
        return measure(net, **bench_settings(cfg))


def config_settings(cfg: DictConfig, key: str) -> str:
    """``check KEY.a=1, KEY.b=2, ...``: the values of a config node, to say which were refused."""
    node = OmegaConf.select(cfg, key) if key else None
    if not isinstance(node, DictConfig):
        return "check the command-line overrides"
    values = ", ".join(f"{key}.{name}={OmegaConf.to_container(node, resolve=False).get(name)!r}"
                       for name in node)
    return f"check {values}"[:400]


def one_line(error: BaseException) -> str:
    """An error's message on one line: its non-empty lines joined by '; ' (Hydra lists options one per line)."""
    text = str(error).split("Config search path")[0]  # Hydra's search path: noise to the user
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return "; ".join(lines).replace(":; ", ": ") if lines else type(error).__name__


def _exit_user_error(error: BaseException) -> None:
    message = error.args[0] if isinstance(error, UserInputError) and error.args else str(error)
    print(f"error: {' '.join(str(message).split())}", file=sys.stderr)
    sys.exit(2)


def _exit_stopped(stop: RunStopped) -> None:
    print(f"stopped: {stop}", file=sys.stderr)
    sys.exit(stop.exit_status)


def run_entry_point(main: Callable[[], Any], stop_standing: Standing | None = None) -> None:
    """Run a script's ``@hydra.main`` function; a config that does not compose (an unknown option of
    a group, an unknown key, a malformed override) is one line on stderr and exit status 2.

    Hydra itself prints such errors on several lines and exits with 1; here it raises them
    (``HYDRA_FULL_ERROR=1``) and they are reported like every other user error. Errors of the
    task itself are unchanged: user errors are handled by :func:`run_cli`, anything else is a
    bug and keeps its traceback.

    With ``stop_standing`` (where the run stands if SIGTERM stops it, or the function that says it:
    :mod:`htmnet.core.stop_signals`), SIGTERM from the start on is one ``stopped:`` line and exit
    status 143; the task updates the standing as it goes.
    """
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    if stop_standing is not None:
        stop_handler.install(stop_standing)
    os.environ["HYDRA_FULL_ERROR"] = "1"
    try:
        main()
    except InstantiationException:
        raise
    except (HydraException, OmegaConfBaseException) as error:
        override = getattr(error, "override", None)  # a malformed override: name it
        _exit_user_error(UserInputError((f"override {override!r}: " if override else "") + one_line(error)))
    except RunStopped as stop:  # SIGTERM while Hydra composed the config or launched a sweep's next job
        _exit_stopped(stop)
    finally:
        release_all()  # the run folder's lock, also when the task ended by sys.exit (htmnet.app.run_folder_lock)
