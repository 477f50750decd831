"""The OmegaConf resolvers that conf/ uses, registered by the entry layer before a config is composed.

* ``${htmnet.fastest_precision:}``: :func:`htmnet.core.precision.fastest_precision` (the main job's
  ``trainer.precision``, conf/experiment/synthetic.yaml);
* ``${htmnet.generator_workers:}``: :func:`htmnet.core.workers.generator_workers` (conf/data/synthetic.yaml);
* ``${htmnet.sweep_dir:DEFAULT}``: :func:`htmnet.sweeps.resume.sweep_dir`, the ``sweep.resume``
  folder when one is given, else DEFAULT (conf/hydra/default.yaml's sweep folder). It is imported
  when a multirun resolves it, so that a single run does not load the sweep code.
"""
from __future__ import annotations

from omegaconf import DictConfig, OmegaConf

from htmnet.core.precision import fastest_precision
from htmnet.core.workers import generator_workers


def _sweep_dir(default: str, *, _root_: DictConfig) -> str:
    from htmnet.sweeps.resume import sweep_dir

    return sweep_dir(default, _root_=_root_)


RESOLVERS = {"htmnet.fastest_precision": fastest_precision, "htmnet.generator_workers": generator_workers,
             "htmnet.sweep_dir": _sweep_dir}


def register_resolvers() -> None:
    """Register every resolver of :data:`RESOLVERS` that is not registered yet."""
    for name, resolver in RESOLVERS.items():
        if not OmegaConf.has_resolver(name):
            OmegaConf.register_new_resolver(name, resolver)
