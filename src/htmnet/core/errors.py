"""Errors that mean the user's input or configuration is wrong (not a bug in htmnet).

The command-line entry points print these as one line and exit with status 2, without a
traceback. Messages name the file or setting and say how to fix it.
"""
from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from os import PathLike
from pathlib import Path


class UserInputError(ValueError):
    """Bad input: a wrong file, value, shape or setting. The message says what and how to fix it."""


class ArgumentError(UserInputError):
    """Bad input carried by named arguments of a library call.

    ``template`` writes each argument as ``{name}``; the message shows the argument names, and
    an entry point restates it with the config keys that set them (:func:`named_by_config`):
    ``ArgumentError("give both {check_rgb}= and {check_depth}=", "check_rgb", "check_depth")``.
    """

    def __init__(self, template: str, *arguments: str) -> None:
        self.template = template
        self.arguments = arguments
        super().__init__(self.naming({}))

    def naming(self, keys: Mapping[str, str]) -> str:
        """The message with each argument written as its key in ``keys`` (or as itself)."""
        text = self.template
        for name in self.arguments:
            text = text.replace("{" + name + "}", keys.get(name, name))
        return text

    def renamed(self, names: Mapping[str, str]) -> ArgumentError:
        """This error in a caller's words: each argument in ``names`` (argument -> the caller's name for
        it) renamed, e.g. ``reduction`` -> ``msfm_reduction``, or ``head_dim`` of a factory passed as
        ``block`` -> ``block.head_dim`` (a dotted name: a setting of the config node ``block``)."""
        arguments = [names.get(name, name) for name in self.arguments]
        return ArgumentError(self.naming({name: "{" + new + "}" for name, new in zip(self.arguments, arguments)}),
                             *arguments)


@contextmanager
def named_by_config(keys: Mapping[str, str]) -> Iterator[None]:
    """Re-raise an :class:`ArgumentError` of the block naming the config keys (``keys``: argument ->
    key) that set its arguments, as a :class:`UserInputError`."""
    try:
        yield
    except ArgumentError as error:
        raise UserInputError(error.naming(keys)) from error


class TrainingDivergedError(UserInputError):
    """A training step produced a non-finite loss or gradient; the settings (learning rate, gradient
    clipping) or the data need changing. Raised before the step can reach a checkpoint."""


class CorruptFileError(UserInputError):
    """A file exists but cannot be decoded or holds the wrong kind of data."""

    def __init__(self, path: str | PathLike, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class RunStopped(BaseException):
    """A run stopped by a signal (SIGTERM, SIGUSR1: :mod:`htmnet.train.preemption`,
    :mod:`htmnet.core.stop_signals`); the message says which step is saved where. ``exit_status`` is
    128 + the signal's number.

    Raised by a signal handler wherever the run is, it is no error of that code: like
    ``KeyboardInterrupt`` it is a ``BaseException``, which the libraries' ``except Exception`` blocks
    let through (Hydra wraps what a constructor raises in ``InstantiationException``, marks a sweep
    job that raised FAILED and turns a callback's exceptions into warnings)."""

    def __init__(self, message: str, signum: int) -> None:
        super().__init__(message)
        self.exit_status = 128 + int(signum)


USER_ERRORS = (UserInputError, FileNotFoundError, NotADirectoryError, IsADirectoryError, PermissionError)
"""What bad input raises: htmnet's own errors and the OS's for a missing or unreadable path."""
