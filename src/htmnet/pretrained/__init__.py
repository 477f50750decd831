"""Weights that ship: a network as weights-only ``safetensors`` and its config as plain YAML.

A packed model is two files side by side, ``<name>.safetensors`` (the network's ``state_dict``,
floating-point tensors in fp16 or fp32) and ``<name>.yaml`` (the run config that builds it, the
metric settings, where the weights came from and, optionally, the working size it runs at on
frames: ``inference.image_size``). Reading them unpickles nothing: the tensors
come from ``safetensors`` and the config from ``yaml.safe_load``, so a packed model is data, not
code. :func:`htmnet.models.checkpoint.load_network` reads one when given its ``.safetensors`` path
(or its folder), and the name ``pretrained`` (:data:`PRETRAINED`) stands for the model that ships
in this package folder — ``htmnet.load()``, ``predict.py`` without ``ckpt_path``, ``eval.py`` /
``export.py`` / ``bench.py`` / ``train.py init_from=pretrained``.

``python -m htmnet.pretrained pack CKPT`` writes a ``train.py`` checkpoint in this form
(:mod:`htmnet.pretrained.__main__`); docs/pretrained.md is the shipped model's card.
``HTMNET_PRETRAINED_DIR`` points the name ``pretrained`` at another folder (a test's packed
model, a user's own).
"""
from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

import torch
import yaml
from torch import nn

from htmnet.core.errors import UserInputError

log = logging.getLogger("htmnet")

PRETRAINED = "pretrained"
"""The name that stands for the shipped model wherever a checkpoint path is taken."""
MODEL_NAME = "htmnet"
"""The stem of the shipped files: ``htmnet.safetensors`` and ``htmnet.yaml``."""
WEIGHTS_SUFFIX = ".safetensors"
DIR_VARIABLE = "HTMNET_PRETRAINED_DIR"
"""The environment variable that points :data:`PRETRAINED` at another folder."""
RUN_FOLDER_KEYS = ("paths", "logger", "callbacks", "ckpt_path", "init_from")
"""Config nodes of a run that only say where its files went or came from (machine paths: its run
folder, the checkpoint it resumed from, the weights it started from): left out of a packed config."""
FORMAT_VERSION = 1
"""The ``format`` of a packed model's YAML; a loader refuses a newer one."""


def pretrained_dir() -> Path:
    """The folder the name ``pretrained`` stands for: ``$HTMNET_PRETRAINED_DIR``, else this package's."""
    return Path(os.environ.get(DIR_VARIABLE) or Path(__file__).parent)


def pretrained_weights() -> Path:
    """The shipped model's ``.safetensors`` file.

    Raises:
        UserInputError: this install holds none (the message says how to make one).
    """
    path = pretrained_dir() / f"{MODEL_NAME}{WEIGHTS_SUFFIX}"
    if not path.is_file():
        raise UserInputError(
            f"ckpt_path={PRETRAINED}: this install ships no pretrained weights ({path} does not exist); "
            "pass ckpt_path=CKPT of a train.py checkpoint, or pack one: python -m htmnet.pretrained pack CKPT"
        )
    return path


def has_pretrained() -> bool:
    """Whether the name ``pretrained`` finds a model."""
    return (pretrained_dir() / f"{MODEL_NAME}{WEIGHTS_SUFFIX}").is_file()


def checkpoint_or_pretrained(ckpt_path: str | None, usage: str) -> str:
    """``ckpt_path``, or :data:`PRETRAINED` when it is None and this install ships a model (said on
    one log line).

    Raises:
        UserInputError: neither is there; ``usage`` is the command line the message shows.
    """
    if ckpt_path is not None:
        return ckpt_path
    if not has_pretrained():
        raise UserInputError(f"ckpt_path= is required (this install ships no pretrained weights): {usage}")
    log.info("no ckpt_path given: using the pretrained model shipped with htmnet (%s)", pretrained_weights())
    return PRETRAINED


def packed_weights_path(path: str | Path) -> Path | None:
    """The ``.safetensors`` file ``path`` names — itself, the one of :data:`PRETRAINED`, or
    ``<folder>/htmnet.safetensors`` — or None when ``path`` names something else (a ``.ckpt``)."""
    if str(path) == PRETRAINED:
        return pretrained_weights()
    path = Path(path)
    if path.suffix == WEIGHTS_SUFFIX:
        return path
    if path.is_dir() and (path / f"{MODEL_NAME}{WEIGHTS_SUFFIX}").is_file():
        return path / f"{MODEL_NAME}{WEIGHTS_SUFFIX}"
    return None


def packed_config(config: dict[str, Any]) -> dict[str, Any]:
    """A run config without its run-folder wiring (:data:`RUN_FOLDER_KEYS`, ``trainer.default_root_dir``)."""
    kept = {key: value for key, value in config.items() if key not in RUN_FOLDER_KEYS}
    if isinstance(kept.get("trainer"), dict):
        kept["trainer"] = {key: value for key, value in kept["trainer"].items() if key != "default_root_dir"}
    return kept


