"""Ship a trained run as the package's model: ``atmotether ship`` in the repository.

    python -m scripts.ship runs/ppo_s0 [runs/ppo_s1 ...] [--last 10] [--check-steps 20]

The flags are :mod:`agents.cli.commands.ship`'s (``--help`` lists them); the choice, the check and the atomic
replacement are :mod:`agents.workbench.shipping`'s.
"""

from __future__ import annotations

from pathlib import Path

from agents.cli.commands import ship
from agents.cli.common import run_cli, run_command


def main(argv: list[str] | None = None) -> Path:
    """Ship as the command line asks; the folder shipped to. A mistake raises :class:`agents.errors.UserError`."""
    return run_command(ship, argv, prog="python -m scripts.ship")


if __name__ == "__main__":
    run_cli(main)
