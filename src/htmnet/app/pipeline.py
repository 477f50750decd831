"""What ``train.py`` and ``eval.py`` do with a composed Hydra config.

Hydra chooses and wires the components (``_target_`` nodes); this module instantiates them,
runs Lightning, and writes ``metrics.json`` into the run's output folder:
the six metrics, the parameter count, the command-line overrides and the checkpoint used.
"""
from __future__ import annotations

import logging
import os
import signal
from pathlib import Path
from typing import Any

import lightning as L
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.utils import instantiate
from lightning.fabric.plugins.environments import SLURMEnvironment
from lightning.pytorch.callbacks import LearningRateMonitor
from lightning.pytorch.utilities.exceptions import SIGTERMException
from omegaconf import DictConfig, OmegaConf

from htmnet.app.cli import config_settings, in_multirun, measure_as_configured, one_line
from htmnet.core.errors import UserInputError
from htmnet.core.files import write_new_json
from htmnet.core.stop_signals import stop_handler
from htmnet.models.checkpoint import load_network, read_checkpoint
from htmnet.models.config_upgrade import upgrade_fusion_config
from htmnet.models.fusion import FUSIONS_WITH_BLOCKS
from htmnet.models.parameters import count_parameters
from htmnet.models.sensor_merge import INFERENCE_ONLY_MODEL_KEYS
from htmnet.perf.allocator import reuse_freed_memory
from htmnet.sweeps.resume import job_resume_point
from htmnet.train.checkpointing import AtomicCheckpointIO
from htmnet.train.module import METRIC_NAMES, DepthCompletionModule
from htmnet.train.preemption import stopped_by_signal

log = logging.getLogger("htmnet")


def print_config_tree(cfg: DictConfig) -> None:
    """Print the resolved config as a tree, one branch per top-level group."""
    from rich import print as rich_print
    from rich.syntax import Syntax
    from rich.tree import Tree

    tree = Tree("config", guide_style="dim")
    for key, value in cfg.items():
        text = OmegaConf.to_yaml(value, resolve=True) if isinstance(value, DictConfig) else str(value)
        tree.add(str(key)).add(Syntax(text, "yaml", theme="ansi_dark", word_wrap=True))
    rich_print(tree)


def _overrides() -> list[str]:
    return list(HydraConfig.get().overrides.task) if HydraConfig.initialized() else []


def check_bfm_overrides(cfg: DictConfig, overrides: list[str]) -> None:
    """Refuse ``bfm.*`` overrides that would change nothing (a key the user set is never a no-op).

    They shape the Transformer-Mamba blocks, which only ``fusion=bottleneck`` and
    ``fusion=layerwise`` of ``model=htmnet`` build; and ``eval.py ckpt_path=`` takes the network,
    blocks included, from the checkpoint.
    """
    keys = [o.lstrip("+~").split("=", 1)[0] for o in overrides if o.lstrip("+~").startswith("bfm.")]
    if not keys:
        return
    if cfg.get("ckpt_path") is not None and cfg.get("task_name") == "eval":
        raise UserInputError(
            f"{', '.join(keys)}: eval.py takes the network from ckpt_path, so this has no effect; drop it"
        )
    fusion = str(cfg.get("fusion", {}).get("_target_", "")).rsplit(".", 1)[-1]
    network = cfg.model.get("net", cfg.model)  # HTMNet alone or inside the default job's SensorMergeNet
    if "fusion" not in network or fusion not in FUSIONS_WITH_BLOCKS:
        built = fusion if "fusion" in network else cfg.model.get("_target_", "this model")
        raise UserInputError(
            f"{', '.join(keys)}: {built} builds no Transformer-Mamba block, so this has no effect; "
            "drop it, or choose fusion=bottleneck or fusion=layerwise"
        )


def _output_dir(cfg: DictConfig) -> Path:
    return Path(cfg.paths.output_dir)


def _instantiate_group(group: DictConfig | None) -> list[Any]:
    """Instantiate every ``_target_`` entry of a callbacks / logger group (``null`` entries are off)."""
    if not group:
        return []
    return [instantiate(node) for node in group.values() if node is not None and "_target_" in node]


def build_trainer(cfg: DictConfig) -> L.Trainer:
    """The configured Trainer with its callbacks and loggers, the atomic checkpoint writer and,
    in a SLURM job, Lightning's SLURM environment with auto-requeue on SIGUSR1 (see
    :mod:`htmnet.train.preemption`)."""
    loggers = _instantiate_group(cfg.get("logger"))
    callbacks = _instantiate_group(cfg.get("callbacks"))
    if not loggers:  # a learning-rate monitor has nowhere to write without a logger
        callbacks = [c for c in callbacks if not isinstance(c, LearningRateMonitor)]
    plugins = [AtomicCheckpointIO()]
    if SLURMEnvironment.detect():
        plugins.append(SLURMEnvironment(auto_requeue=True))
    return instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False, plugins=plugins)


