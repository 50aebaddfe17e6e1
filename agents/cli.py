"""The ``atmotether`` command and the plumbing its commands share: a user's mistake is one line on stderr and
exit status 2.

``atmotether COMMAND ...`` runs one of :data:`COMMANDS`; each is a module of :mod:`agents.commands` with
``add_arguments(parser)`` (its flags) and ``run(args, command)`` (what it does), and each has a script,
``python -m scripts.<name>`` in the repository, that parses the same flags with :func:`run_command`.

A command raises :class:`UserError` for anything the user can fix (a bad flag or config value, a missing or
incomplete file, an output folder in use) and runs under :func:`run_cli`::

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
import math
import shlex
import sys
from collections.abc import Callable, Sequence
from importlib import import_module
from pathlib import Path
from types import ModuleType
from typing import Any, NoReturn

#: The exit status of a user's mistake (the same as argparse's).
USAGE_EXIT = 2
#: The exit status after Ctrl-C (128 + SIGINT).
INTERRUPT_EXIT = 130
#: The subcommands of ``atmotether``, each the module ``agents.commands.<name>``.
COMMANDS = ("reproduce", "evaluate", "train", "tune", "ship", "seeds", "compare", "benchmark", "feasibility")
PROG = "atmotether"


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


# ---------------------------------------------------------------------------------------------------------
# Checks the commands share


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
# Commands: one parser definition each, for the script and for ``atmotether COMMAND``


def command_module(name: str) -> ModuleType:
    """The module of command ``name`` (``agents.commands.<name>``)."""
    return import_module(f"agents.commands.{name}")


def _summary(module: ModuleType) -> str:
    return (module.__doc__ or "").strip().splitlines()[0].rstrip(".")


def command_parser(module: ModuleType, prog: str | None = None) -> ArgumentParser:
    """The parser of one command module: its docstring as the description, its ``add_arguments``."""
    parser = ArgumentParser(prog=prog, description=module.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    module.add_arguments(parser)
    return parser


def run_command(module: ModuleType, argv: Sequence[str] | None = None, prog: str | None = None) -> Any:
    """Parse ``argv`` (``None``: ``sys.argv[1:]``) with the command's parser and run it; what it returns.

    :param module: a module of :mod:`agents.commands`.
    :param prog: the command as the user types it (``python -m scripts.evaluate``), for the usage and the
        command line recorded in the outputs.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    args = command_parser(module, prog).parse_args(argv)
    return module.run(args, command=shlex.join([*shlex.split(prog or module.__name__), *argv]))


def build_parser() -> ArgumentParser:
    """The parser of ``atmotether``: one subcommand per entry of :data:`COMMANDS`."""
    parser = ArgumentParser(
        prog=PROG,
        description="AtmoTether: the paper's reproduction, the evaluation of agents, training, shipping, the "
        "policy comparison and the benchmark. `atmotether COMMAND --help` lists a command's flags.",
    )
    from tether_env.provenance import installed_version

    parser.add_argument("--version", action="version", version=installed_version())
    commands = parser.add_subparsers(dest="_command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        module = command_module(name)
        sub = commands.add_parser(
            name,
            help=_summary(module),
            description=module.__doc__,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(sub)
        sub.set_defaults(_run=module.run)
    return parser


def _dispatch(argv: list[str] | None) -> Any:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    return args._run(args, command=shlex.join([PROG, *argv]))


def main(argv: list[str] | None = None) -> None:
    """The ``atmotether`` command (the entry point in ``pyproject.toml``): mistakes are one line and status 2."""
    run_cli(_dispatch, argv, prog=PROG)
