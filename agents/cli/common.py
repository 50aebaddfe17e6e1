"""What the commands share: a parser whose errors are :class:`~agents.errors.UserError`, the runner that turns
those into one line on stderr and exit status 2, and the checks of common flags.

A command raises :class:`~agents.errors.UserError` for anything the user can fix and runs under
:func:`run_cli`::

    from agents.cli.common import ArgumentParser, run_cli
    from agents.errors import UserError

    def main(argv: list[str] | None = None) -> None:
        args = ArgumentParser(description=__doc__).parse_args(argv)  # its errors are UserErrors too
        if args.episodes < 1:
            raise UserError(f"--episodes {args.episodes} must be at least 1")

    if __name__ == "__main__":
        run_cli(main)

Every other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import math
import shlex
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any, NoReturn

from agents.errors import UserError, one_line

#: The exit status of a user's mistake (the same as argparse's).
USAGE_EXIT = 2
#: The exit status after Ctrl-C (128 + SIGINT).
INTERRUPT_EXIT = 130


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose errors raise :class:`UserError` instead of printing the usage, and
    whose help shows every flag's default."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        """Raise the parse error as a :class:`UserError` (``--help`` still prints the usage)."""
        raise UserError(f"{message} (see --help)")


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """The description as written, and ``(default: X)`` after every flag's help that has a default and does not
    already say it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        shown = action.default not in (None, False, argparse.SUPPRESS) and action.option_strings
        if shown and "default" not in text:
            text += " (default: %(default)s)"
        return text


def _terminate(signum: int, frame: object) -> NoReturn:
    # SIGTERM (a scheduler's or `kill`'s stop) takes the same path as Ctrl-C: a training run checkpoints.
    raise KeyboardInterrupt


def run_cli(main: Callable[[list[str] | None], Any], argv: list[str] | None = None, prog: str | None = None) -> None:
    """Run ``main(argv)``; a :class:`UserError` becomes ``PROG: error: MESSAGE`` on stderr and exit status 2,
    Ctrl-C or SIGTERM ``PROG: interrupted`` and status 130.

    Parameters
    ----------
    main
        The script's entry point, taking the argument list (``None``: ``sys.argv[1:]``).
    argv
        The arguments; ``None`` for the command line's.
    prog
        The name shown before the message; the script's file name by default.
    """
    prog = prog or Path(sys.argv[0]).stem
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        main(argv)
    except UserError as err:
        print(f"{prog}: error: {one_line(err)}", file=sys.stderr)
        raise SystemExit(USAGE_EXIT) from None
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        raise SystemExit(INTERRUPT_EXIT) from None
    finally:
        signal.signal(signal.SIGTERM, previous)


def check_at_least(flag: str, value: float | None, minimum: float) -> None:
    """A :class:`UserError` unless ``value`` (a flag's, ``None`` when not given) is at least ``minimum``."""
    if value is not None and not (math.isfinite(value) and value >= minimum):
        raise UserError(f"{flag} {value} must be at least {minimum}")


def check_seed(flag: str, value: int | None) -> None:
    """A :class:`UserError` unless ``value`` is a seed: an integer >= 0 (``None``: not given)."""
    if value is not None and value < 0:
        raise UserError(f"{flag} {value} must be an integer >= 0")


def split_list(flag: str, text: str) -> list[str]:
    """The comma-separated entries of a flag's value, stripped; none at all is a :class:`UserError`."""
    items = [item.strip() for item in text.split(",") if item.strip()]
    if not items:
        raise UserError(f"{flag} {text!r} names nothing")
    return items


def add_output_arguments(parser: argparse.ArgumentParser, default: Path, what: str) -> None:
    """``--out`` (a folder, default ``default``) and ``--overwrite`` (write into a non-empty one)."""
    parser.add_argument("--out", type=Path, default=default, help=f"the folder for {what} (default {default})")
    parser.add_argument(
        "--overwrite", action="store_true", help="write into --out even if it is not empty, replacing its files"
    )


def prepare_output_folder(out: Path, overwrite: bool) -> None:
    """Create ``out``; one that holds anything is a :class:`UserError` unless ``overwrite``."""
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out} is a file, not a folder")
    if out.is_dir() and not overwrite and any(out.iterdir()):
        raise UserError(f"--out {out} is not empty: choose another folder, or give --overwrite to write into it")
    out.mkdir(parents=True, exist_ok=True)


# ---------------------------------------------------------------------------------------------------------
# One parser definition per command, for the script and for ``atmotether COMMAND``


def summary(module: ModuleType) -> str:
    """The first line of a command module's docstring, without its full stop."""
    return (module.__doc__ or "").strip().splitlines()[0].rstrip(".")


def command_parser(module: ModuleType, prog: str | None = None) -> ArgumentParser:
    """The parser of one command module: its docstring as the description, its ``add_arguments``."""
    parser = ArgumentParser(prog=prog, description=module.__doc__)
    module.add_arguments(parser)
    return parser


def run_command(module: ModuleType, argv: Sequence[str] | None = None, prog: str | None = None) -> Any:
    """Parse ``argv`` (``None``: ``sys.argv[1:]``) with the command's parser and run it; what it returns.

    Parameters
    ----------
    module
        A module of :mod:`agents.cli.commands`.
    argv
        The arguments.
    prog
        The command as the user types it (``python -m scripts.evaluate``), for the usage and the command line
        recorded in the outputs.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    args = command_parser(module, prog).parse_args(argv)
    return module.run(args, command=shlex.join([*shlex.split(prog or module.__name__), *argv]))