def build_module(cfg: DictConfig) -> DepthCompletionModule:
    """The network of ``cfg.model`` wrapped with the configured loss, optimiser and metrics."""
    parts = {
        "net": instantiate(cfg.model),
        "loss": instantiate(cfg.loss) if cfg.get("loss") else None,
        "optimizer": instantiate(cfg.optimizer) if cfg.get("optimizer") else None,
        # scheduler=none leaves at most an experiment's milestones behind, without a _target_
        "scheduler": instantiate(cfg.scheduler) if cfg.get("scheduler") and "_target_" in cfg.scheduler else None,
    }
    try:
        return DepthCompletionModule(**parts, metrics_protocol=cfg.metrics.protocol, depth_min=cfg.metrics.depth_min,
                                     depth_max=cfg.metrics.depth_max, config=OmegaConf.to_container(cfg, resolve=True),
                                     channels_last=bool(cfg.get("channels_last", False)))
    except (TypeError, ValueError) as error:  # the metrics refuse their settings
        raise UserInputError(f"metrics: {one_line(error)}; {config_settings(cfg, 'metrics')}") from error


def _data_name(data: Any) -> str:
    """The DataModule class a data config builds (``ClearPoseDataModule``), or ``""``."""
    return str(data.get("_target_", "")).rsplit(".", 1)[-1] if data else ""


def write_metrics_json(
    cfg: DictConfig, module: DepthCompletionModule, checkpoint: str | None, trained_on: str | None = None
) -> Path:
    """Write ``metrics.json`` (never over an existing one: a numbered name is chosen instead).

    It records the evaluated data (DataModule, ``split`` where the dataset has one, the metrics'
    depth range) and, for a checkpoint evaluated by ``eval.py``, the DataModule it was trained on.
    """
    results = module.test_results
    record = {
        "task": cfg.task_name,
        "model": type(module.net).__name__,
        "data": _data_name(cfg.data),
        "split": cfg.data.get("split"),
        "depth_range": [cfg.metrics.depth_min, cfg.metrics.depth_max],
        "trained_on": trained_on,
        "metrics": {name: results[name] for name in METRIC_NAMES},
        "extra": {name: value for name, value in results.items() if name not in METRIC_NAMES},
        "protocol": cfg.metrics.protocol,
        "params": count_parameters(module.net),
        "params_m": round(count_parameters(module.net) / 1e6, 3),
        "image_size": list(cfg.data.image_size),
        "checkpoint": checkpoint,
        "overrides": _overrides(),
        "seed": cfg.get("seed"),
    }
    return write_new_json(_output_dir(cfg), "metrics", record)


def format_table_row(metrics: dict[str, float]) -> str:
    """The paper's table row: RMSE REL MAE (metres, 3 decimals) and the deltas (percent, 2 decimals)."""
    head = "| RMSE | REL | MAE | d1.05 | d1.10 | d1.25 |\n|---|---|---|---|---|---|\n"
    cells = [f"{metrics[n]:.3f}" for n in METRIC_NAMES[:3]] + [f"{metrics[n]:.2f}" for n in METRIC_NAMES[3:]]
    return head + "| " + " | ".join(cells) + " |"


def _set_process(cfg: DictConfig) -> None:
    """The process-wide settings of a run: torch's CPU threads and the allocator's reuse of freed memory."""
    reuse = cfg.get("reuse_freed_memory", False)
    if not isinstance(reuse, bool):
        raise UserInputError(f"reuse_freed_memory must be true or false, got {reuse!r}")
    if reuse:
        reuse_freed_memory()
    threads = cfg.get("threads")
    if threads is None:
        return
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise UserInputError(
            f"threads must be a number of CPU threads >= 1 (or null for torch's default), got {threads!r}"
        )
    torch.set_num_threads(threads)


def _seed(cfg: DictConfig) -> None:
    seed = cfg.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise UserInputError(f"seed must be an integer (or null for none), got {seed!r}")
    if seed is not None:
        L.seed_everything(seed, workers=True, verbose=False)


def _trained_settings(model: dict[str, Any]) -> dict[str, Any]:
    """A model config without :data:`INFERENCE_ONLY_MODEL_KEYS`: the settings that shape the training."""
    return {key: value for key, value in model.items() if key not in INFERENCE_ONLY_MODEL_KEYS}


