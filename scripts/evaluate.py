"""Evaluate agents on AtmoTether-v0, paired on the same episodes: ``atmotether evaluate`` in the repository.

    python -m scripts.evaluate --agents lqr --suite paper --out eval

The flags and the files are :mod:`agents.cli.commands.evaluate`'s (``--help`` lists them); the runner is
:mod:`agents.workbench.runner`, the files :mod:`agents.workbench.report`.
"""

from __future__ import annotations

from typing import Any

from agents.cli.commands import evaluate
from agents.cli.common import run_cli, run_command


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Evaluate as the command line asks; the results. A mistake raises :class:`agents.errors.UserError`."""
    return run_command(evaluate, argv, prog="python -m scripts.evaluate")


if __name__ == "__main__":
    run_cli(main)
