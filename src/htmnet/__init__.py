"""HTMNet: depth completion for transparent and reflective objects.

``htmnet.load(ckpt_path, device="cpu")`` returns a :class:`htmnet.infer.completer.DepthCompleter`
for a checkpoint written by ``train.py`` (or a packed ``.safetensors``); ``htmnet.load()`` for the
pretrained model that ships with the package (:mod:`htmnet.pretrained`). It is imported on first use, so that
``import htmnet.<module>`` does not pull in torch and Lightning.
"""
from __future__ import annotations

__all__ = ["load"]


def __getattr__(name: str):
    if name == "load":
        from htmnet.infer.completer import load

        return load
    raise AttributeError(f"module 'htmnet' has no attribute {name!r}")