def save_packed(
    net: nn.Module,
    config: dict[str, Any],
    hyper_parameters: dict[str, Any],
    weights_path: str | Path,
    dtype: torch.dtype = torch.float16,
    source: dict[str, Any] | None = None,
    inference: dict[str, Any] | None = None,
) -> tuple[Path, Path]:
    """Write ``net``'s weights as ``weights_path`` (``.safetensors``) and its config as the ``.yaml`` beside it.

    Args:
        net: the network; its floating-point tensors are stored as ``dtype``, the others as they are.
        config: the run config that builds it (``config["model"]``); its run-folder nodes are left out.
        hyper_parameters: the module's metric settings (``metrics_protocol``, ``depth_min``, ``depth_max``).
        dtype: ``torch.float16`` or ``torch.float32``.
        source: what the weights came from (checkpoint name, step), recorded in the YAML.
        inference: how frames are run when nothing else is asked
            (:attr:`htmnet.models.checkpoint.StoredNetwork.inference`: ``image_size``), or None.

    Returns the two files written.
    """
    from safetensors.torch import save_file

    weights_path = Path(weights_path)
    if weights_path.suffix != WEIGHTS_SUFFIX:
        raise UserInputError(f"{weights_path}: a packed model's weights file must end in {WEIGHTS_SUFFIX}")
    tensors = {key: (value.to(dtype) if value.is_floating_point() else value).contiguous()
               for key, value in net.state_dict().items()}
    description = {
        "format": FORMAT_VERSION,
        "dtype": str(dtype).removeprefix("torch."),
        "source": source or {},
        "hyper_parameters": hyper_parameters,
        "config": packed_config(config),
        **({"inference": dict(inference)} if inference else {}),
    }
    config_path = weights_path.with_suffix(".yaml")
    weights_path.parent.mkdir(parents=True, exist_ok=True)
    save_file(tensors, str(weights_path))
    config_path.write_text(yaml.safe_dump(description, sort_keys=False))
    return weights_path, config_path


def read_packed(weights_path: str | Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """The tensors of a packed model and its YAML description, read without unpickling anything.

    Raises:
        FileNotFoundError: no such weights file.
        UserInputError: the weights or the YAML beside them are missing, damaged or of a newer format.
    """
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    weights_path = Path(weights_path)
    if not weights_path.is_file():
        raise FileNotFoundError(f"packed weights not found: {weights_path}")
    config_path = weights_path.with_suffix(".yaml")
    if not config_path.is_file():
        raise UserInputError(f"{weights_path}: its config {config_path.name} is missing beside it; "
                             "pack the checkpoint again (python -m htmnet.pretrained pack CKPT)")
    try:
        tensors = load_file(str(weights_path))
    except (SafetensorError, OSError) as error:
        raise UserInputError(
            f"{weights_path}: cannot read the weights ({error}); the file is truncated or damaged"
        ) from error
    try:
        description = yaml.safe_load(config_path.read_text())
    except yaml.YAMLError as error:
        raise UserInputError(f"{config_path}: not valid YAML ({str(error).splitlines()[0]})") from error
    if (
        not isinstance(description, dict)
        or not isinstance(description.get("config"), dict)
        or "model" not in description["config"]
    ):
        raise UserInputError(
            f"{config_path}: not a packed htmnet config (no config.model); "
            "pack the checkpoint again (python -m htmnet.pretrained pack CKPT)"
        )
    if description.get("format", 0) > FORMAT_VERSION:
        raise UserInputError(
            f"{config_path}: format {description['format']} is newer than this htmnet reads "
            f"({FORMAT_VERSION}); upgrade htmnet"
        )
    return tensors, description


def load_packed(weights_path: str | Path):
    """The network of a packed model (:class:`htmnet.models.checkpoint.StoredNetwork`, fp32, eval mode)."""
    from htmnet.models.checkpoint import NET_PREFIX, StoredNetwork, build_network

    tensors, description = read_packed(weights_path)
    state_dict = {NET_PREFIX + key: value for key, value in tensors.items()}
    net = build_network(weights_path, description["config"]["model"], state_dict)  # copies into the fp32 parameters
    inference = description.get("inference") or {}
    size = inference.get("image_size")
    if size is not None and not (isinstance(size, list) and len(size) == 2
                                 and all(isinstance(side, int) and side > 0 for side in size)):
        raise UserInputError(f"{Path(weights_path).with_suffix('.yaml')}: inference.image_size must be [H, W] "
                             f"in pixels, got {size!r}")
    return StoredNetwork(net=net.float(), config=description["config"],
                         hyper_parameters=description.get("hyper_parameters") or {}, inference=inference)
