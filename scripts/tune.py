"""Tune a config's hyperparameters with Optuna, a study shared by several workers: ``atmotether tune`` in the
repository.

    python -m scripts.tune --config configs/ppo_residual.yaml --trials 4 [--study NAME] [--storage URL|FILE]

The flags are :mod:`agents.cli.commands.tune`'s (``--help`` lists them); the study, its search spaces and its
objective :mod:`agents.workbench.tuning`; watching it, docs/tuning.md.
"""

from __future__ import annotations

from pathlib import Path

from agents.cli.commands import tune
from agents.cli.common import run_cli, run_command


def main(argv: list[str] | None = None) -> Path:
    """Run the trials the command line asks for; the best config's path. A mistake raises a UserError."""
    return run_command(tune, argv, prog="python -m scripts.tune")


if __name__ == "__main__":
    run_cli(main)
