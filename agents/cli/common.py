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
import os
import re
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
#: ``--workers`` is at most this many times the machine's cores: more processes only compete for them.
WORKERS_PER_CORE = 4

# A Sphinx role (:mod:`x`, :func:`~a.b.c`, :py:class:`x`, :ref:`text <target>`) and a reST literal (``x``).
_ROLE = re.compile(r":(?:py:)?[a-z]+:`(?P<target>[^`]+)`")
_LITERAL = re.compile(r"``(?P<text>.+?)``", re.DOTALL)


def _role_text(match: re.Match[str]) -> str:
    target = match["target"]
    titled = re.fullmatch(r"(?P<title>.+?)\s*<[^<>]+>", target, re.DOTALL)
    if titled:
        return titled["title"]
    if target.startswith("~"):
        return target[1:].rsplit(".", 1)[-1]
    return target.lstrip("!")


def plain_text(text: str) -> str:
    """``text`` (a docstring in reStructuredText) as plain text for ``--help``.

    Parameters
    ----------
    text
        reStructuredText: Sphinx roles (``:mod:`agents.config```, ``:func:`~agents.files.atomic_write```) become
        the name they show, literals lose their double backticks, and a paragraph's closing ``::`` (a literal
        block follows) becomes ``:``.

    Returns
    -------
    str
        The text without markup; its lines and indentation are kept.
    """
    text = _ROLE.sub(_role_text, text)
    text = _LITERAL.sub(lambda match: match["text"], text)
    return re.sub(r"(?<=\S)::$", ":", text, flags=re.MULTILINE)


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose errors raise :class:`UserError` instead of printing the usage, whose
    description is shown as plain text (:func:`plain_text`: a command module's docstring is reStructuredText),
    and whose help shows every flag's default."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        for key in ("description", "epilog"):
            if kwargs.get(key):
                kwargs[key] = plain_text(kwargs[key])
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        """Raise the parse error as a :class:`UserError` (``--help`` still prints the usage)."""
        raise UserError(f"{message} (see --help)")


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """The description as written, and ``(default: X)`` after the help of every flag whose default is a value
    (not ``None``, ``False`` or suppressed) unless the help already says ``(default: ...)``.

    A flag whose default is ``None`` but which stands for a value (``--seed``: 0) says so itself, in the same
    form: ``(default: 0)``.
    """

    def _get_help_string(self, action: argparse.Action) -> str:
        text = plain_text(action.help or "")
        if has_shown_default(action) and "(default: " not in text:
            text += " (default: %(default)s)"
        return text


def has_shown_default(action: argparse.Action) -> bool:
    """Whether ``--help`` shows ``action``'s default: a flag's default that is a value (0 too), not ``None``,
    ``False`` (a switch) or suppressed (``--help``, ``--version``)."""
    default = action.default
    return bool(action.option_strings) and not (default is None or default is False or default == argparse.SUPPRESS)


class _Terminate:
    """SIGTERM (a scheduler's or `kill`'s stop) takes the same path as Ctrl-C in the process that runs the
    command, so that a training run checkpoints; a process forked from it (an evaluation pool's worker, which
    the pool stops with SIGTERM) dies as SIGTERM would have it."""

    def __init__(self) -> None:
        self.pid = os.getpid()

    def __call__(self, signum: int, frame: object) -> None:
        if os.getpid() != self.pid:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            return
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
    previous = signal.signal(signal.SIGTERM, _Terminate())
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


def max_workers() -> int:
    """The most worker processes a command starts: :data:`WORKERS_PER_CORE` times this machine's cores."""
    return WORKERS_PER_CORE * (os.cpu_count() or 1)


def check_workers(flag: str, value: int | None) -> None:
    """A :class:`UserError` unless ``value`` (a count of processes; ``None``: not given) is in
    ``[1, max_workers()]``."""
    check_at_least(flag, value, 1)
    if value is not None and value > max_workers():
        raise UserError(
            f"{flag} {value} must be at most {max_workers()} ({WORKERS_PER_CORE} x the {os.cpu_count() or 1} "
            f"cores of this machine; more processes only compete for them): the allowed range is [1, {max_workers()}]"
        )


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
    parser.add_argument("--out", type=Path, default=default, help=f"the folder for {what}")
    parser.add_argument(
        "--overwrite", action="store_true", help="write into --out even if it is not empty, replacing its files"
    )


def add_workers_argument(parser: argparse.ArgumentParser, default: int, what: str = "") -> None:
    """``--workers``: processes, validated later by :func:`check_workers`; ``what`` says what they run."""
    parser.add_argument(
        "--workers",
        type=int,
        default=default,
        help=f"processes{what}, from 1 to {max_workers()} ({WORKERS_PER_CORE} x the cores) (default: {default})",
    )


def add_agents_argument(parser: argparse.ArgumentParser, default: str | None = "lqr", help: str | None = None) -> None:
    """``--agents``: a comma-separated list, split by :func:`split_list` and checked by :func:`check_agent_folders`;
    by default the registered agents, trained runs and policies of one's own."""
    from agents.controllers.registry import AGENT_SPECS

    parser.add_argument(
        "--agents",
        default=default,
        help=help
        or f"comma-separated: registered agents ({','.join(AGENT_SPECS)}), LABEL=MODEL_DIR (a trained run) or "
        "LABEL=package.module:attribute (a policy of your own: a callable obs -> action, or an object with predict)",
    )


def _first_existing(path: Path) -> Path | None:
    """``path`` or the nearest of its parents that exists (``None``: none does, as for a relative path)."""
    for candidate in (path, *path.parents):
        if candidate.exists():
            return candidate
    return None


def check_folder_path(flag: str, path: Path) -> None:
    """A :class:`UserError` unless ``path`` can be a folder: it is one, or it can be created (the nearest of its
    parents that exists is a folder). Nothing is created.

    Parameters
    ----------
    flag
        The flag that named it, for the message (``--out``).
    path
        The folder.
    """
    found = _first_existing(path)
    if found == path and not path.is_dir():
        raise UserError(f"{flag} {path} is a file, not a folder")
    if found is not None and not found.is_dir():
        raise UserError(f"{flag} {path}: {found} is a file, not a folder, so {path} cannot be created")


def check_file_path(flag: str, path: Path) -> None:
    """A :class:`UserError` unless a file can be written at ``path``: it is not a folder, and the nearest of its
    parents that exists is a folder. Nothing is created.

    Parameters
    ----------
    flag
        The flag that named it, for the message (``--json``).
    path
        The file.
    """
    if path.is_dir():
        raise UserError(f"{flag} {path} is a folder, not a file")
    found = _first_existing(path.parent)
    if found is not None and not found.is_dir():
        raise UserError(f"{flag} {path}: {found} is a file, not a folder, so {path} cannot be written")


def prepare_output_folder(out: Path, overwrite: bool) -> None:
    """Create ``out``; one that holds anything is a :class:`UserError` unless ``overwrite``, and so is one that
    cannot be created (a file in its place or above it, no permission)."""
    check_folder_path("--out", out)
    if out.is_dir() and not overwrite and any(out.iterdir()):
        raise UserError(f"--out {out} is not empty: choose another folder, or give --overwrite to write into it")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UserError(f"--out {out} cannot be created: {err.strerror or err}") from None


def check_text_file(flag: str, path: Path) -> None:
    """A :class:`UserError` unless ``path``, if it exists, is a file of UTF-8 text (a config, ``run.json``, a
    learning curve): a binary file is named in one line rather than failing later in a decoder.

    Parameters
    ----------
    flag
        The flag that named it or its folder, for the message (``--config``).
    path
        The file.
    """
    if not path.exists():
        return
    if path.is_dir():
        raise UserError(f"{flag}: {path} is a folder, not a file")
    try:
        path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as err:
        raise UserError(
            f"{flag}: {path} is not UTF-8 text (byte 0x{err.object[err.start]:02x} at offset {err.start}): "
            "is it the right file?"
        ) from None
    except OSError as err:
        raise UserError(f"{flag}: {path} cannot be read: {err.strerror or err}") from None


#: The text files of a run or model folder (:mod:`agents.workbench.runs`), which :func:`check_run_folder` reads.
RUN_TEXT_FILES = ("run.json", "config.yaml", "learning_curve.csv")


def check_run_folder(flag: str, path: Path) -> None:
    """A :class:`UserError` if ``path`` is a file rather than a run or model folder, or if one of its text files
    (:data:`RUN_TEXT_FILES`) is not UTF-8 text; a folder that does not exist, or lacks a file, is left to the
    reader of the folder, whose message names what is missing.

    Parameters
    ----------
    flag
        The flag that named it (``--agents``, ``runs``), for the message.
    path
        The folder.
    """
    if path.exists() and not path.is_dir():
        raise UserError(f"{flag}: {path} is a file, not a run folder")
    if path.is_dir():
        for name in RUN_TEXT_FILES:
            check_text_file(flag, path / name)


def check_agent_folders(flag: str, agents: Sequence[str]) -> None:
    """:func:`check_run_folder` for every ``LABEL=MODEL_DIR`` of ``agents`` (a registered agent's folder, and a
    ``LABEL=package.module:attribute``, are not the user's files)."""
    from agents.controllers.registry import parse_agent

    for text in agents:
        try:
            ref = parse_agent(text)
        except UserError:
            continue  # the command's own check names it
        if ref.is_folder:
            check_run_folder(f"{flag} {text}", Path(ref.source))


# ---------------------------------------------------------------------------------------------------------
# One parser definition per command, for the script and for ``atmotether COMMAND``


def summary(module: ModuleType) -> str:
    """The first line of a command module's docstring as plain text (:func:`plain_text`), without its full stop."""
    return plain_text((module.__doc__ or "").strip().splitlines()[0]).rstrip(".")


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
