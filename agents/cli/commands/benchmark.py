"""Speed of the simulation, against Gymnasium's CartPole-v1 measured in the same run.

    atmotether benchmark [--json PATH] [--quick]        (or: python -m scripts.benchmark ...)

Prints a table and writes, with ``--json``, the keys ``cartpole_steps_per_s``, ``single_env_steps_per_s``,
``single_env_ratio_to_cartpole``, ``vector_env_steps_per_s`` (``{N: value}`` for N = 1, 16, 256, 1024),
``rk4_substeps_per_s`` (the batched core at N = 1024), ``ppo_fps`` and ``ppo_fps_cartpole`` (the same PPO
settings on both), ``ppo_fps_by_torch_threads``, ``control_period_s`` and ``substeps``, plus the machine;
with ``--nmpc``, ``nmpc``: the NMPC's solve time per control step (median, p99, max, ms) and its whole-orbit
episode's wall time against the LQR's on the same episode (:func:`agents.controllers.nmpc.time_episode`);
with ``--sbx``, ``off_policy_steps_per_s``: SB3's SAC and SBX's SAC, CrossQ and TQC on the same task
(:func:`tether_env.benchmark.off_policy_rates`; the sbx-rl package, not a dependency).
Each rate is the best of a few repeats, so that a busy moment of the machine does not set it
(:mod:`tether_env.benchmark`). An existing ``--json`` file is refused unless ``--overwrite`` is given.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
from typing import Any

from agents.cli.common import check_file_path
from agents.errors import UserError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``benchmark``."""
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    parser.add_argument("--quick", action="store_true", help="fewer steps and repeats (for tests)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --json file")
    parser.add_argument(
        "--nmpc",
        action="store_true",
        help="also time the nmpc agent on a whole-orbit episode against the LQR on the same episode (about two "
        "minutes; with --quick, 100 s of it); needs the nmpc extra",
    )
    parser.add_argument(
        "--sbx",
        action="store_true",
        help="also time SB3's SAC against SBX's SAC, CrossQ and TQC (JAX) on the same task (a few minutes); needs "
        "the sbx-rl package, which is not a dependency (docs/training.md)",
    )


def run(args: argparse.Namespace, command: str = "") -> dict[str, Any]:
    """Measure, print the table and write ``--json``; the results."""
    from tether_env.benchmark import benchmark_table, run_benchmark

    path: Path | None = args.json
    if path is not None:  # checked before the minutes of measuring, not after
        check_file_path("--json", path)
        if path.exists() and not args.overwrite:
            raise UserError(f"--json {path} exists: give --overwrite to replace it")
    if args.sbx:
        try:
            import sbx  # noqa: F401
        except ImportError:
            raise UserError(
                "--sbx needs the sbx-rl package (pip install sbx-rl==0.28.0); it is not a dependency of this project "
                "(docs/training.md, 'SBX')"
            ) from None
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    results = run_benchmark(args.quick)
    if args.nmpc:
        from agents.controllers.nmpc import time_episode

        logging.getLogger(__name__).info("timing the NMPC on one episode ...")
        results["nmpc"] = time_episode(100.0 if args.quick else None)
    if args.sbx:
        from tether_env.benchmark import off_policy_rates

        logging.getLogger(__name__).info("timing SB3's SAC against SBX's off-policy algorithms ...")
        results["off_policy_steps_per_s"] = off_policy_rates(800 if args.quick else 8000, 1 if args.quick else 2)
    print("\n" + benchmark_table(results))
    if path is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(results, indent=1))
        except OSError as err:
            raise UserError(f"--json {path} cannot be written: {err.strerror or err}") from None
        print(f"\nwritten to {path}")
    return results
