"""Tolerance curves of agents against each plant error alone: ``atmotether tolerance`` in the repository.

    python -m scripts.tolerance --agents lqr --episodes 8 --out tolerance

The flags and the files are :mod:`agents.cli.commands.tolerance`'s (``--help`` lists them); the evaluation is
:mod:`agents.workbench.tolerance`.
"""

from __future__ import annotations

from typing import Any

from agents.cli.commands import tolerance
from agents.cli.common import run_cli, run_command


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the curves as the command line asks; the results. A mistake raises :class:`agents.errors.UserError`."""
    return run_command(tolerance, argv, prog="python -m scripts.tolerance")


if __name__ == "__main__":
    run_cli(main)