def check_resumable(cfg: DictConfig, ckpt_path: str | Path) -> None:
    """Raise a one-line error unless ``ckpt_path`` is a whole checkpoint of the configured network.

    The model configs are compared without the keys that only choose how a trained network is used
    (``model.merge``), so a run resumes under either merge rule, and so does one written before the key."""
    if not Path(ckpt_path).is_file():
        raise FileNotFoundError(f"ckpt_path={ckpt_path}: no such checkpoint to resume from")
    stored = upgrade_fusion_config(read_checkpoint(ckpt_path, resumable=True)["hyper_parameters"]["config"])["model"]
    if _trained_settings(stored) != _trained_settings(OmegaConf.to_container(cfg.model, resolve=True)):
        raise UserInputError(
            f"{ckpt_path} was trained with another network (its stored model config differs from this run's): "
            "resume with the same model / encoder / fusion / decoder / bfm settings as the run that wrote it"
        )


def requeued_resume_point(cfg: DictConfig) -> str | None:
    """The run folder's ``last.ckpt`` when this is a requeued SLURM job (``SLURM_RESTART_COUNT`` > 0) that
    has one: the state its preempted run saved (htmnet.train.preemption), resumed exactly. It takes the
    place of Lightning's own ``hpc_ckpt_*.ckpt``, which its SIGUSR1 handler saves in the middle of a step."""
    last = _output_dir(cfg) / "checkpoints" / "last.ckpt"
    if int(os.environ.get("SLURM_RESTART_COUNT", "0") or 0) < 1 or not last.is_file():
        return None
    log.info("requeued SLURM job %s: resuming from %s", os.environ.get("SLURM_JOB_ID"), last)
    return str(last)


def initialise_from(module: DepthCompletionModule, source: str) -> None:
    """Copy the network weights of ``source`` (``train.py init_from=``: a ``.ckpt``, a packed
    ``.safetensors`` or ``pretrained``) into ``module``'s network, which must have the same layout."""
    weights = load_network(source).net.state_dict()
    try:
        module.net.load_state_dict(weights)
    except RuntimeError as error:  # missing, unexpected or differently shaped weights
        raise UserInputError(
            f"init_from={source}: its network differs from this run's ({one_line(error)[:200]}); use the model / "
            "encoder / fusion / decoder / bfm settings it was trained with"
        ) from error
    log.info("network initialised from %s (%d tensors)", source, len(weights))


def sweep_resume_override() -> str | None:
    """How a stopped sweep goes on, ``sweep.resume=<its sweep folder>`` (its command again with it), in a
    ``--multirun``; None in a single run, which resumes with ``ckpt_path=`` its last.ckpt."""
    return f"sweep.resume={HydraConfig.get().sweep.dir}" if in_multirun() else None


def stopped_before_training(resume: str | None = None) -> str:
    """What a SIGTERM during a training run's start-up says (a standing of :mod:`htmnet.core.stop_signals`, its
    ``{signal}`` still to fill); ``resume``: the override that resumes its sweep."""
    again = f"resume the sweep with {resume}" if resume else "run it again"
    return f"training stopped by {{signal}} before its first step; nothing was saved: {again}"


def stopped_outside_training() -> str:
    """What a SIGTERM to ``train.py`` outside a training job says (its standing, :func:`run_entry_point`'s
    ``stop_standing``): during the start-up, or in a sweep's own process between its jobs or while a
    launcher's job processes run them."""
    resume = sweep_resume_override()
    if resume is None:
        return stopped_before_training()
    return f"sweep stopped by {{signal}}; its jobs' folders keep what they saved: resume it with {resume}"


def train(cfg: DictConfig) -> dict[str, float]:
    """Fit the configured model, test the best checkpoint, write ``metrics.json``; returns test metrics.

    A SIGTERM outside Lightning's loops says where the run stands (:mod:`htmnet.core.stop_signals`); the
    standing goes back to the sweep's when a sweep's job ends."""
    resume = sweep_resume_override()
    with stop_handler.standing_during(stopped_before_training(resume)):
        return _fit_and_test(cfg, resume)


