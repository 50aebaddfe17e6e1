"""Command-line plumbing shared by the scripts: a user's mistake is one line on stderr and exit status 2.

A script raises :class:`UserError` for anything the user can fix (a bad flag or config value, a missing or
incomplete file, a run folder in use) and wraps its ``main`` in :func:`run_cli`::

    from agents.cli import ArgumentParser, UserError, run_cli

    def main(argv: list[str] | None = None) -> None:
        args = ArgumentParser(description=__doc__).parse_args(argv)  # its errors are UserErrors too
        if args.episodes < 1:
            raise UserError(f"--episodes {args.episodes} must be at least 1")

    if __name__ == "__main__":
        run_cli(main)

Every other exception is a bug and keeps its traceback. Library errors that are the user's to fix subclass
``UserError`` as well as the usual built-in (``agents.config.ConfigError`` is also a ``ValueError``,
:class:`MissingFileError` also a ``FileNotFoundError``), so code that catches those keeps working.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

#: The exit status of a user's mistake (the same as argparse's).
USAGE_EXIT = 2
#: The exit status after Ctrl-C (128 + SIGINT).
INTERRUPT_EXIT = 130


class UserError(Exception):
    """A mistake the user can fix; :func:`run_cli` prints its message as one line and exits with status 2."""


class MissingFileError(UserError, FileNotFoundError):
    """A file the user named, or one a folder must hold, is not there; the message names it."""


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose errors raise :class:`UserError` instead of printing the usage."""

    def error(self, message: str) -> NoReturn:
        """Raise the parse error as a :class:`UserError` (``--help`` still prints the usage)."""
        raise UserError(f"{message} (see --help)")


def one_line(message: object) -> str:
    """``message`` as a single line: its lines joined with spaces."""
    return " ".join(str(message).split())


def run_cli(main: Callable[[list[str] | None], Any], argv: list[str] | None = None, prog: str | None = None) -> None:
    """Run ``main(argv)``; a :class:`UserError` becomes ``PROG: error: MESSAGE`` on stderr and exit status 2,
    Ctrl-C ``PROG: interrupted`` and status 130.

    :param main: the script's entry point, taking the argument list (``None``: ``sys.argv[1:]``).
    :param argv: the arguments; ``None`` for the command line's.
    :param prog: the name shown before the message; the script's file name by default.
    """
    prog = prog or Path(sys.argv[0]).stem
    try:
        main(argv)
    except UserError as err:
        print(f"{prog}: error: {one_line(err)}", file=sys.stderr)
        raise SystemExit(USAGE_EXIT) from None
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        raise SystemExit(INTERRUPT_EXIT) from None
