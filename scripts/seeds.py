"""Evaluate many training seeds beside the LQR and summarise them across seeds: ``atmotether seeds`` in the
repository.

    python -m scripts.seeds runs/ppo_residual_s* runs/ppo_s* --out seeds [--suite nominal] [--episodes 100]

The flags and the files are :mod:`agents.cli.commands.seeds`'s (``--help`` lists them); the statistics are
:mod:`agents.workbench.seeds`'.
"""

from __future__ import annotations

from typing import Any

from agents.cli.commands import seeds
from agents.cli.common import run_cli, run_command


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Evaluate and summarise as the command line asks; the report. A mistake raises
    :class:`agents.errors.UserError`."""
    return run_command(seeds, argv, prog="python -m scripts.seeds")


if __name__ == "__main__":
    run_cli(main)
