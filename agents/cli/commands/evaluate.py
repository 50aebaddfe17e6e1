"""Evaluate agents on AtmoTether-v0, paired on the same episodes.

    atmotether evaluate --agents lqr --suite paper --out eval        (or: python -m scripts.evaluate ...)

``--suite`` is one of the suites of :data:`agents.workbench.suites.SUITE_SPECS` (``atmotether evaluate --help``
lists them: ``paper``, the paper's Fig. 10 and 11 scenarios; ``nominal``, 100 episodes of the default
distribution; ``stress``, the plant off the design model; ``orbit`` and ``orbit_held``, 100 episodes with the
bulge apex stratified over the orbit, the thrust tracking the bulge or held) or ``all``.
Writes ``results.json`` (``{suite: {agent: {metric: value}}}``), ``episodes.csv`` (one row per episode),
``results.md`` (the table), ``run.json`` (command, seed, code version, package versions), and for the paper
suite ``paper-fig10.png``, ``paper-fig11.png`` (time histories, agents overlaid) and a rendered frame per
agent. Deterministic for a given ``--seed``; episodes are spread over ``--workers`` processes. A non-empty
``--out`` is refused unless ``--overwrite`` is given.
"""

from __future__ import annotations

import argparse
import logging
import os
from pathlib import Path
from typing import Any

from agents.cli.common import (
    add_agents_argument,
    add_output_arguments,
    add_workers_argument,
    check_agent_folders,
    check_at_least,
    check_seed,
    check_workers,
    prepare_output_folder,
    split_list,
)
from agents.errors import UserError
from agents.workbench.suites import ALL, SUITE_SPECS

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``evaluate``."""
    add_agents_argument(parser)
    parser.add_argument(
        "--suite",
        default="paper",
        choices=[*SUITE_SPECS, ALL],
        help=(
            "; ".join(f"{name}: {spec.description}" for name, spec in SUITE_SPECS.items()) + f"; {ALL}: every suite"
        ).replace("%", "%%"),
    )
    add_output_arguments(parser, Path("eval"), "the results")
    parser.add_argument("--seed", type=int, default=0, help="master seed of the suites' episodes, >= 0")
    parser.add_argument(
        "--episodes", type=int, default=None, help="episodes per random suite, >= 1 (default: the suite's own, 100)"
    )
    parser.add_argument(
        "--stride",
        type=int,
        default=1,
        help="run every N-th episode of each random suite (indices 0, N, 2N, ...; paired with the whole suite's; "
        "stratified over the bulge phase in the orbit suites), >= 1 (default: 1, all)",
    )
    add_workers_argument(parser, os.cpu_count() or 1)
    parser.add_argument(
        "--tether-length-km", type=float, default=None, help="tether length of the random suites (default: 300)"
    )
    parser.add_argument(
        "--thrust-law",
        default=None,
        choices=["held", "bulge_tracking"],
        help="the orbiter's thrust in the random suites (default: the environment's, bulge_tracking)",
    )
    parser.add_argument(
        "--plant",
        default="rigid",
        choices=["rigid", "flexible", "both"],
        help="the simulated tether in every episode: the paper's rigid rod, the flexible bead tether "
        "(docs/flexible.md) on which the agents designed on the rod are tested, or both: each suite also as "
        "SUITE@flexible, every agent's episodes there paired with its own on the rod (default: rigid)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (for logs)")


def run(args: argparse.Namespace, command: str = "") -> dict[str, Any]:
    """Evaluate, write the files into ``--out`` and print the table; the results (``results.json``)."""
    from agents.workbench.report import write_evaluation
    from agents.workbench.runner import plan_evaluation, run_evaluation
    from agents.workbench.suites import expand_suites
    from tether_env.provenance import git_commit

    agents = split_list("--agents", args.agents)
    check_seed("--seed", args.seed)
    check_workers("--workers", args.workers)
    check_at_least("--episodes", args.episodes, 1)
    check_at_least("--stride", args.stride, 1)
    check_agent_folders("--agents", agents)
    try:  # fail fast, before any worker starts, on a bad environment keyword or an agent that cannot be built
        plan = plan_evaluation(
            agents,
            expand_suites(args.suite),
            args.seed,
            args.episodes,
            args.tether_length_km,
            args.workers,
            args.thrust_law,
            stride=args.stride,
            plant=args.plant,
        )
    except ValueError as err:
        raise UserError(f"{err}") from None
    prepare_output_folder(args.out, args.overwrite)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    log.info("%d episodes x %d agents on %d workers", len(plan.specs), len(plan.agents), plan.workers)
    commit = git_commit()  # the code the episodes run, not what the checkout holds when they end
    evaluation = run_evaluation(plan, progress=not args.no_progress)
    write_evaluation(evaluation, args.out, command, commit)
    print((args.out / "results.md").read_text())
    log.info("wrote %s in %.0f s", args.out, evaluation.elapsed_s)
    return evaluation.results
