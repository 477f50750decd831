"""Errors that mean the user's input or configuration is wrong (not a bug in htmnet).

The command-line entry points print these as one line and exit with status 2, without a
traceback. Messages name the file or setting and say how to fix it.
"""
from __future__ import annotations

from os import PathLike
from pathlib import Path


class UserInputError(ValueError):
    """Bad input: a wrong file, value, shape or setting. The message says what and how to fix it."""


class TrainingDivergedError(UserInputError):
    """A training step produced a non-finite loss or gradient; the settings (learning rate, gradient
    clipping) or the data need changing. Raised before the step can reach a checkpoint."""


class CorruptFileError(UserInputError):
    """A file exists but cannot be decoded or holds the wrong kind of data."""

    def __init__(self, path: str | PathLike, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


USER_ERRORS = (UserInputError, FileNotFoundError, NotADirectoryError, IsADirectoryError, PermissionError)
"""What bad input raises: htmnet's own errors and the OS's for a missing or unreadable path."""