def _fit_and_test(cfg: DictConfig, resume: str | None) -> dict[str, float]:
    print_config_tree(cfg)
    check_bfm_overrides(cfg, _overrides())
    if not isinstance(cfg.get("test_after_fit", True), bool):
        raise UserInputError(f"test_after_fit must be true or false, got {cfg.test_after_fit!r}")
    recorded, resume_from = job_resume_point(cfg, _output_dir(cfg)) if in_multirun() else (None, None)
    if recorded is not None:
        return recorded
    ckpt_path = cfg.ckpt_path if cfg.ckpt_path is not None else resume_from or requeued_resume_point(cfg)
    _set_process(cfg)
    _seed(cfg)
    datamodule = instantiate(cfg.data)
    module = build_module(cfg)
    if cfg.get("init_from") is not None and ckpt_path is None:  # a resumed fine-tuning run restores its own weights
        initialise_from(module, str(cfg.init_from))
    if module.has_trainable_parameters:
        module.configure_optimizers()  # the optimiser's and scheduler's settings, checked before anything is written
    trainer = build_trainer(cfg)
    checkpoint = None
    if module.has_trainable_parameters:
        if ckpt_path is not None:
            check_resumable(cfg, ckpt_path)
        try:
            trainer.fit(module, datamodule=datamodule, ckpt_path=ckpt_path)
        except SIGTERMException:  # SIGTERM or SIGUSR1 (htmnet.train.preemption)
            raise stopped_by_signal(trainer, fitting=True, resume=resume) from None
        if trainer.received_sigterm:  # as the fit ended, after Lightning's last look: its last step is saved
            raise stopped_by_signal(trainer, fitting=True, resume=resume)
        if trainer.interrupted:
            log.warning("training was interrupted; checkpoints so far are in %s", _output_dir(cfg))
            return {}
        callback = trainer.checkpoint_callback
        checkpoint = callback.best_model_path if callback is not None and callback.best_model_path else None
    else:
        log.info("model %s has no trainable parameters: evaluating it directly", cfg.model._target_)
    if not cfg.get("test_after_fit", True):
        return {}
    # between the fit and the test's results (during the test: htmnet.train.preemption.stopped_by_signal)
    stop_handler.standing = (f"stopped by {{signal}} after training, before its test results; the trained "
                             f"checkpoints are in {_output_dir(cfg)}")
    try:
        trainer.test(module, datamodule=datamodule, ckpt_path=checkpoint)
    except SIGTERMException:
        raise stopped_by_signal(trainer, fitting=False) from None
    if not trainer.is_global_zero:  # the other DDP ranks hold the same, synced metrics
        return module.test_results
    with stop_handler.held():  # a SIGTERM from here on stops the run once the file is whole
        if trainer.received_sigterm:  # one at the test's end, which Lightning lets finish
            stop_handler.hold(signal.SIGTERM)
        path = write_metrics_json(cfg, module, checkpoint)
        stop_handler.standing = f"stopped by {{signal}} after training; its test results are in {path}"
    log.info("test metrics written to %s\n%s", path, format_table_row(module.test_results))
    if cfg.get("bench") and cfg.bench.enabled:
        from htmnet.perf.report import write_bench_json

        measured = measure_as_configured(module.net, cfg)
        with stop_handler.held():
            bench_path = write_bench_json(_output_dir(cfg), measured)
            stop_handler.standing += f", its size and speed in {bench_path}"
        log.info("size and speed written to %s", bench_path)
    return module.test_results


def evaluate(cfg: DictConfig) -> dict[str, float]:
    """Test a checkpoint (``ckpt_path=``) or a parameter-free baseline on the configured split.

    Cross-dataset evaluation: the split, its object mask and the metrics' depth range are those of
    the ``data`` given here (``metrics.depth_min`` / ``depth_max`` follow ``data``), whatever
    dataset the checkpoint was trained on; only the network comes from the checkpoint.
    """
    check_bfm_overrides(cfg, _overrides())
    _set_process(cfg)
    _seed(cfg)
    datamodule = instantiate(cfg.data)
    trained_on = None
    if cfg.ckpt_path is not None:
        module = DepthCompletionModule.from_checkpoint(cfg.ckpt_path)
        module.test_metrics = type(module.test_metrics)(
            protocol=cfg.metrics.protocol, depth_min=cfg.metrics.depth_min, depth_max=cfg.metrics.depth_max
        )
        trained_data = module.hparams.config.get("data", {})
        trained_on = _data_name(trained_data) or None
        if trained_on and trained_on != _data_name(cfg.data):
            log.info(
                "cross-dataset evaluation: the checkpoint was trained on %s; evaluating on %s split %s with its "
                "mask and depth range [%s, %s] m", trained_on, _data_name(cfg.data), cfg.data.get("split", "test"),
                cfg.metrics.depth_min, cfg.metrics.depth_max,
            )
        trained_size = trained_data.get("image_size")
        if trained_size is not None and list(trained_size) != list(cfg.data.image_size):
            log.warning("the checkpoint was trained at %s; evaluating at data.image_size=%s",
                        list(trained_size), list(cfg.data.image_size))
    else:
        module = build_module(cfg)
        if module.has_trainable_parameters:
            raise UserInputError(
                f"model {cfg.model._target_} has trainable parameters: pass ckpt_path=PATH of a trained checkpoint "
                "(baselines model=raw_depth and model=inpaint need none)"
            )
    trainer = build_trainer(cfg)
    trainer.test(module, datamodule=datamodule)
    if not trainer.is_global_zero:
        return module.test_results
    path = write_metrics_json(cfg, module, None if cfg.ckpt_path is None else str(cfg.ckpt_path), trained_on)
    print(format_table_row(module.test_results))
    log.info("metrics written to %s", path)
    return module.test_results
