"""The ``atmotether`` command: one subcommand per module of :mod:`agents.cli.commands`.

Each command module has ``add_arguments(parser)`` (its flags) and ``run(args, command)`` (what it does), and
each has a script, ``python -m scripts.<name>`` in the repository, that parses the same flags with
:func:`agents.cli.common.run_command`. A mistake is one line on stderr and exit status 2.
"""

from __future__ import annotations

import shlex
import sys
from types import MappingProxyType, ModuleType
from typing import Any

from agents.cli.commands import (
    benchmark,
    compare,
    evaluate,
    feasibility,
    oracle,
    reproduce,
    seeds,
    ship,
    tolerance,
    train,
    tune,
)
from agents.cli.common import ArgumentParser, run_cli, summary

PROG = "atmotether"
#: The subcommands of ``atmotether``, by name, in the order ``--help`` lists them.
COMMANDS: MappingProxyType[str, ModuleType] = MappingProxyType(
    {
        "reproduce": reproduce,
        "evaluate": evaluate,
        "train": train,
        "tune": tune,
        "ship": ship,
        "seeds": seeds,
        "compare": compare,
        "benchmark": benchmark,
        "feasibility": feasibility,
        "oracle": oracle,
        "tolerance": tolerance,
    }
)


def build_parser() -> ArgumentParser:
    """The parser of ``atmotether``: one subcommand per entry of :data:`COMMANDS`."""
    from tether_env.provenance import installed_version

    parser = ArgumentParser(
        prog=PROG,
        description="AtmoTether: the paper's reproduction, the evaluation of agents, training, shipping, the "
        "policy comparison and the benchmark. atmotether COMMAND --help lists a command's flags.",
    )
    parser.add_argument("--version", action="version", version=installed_version())
    commands = parser.add_subparsers(dest="_command", metavar="COMMAND", required=True)
    for name, module in COMMANDS.items():
        sub = commands.add_parser(name, help=summary(module), description=module.__doc__)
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
