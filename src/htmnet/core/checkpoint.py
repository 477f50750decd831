"""The one checkpoint loader: a ``train.py`` checkpoint -> the network its stored config describes.

Every ``.ckpt`` holds the resolved run config under ``hyper_parameters.config`` (a plain dict,
saved by :class:`htmnet.train.module.DepthCompletionModule`) and the module's weights under
``state_dict``, the network's prefixed ``net.``. :func:`load_network` reads the file
(:func:`read_checkpoint`: a truncated, damaged or foreign file is one line naming it), builds
``config["model"]`` (Hydra's ``instantiate``: this is the only place outside the entry layer
that turns a stored config into a network), loads the ``net.`` weights into it and returns it
with the stored settings. Inference (``htmnet.load``, ``predict.py``, ``export.py``,
``eval.py native=true``) runs on that network alone, without Lightning's module;
:meth:`DepthCompletionModule.from_checkpoint` wraps the same network for ``eval.py``.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import torch
from torch import nn

from htmnet.core.errors import UserInputError
from htmnet.models.config_upgrade import upgrade_fusion_config

TRAINING_STATE_KEYS = ("epoch", "global_step", "loops", "optimizer_states")
"""What a checkpoint holds beyond the weights when training can resume from it (Lightning's names)."""
NET_PREFIX = "net."
"""The prefix of the network's weights in a checkpoint's ``state_dict`` (the module's ``net`` attribute)."""
CONFIG_MISMATCH_ERRORS = (ImportError, AttributeError, TypeError, ValueError)
"""What a network's constructor raises when a stored config does not fit this version of the code."""


def _first_line(error: BaseException) -> str:
    text = next((line.strip() for line in str(error).splitlines() if line.strip()), "")
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


def read_checkpoint(path: str | Path, map_location: Any = "cpu", resumable: bool = False) -> dict[str, Any]:
    """Load a ``.ckpt`` written by ``train.py`` and check that it is one.

    Args:
        path: the file.
        map_location: as for ``torch.load``.
        resumable: also require the training state (optimiser, loop progress) that ``ckpt_path=``
            resumes from.

    Raises:
        FileNotFoundError: no such file.
        UserInputError: the file is truncated, damaged, not a torch file, or holds something else
            than an htmnet checkpoint; the message names it.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path} (pass ckpt_path=PATH to a .ckpt written by train.py)")
    try:
        checkpoint = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as error:  # torch and pickle raise many types for a damaged file
        raise UserInputError(
            f"{path}: cannot read checkpoint ({_first_line(error)}); it is truncated or damaged, "
            "use another .ckpt (e.g. the epoch checkpoint beside it)"
        ) from error
    config = checkpoint.get("hyper_parameters", {}).get("config") if isinstance(checkpoint, dict) else None
    if not isinstance(config, dict) or "model" not in config or "state_dict" not in checkpoint:
        raise UserInputError(
            f"{path} is not an htmnet checkpoint (no stored model config or weights); "
            "use a checkpoint written by `python train.py`"
        )
    missing = [key for key in TRAINING_STATE_KEYS if key not in checkpoint] if resumable else []
    if missing:
        raise UserInputError(
            f"{path}: holds weights but no training state ({', '.join(missing)}), so training cannot resume "
            "from it; resume from a last.ckpt, or evaluate it with eval.py"
        )
    return checkpoint


@dataclasses.dataclass(frozen=True)
class StoredNetwork:
    """A checkpoint's network, in eval mode with its trained weights, and the settings stored with it.

    Attributes:
        net: the network, ``forward(rgb, depth, mask=None) -> depth``, on the CPU.
        config: the resolved config of the run that trained it.
        hyper_parameters: the module's other saved arguments (``metrics_protocol``,
            ``depth_min``, ``depth_max``).
    """

    net: nn.Module
    config: dict[str, Any]
    hyper_parameters: dict[str, Any]

    @property
    def data(self) -> dict[str, Any]:
        """The stored data settings (``image_size``, ``depth_min``, ``depth_max``, ``aspect``...)."""
        return self.config.get("data") or {}


def build_network(path: str | Path, model_config: dict[str, Any], state_dict: dict[str, Any]) -> nn.Module:
    """The network a checkpoint read from ``path`` stores: ``model_config`` (its ``config["model"]``)
    built, with the ``net.`` weights of ``state_dict`` loaded.

    Raises:
        UserInputError: the stored config does not build with this version of htmnet, or the
            weights do not fit the network it describes; the message names ``path``.
    """
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate

    try:
        net = instantiate(model_config)
    except InstantiationException as error:
        cause = error.__cause__
        if not isinstance(cause, CONFIG_MISMATCH_ERRORS):
            raise
        raise UserInputError(
            f"{path}: its stored model config does not build with this version of htmnet ({_first_line(cause)}); "
            "the checkpoint was written by another version"
        ) from error
    weights = {key[len(NET_PREFIX):]: value for key, value in state_dict.items() if key.startswith(NET_PREFIX)}
    try:
        missing, unexpected = net.load_state_dict(weights, strict=False)
    except RuntimeError as error:  # a weight of another shape
        raise UserInputError(
            f"{path}: weights do not match the network its config describes ({_first_line(error)}); "
            "the checkpoint was written by another version or config"
        ) from error
    wrong = [NET_PREFIX + key for key in [*missing, *unexpected]]
    if wrong:
        raise UserInputError(
            f"{path}: weights do not match the network its config describes ({len(wrong)} keys differ, "
            f"e.g. {wrong[0]}); the checkpoint was written by another version or config"
        )
    return net.eval()


def load_network(path: str | Path, map_location: Any = "cpu") -> StoredNetwork:
    """The network of a ``train.py`` checkpoint with its trained weights, and the settings stored with it.

    Args:
        path: the ``.ckpt`` file, or a packed model (:mod:`htmnet.pretrained`): ``pretrained``, its
            ``.safetensors`` file or its folder.
        map_location: where ``torch.load`` puts the stored tensors (the network is built on the
            CPU and the weights copied into it).
    """
    from htmnet.pretrained import load_packed, packed_weights_path

    packed = packed_weights_path(path)  # ``pretrained``, a .safetensors file or its folder: weights-only, no pickle
    if packed is not None:
        return load_packed(packed)
    checkpoint = read_checkpoint(path, map_location=map_location)
    hyper_parameters = checkpoint["hyper_parameters"]
    config = upgrade_fusion_config(hyper_parameters["config"])  # checkpoints from before the block factory load too
    return StoredNetwork(
        net=build_network(path, config["model"], checkpoint["state_dict"]),
        config=config,
        hyper_parameters={key: value for key, value in hyper_parameters.items() if key != "config"},
    )
