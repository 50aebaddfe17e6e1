"""Reproduce Biswell & Puig-Suari (1999): ``atmotether reproduce`` in the repository.

    python -m scripts.reproduce_paper --out reproduction [--orbits 3] [--orbit-phases 8]

The flags are :mod:`agents.cli.commands.reproduce`'s (``--help`` lists them); the computation, ``report.json``
and its keys are :mod:`tether_env.reproduction.report`'s, the figures :mod:`tether_env.reproduction.figures`'s
and ``report.md`` :mod:`tether_env.reproduction.text`'s.
"""

from __future__ import annotations

from typing import Any

from agents.cli.commands import reproduce
from agents.cli.common import run_cli, run_command


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Reproduce as the command line asks; the report. A mistake raises :class:`agents.errors.UserError`."""
    return run_command(reproduce, argv, prog="python -m scripts.reproduce_paper")


if __name__ == "__main__":
    run_cli(main)
