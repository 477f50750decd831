"""The one checkpoint loader: a ``train.py`` checkpoint -> the network its stored config describes.

Every ``.ckpt`` holds the resolved run config under ``hyper_parameters.config`` (a plain dict,
saved by :class:`htmnet.train.module.DepthCompletionModule`) and the module's weights under
``state_dict``, the network's prefixed ``net.``. :func:`load_network` reads the file
(:func:`read_checkpoint`: a truncated, damaged or foreign file is one line naming it; the file is
read as data only, never as code, see below), builds
``config["model"]`` (Hydra's ``instantiate``: this is the only place outside the entry layer
that turns a stored config into a network), loads the ``net.`` weights into it and returns it
with the stored settings.

Checkpoints are shared and downloaded, so reading one never runs code: ``torch.load`` with
``weights_only=True`` accepts tensors and plain Python data only (plus numpy's RNG-state array,
which checkpoints of format 0 carry), and a file whose pickle names any other object, such as
``os.system``, is refused with one line before anything in it runs. Each checkpoint records its
format (:data:`FORMAT_KEY`, written by :class:`htmnet.train.checkpointing.AtomicCheckpointIO`);
one written by a newer htmnet is refused by name. Inference (``htmnet.load``, ``predict.py``, ``export.py``,
``eval.py native=true``) runs on that network alone, without Lightning's module;
:meth:`DepthCompletionModule.from_checkpoint` wraps the same network for ``eval.py``.
"""
from __future__ import annotations

import dataclasses
import pickle
import re
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from htmnet.core.errors import UserInputError
from htmnet.models.config_upgrade import upgrade_fusion_config

TRAINING_STATE_KEYS = ("epoch", "global_step", "loops", "optimizer_states")
"""What a checkpoint holds beyond the weights when training can resume from it (Lightning's names)."""
NET_PREFIX = "net."
"""The prefix of the network's weights in a checkpoint's ``state_dict`` (the module's ``net`` attribute)."""
FORMAT_KEY = "htmnet_checkpoint_format"
"""The checkpoint's format number; files without it are of format 0 (numpy RNG state as an array)."""
CHECKPOINT_FORMAT = 1
"""The format this version writes and the newest it reads (1: RNG states as tensors and plain data only)."""
FORMAT_0_GLOBALS = (np._core.multiarray._reconstruct, np.ndarray, np.dtype, np.dtypes.UInt32DType)
"""The only objects besides tensors and plain data a checkpoint may hold: the numpy RNG state of format 0."""
WEIGHTS_ONLY_ADVICE = ("Weights only load failed", "Please file an issue", "Check the documentation", "(1)", "(2)")
"""The lines of torch's refusal of a pickle that are advice (to load it unsafely, among others), not its reason."""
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
        with torch.serialization.safe_globals(list(FORMAT_0_GLOBALS)):
            checkpoint = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as error:  # torch and pickle raise many types for a damaged file
        if isinstance(error, pickle.UnpicklingError):  # torch's own reason, without its advice to load it unsafely
            refused = re.search(r"GLOBAL ([\w.]+)", str(error))
            if refused is not None:
                raise UserInputError(
                    f"{path}: refused, it holds pickled objects, not only weights and settings ({refused.group(1)}); "
                    "loading it could run code, so it is not loaded: use a checkpoint written by `python train.py` "
                    "from a source you trust"
                ) from error
            reason = next((line.strip() for line in str(error).splitlines()
                           if line.strip() and not line.strip().startswith(WEIGHTS_ONLY_ADVICE)), "")
            reason = f"UnpicklingError: {reason}"
        else:
            reason = _first_line(error)
        raise UserInputError(
            f"{path}: cannot read checkpoint ({reason}); it is truncated or damaged, "
            "use another .ckpt (e.g. the epoch checkpoint beside it)"
        ) from error
    config = checkpoint.get("hyper_parameters", {}).get("config") if isinstance(checkpoint, dict) else None
    if not isinstance(config, dict) or "model" not in config or "state_dict" not in checkpoint:
        raise UserInputError(
            f"{path} is not an htmnet checkpoint (no stored model config or weights); "
            "use a checkpoint written by `python train.py`"
        )
    written = checkpoint.get(FORMAT_KEY, 0)
    if not isinstance(written, int) or written > CHECKPOINT_FORMAT:
        raise UserInputError(
            f"{path}: written by a newer htmnet ({FORMAT_KEY}={written!r}; this version reads up to "
            f"{CHECKPOINT_FORMAT}): upgrade htmnet to load it"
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
        inference: how the network is run on frames when nothing else is asked, where that
            differs from its training: ``image_size``, the working size ``(h, w)``. A packed model
            may carry it (the size its model card's figures were measured at); a ``.ckpt`` never does.
    """

    net: nn.Module
    config: dict[str, Any]
    hyper_parameters: dict[str, Any]
    inference: dict[str, Any] = dataclasses.field(default_factory=dict)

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
