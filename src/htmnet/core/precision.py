"""The precision a run computes in, in the one vocabulary users write: Lightning's ``precision``
strings, for ``trainer.precision`` and ``bench.precision`` alike.

``32-true`` is fp32 throughout; ``bf16-mixed`` is bf16 autocast around an fp32 network.
:func:`benchmark_precision` maps them, once, to the benchmark's names of the autocast dtype
(``fp32``, ``bf16``: :mod:`htmnet.perf.benchmark`, bench.json, the speed levers' rows).
"""
from __future__ import annotations

from htmnet.core import device
from htmnet.core.errors import ArgumentError

BENCHMARK_PRECISIONS = {"32-true": "fp32", "bf16-mixed": "bf16"}
"""Each precision a user may write -> the benchmark's name of the dtype its forward passes compute in."""


def fastest_precision() -> str:
    """Lightning's ``precision`` for the main job: ``bf16-mixed`` on native bf16, else ``32-true``."""
    return "bf16-mixed" if device.has_native_bf16() else "32-true"


def benchmark_precision(precision: str) -> str:
    """The benchmark's name (``fp32``, ``bf16``) of a user's ``precision`` (``32-true``, ``bf16-mixed``).

    Raises:
        ArgumentError: not one of :data:`BENCHMARK_PRECISIONS`.
    """
    if precision not in BENCHMARK_PRECISIONS:
        raise ArgumentError(f"{{precision}}={precision!r}: choose one of {', '.join(BENCHMARK_PRECISIONS)} "
                            "(Lightning's precision strings, as for trainer.precision)", "precision")
    return BENCHMARK_PRECISIONS[precision]
