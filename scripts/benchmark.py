"""Speed of the simulation against Gymnasium's CartPole-v1: ``atmotether benchmark`` in the repository.

    python -m scripts.benchmark [--json PATH] [--quick] [--overwrite]

The flags are :mod:`agents.cli.commands.benchmark`'s (``--help`` lists them); the measurements and the keys of the
results are :mod:`tether_env.benchmark`'s.
"""

from __future__ import annotations

from typing import Any

from agents.cli.commands import benchmark
from agents.cli.common import run_cli, run_command


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Measure as the command line asks; the results. A mistake raises :class:`agents.errors.UserError`."""
    return run_command(benchmark, argv, prog="python -m scripts.benchmark")


if __name__ == "__main__":
    run_cli(main)
