"""The trajectory-optimisation oracle per episode: ``atmotether oracle`` in the repository.

    python -m scripts.oracle --suite orbit_held --lost --out oracle

The flags and the files are :mod:`agents.cli.commands.oracle`'s (``--help`` lists them); the study is
:mod:`agents.workbench.oracle`.
"""

from __future__ import annotations

from typing import Any

from agents.cli.commands import oracle
from agents.cli.common import run_cli, run_command


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the study as the command line asks; the results. A mistake raises :class:`agents.errors.UserError`."""
    return run_command(oracle, argv, prog="python -m scripts.oracle")


if __name__ == "__main__":
    run_cli(main)
