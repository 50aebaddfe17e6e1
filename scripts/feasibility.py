"""Trajectory optimisation where the reference LQR loses the probe: ``atmotether feasibility`` in the repository.

    python -m scripts.feasibility --thrust-law held --out feasibility

The flags and the files are :mod:`agents.cli.commands.feasibility`'s (``--help`` lists them); the study is
:mod:`agents.workbench.feasibility`.
"""

from __future__ import annotations

from typing import Any

from agents.cli.commands import feasibility
from agents.cli.common import run_cli, run_command


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the study as the command line asks; the results. A mistake raises :class:`agents.errors.UserError`."""
    return run_command(feasibility, argv, prog="python -m scripts.feasibility")


if __name__ == "__main__":
    run_cli(main)
