"""The errors a user can fix, at the bottom of ``agents``: every other module may import this one, and it
imports nothing of the project.

A :class:`UserError` is a mistake the user can correct (a bad flag or config value, a missing or incomplete
file, an output folder in use); the command line prints its message as one line and exits with status 2
(:func:`agents.cli.common.run_cli`). Every other exception is a bug and keeps its traceback. Each subclass is
also the built-in exception a caller would expect, so code that catches those keeps working.
"""

from __future__ import annotations


class UserError(Exception):
    """A mistake the user can fix; the message says what is wrong and what is allowed."""


class MissingFileError(UserError, FileNotFoundError):
    """A file the user named, or one a folder must hold, is not there; the message names it."""


class ConfigError(UserError, ValueError):
    """A config that cannot be trained; the message names the key, its value and what is allowed."""


class RunFolderError(UserError, ValueError):
    """A run or model folder that cannot be used as asked; the message names the folder and the file."""


class RunLockedError(RunFolderError):
    """Another process is training in the run folder."""


def one_line(message: object) -> str:
    """``message`` as a single line: its lines joined with spaces."""
    return " ".join(str(message).split())


class UnknownNameError(UserError, ValueError):
    """A name that no registry holds (an agent, a suite); the message lists the registered ones."""
