"""Train a Stable-Baselines3 agent on AtmoTether-v0 from a zoo-format config: ``atmotether train`` in the
repository.

    python -m scripts.train --config configs/ppo.yaml [--algo ppo] [--seed N] [--timesteps N] [--out runs/]
    python -m scripts.train --resume runs/ppo_s0 [--timesteps N]

The flags are :mod:`agents.cli.commands.train`'s (``--help`` lists them); the training is
:mod:`agents.workbench.training`,
the run folder :mod:`agents.workbench.runs`.
"""

from __future__ import annotations

from pathlib import Path

from agents.cli.commands import train
from agents.cli.common import run_cli, run_command


def main(argv: list[str] | None = None) -> Path:
    """Train or resume as the command line asks; the run folder. A mistake raises :class:`agents.errors.UserError`."""
    return run_command(train, argv, prog="python -m scripts.train")


if __name__ == "__main__":
    run_cli(main)
