"""Errors that mean the user's input or configuration is wrong (not a bug in htmnet).

The command-line entry points print these as one line and exit with status 2, without a
traceback. Messages name the file or setting and say how to fix it.
"""
from __future__ import annotations


class UserInputError(ValueError):
    """Bad input: a wrong file, value, shape or setting. The message says what and how to fix it."""


class CorruptFileError(UserInputError):
    """A file exists but cannot be read as what it should be."""
