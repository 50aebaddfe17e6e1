"""Compare the learned policies with the LQR: ``atmotether compare`` in the repository.

    python -m scripts.compare --out comparison [--agents ppo,sac] [--lqr-episodes 100]

The flags and the files are :mod:`agents.cli.commands.compare`'s (``--help`` lists them); the analysis (policy
Jacobians, the implied linear loops, the learning curves) is :mod:`agents.workbench.policy_analysis`.
"""

from __future__ import annotations

from typing import Any

from agents.cli.commands import compare
from agents.cli.common import run_cli, run_command


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Compare as the command line asks; the report. A mistake raises :class:`agents.errors.UserError`."""
    return run_command(compare, argv, prog="python -m scripts.compare")


if __name__ == "__main__":
    run_cli(main)
