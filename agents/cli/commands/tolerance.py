"""Tolerance curves: each agent's success against each plant error alone, every thrust law, paired episodes.

    atmotether tolerance --agents lqr --episodes 8 --out tolerance        (or: python -m scripts.tolerance ...)

For every agent, every grid point of each ``--parameters`` (the density scale 0.5-1.5, the bulge amplitude 0-0.6,
r_cp and I_p 0.7-1.3 of the model's; :mod:`agents.workbench.tolerance`) and every ``--thrust-laws``, runs
``--episodes`` whole-orbit episodes of the nominal distribution (the same for every agent and thrust law) and
reports the success rate, the mean return and the residual oscillation. With the density scale among the
parameters it also asks, for each density scale, whether a quasi-static trim exists at the equilibrium's
altitude over the orbit, for each thrust law; with ``--stress-episodes`` above 0 it runs the stress suite and
splits its results by the drawn perturbations, under each thrust law. Writes ``tolerance.csv``,
``tolerance.json``, ``tolerance.png``, ``tolerance.md`` (the tables), ``episodes.csv``, ``stress_split.csv``,
``stress_episodes.csv`` and ``run.json``. A non-empty ``--out`` is refused unless ``--overwrite`` is given.
"""

from __future__ import annotations

import argparse
import logging
import os
import time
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

log = logging.getLogger(__name__)

#: The grids of ``--parameters`` and its default (the names of agents.workbench.tolerance, kept here so that
#: ``--help`` does not import the workbench).
PARAMETERS = ("density_scale", "bulge_amplitude", "r_cp_scale", "I_p_scale", "bulge_amplitude_unmodelled")
DEFAULT_PARAMETERS = "density_scale,bulge_amplitude,r_cp_scale,I_p_scale"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``tolerance``."""
    add_agents_argument(parser)
    parser.add_argument("--episodes", type=int, default=8, help="episodes per grid point and thrust law, >= 1")
    add_output_arguments(parser, Path("tolerance"), "the curves and tables")
    parser.add_argument(
        "--parameters",
        default=DEFAULT_PARAMETERS,
        help=f"comma-separated plant errors, each swept alone, of: {', '.join(PARAMETERS)} (bulge_amplitude: the "
        "agents are told the amplitude; bulge_amplitude_unmodelled: they are built for the default 25%%)",
    )
    parser.add_argument(
        "--thrust-laws",
        default="bulge_tracking,held,station_keeping",
        help="comma-separated thrust laws of the orbiter: following the bulge (bulge_tracking), held (the paper's), "
        "following the tether's pull (station_keeping); the stress split runs under each",
    )
    parser.add_argument("--seed", type=int, default=0, help="master seed of the episodes, >= 0")
    parser.add_argument(
        "--stress-episodes",
        type=int,
        default=100,
        help="stress-suite episodes per agent to split by cause, >= 0 (0: no stress split)",
    )
    parser.add_argument(
        "--episode-duration-s",
        type=float,
        default=None,
        help="the episodes' length, s (default: the environment's, 1500 s of recovery plus one orbit; shorter "
        "episodes are for a quick look: the success rates are the whole orbit's only at the default)",
    )
    add_workers_argument(parser, os.cpu_count() or 1)


def run(args: argparse.Namespace, command: str = "") -> dict[str, Any]:
    """Run the curves (and the steady states and the stress split), write the files into ``--out`` and print the
    tables; the rows, steady states and stress split."""
    from agents.workbench import tolerance
    from agents.workbench.suites import suite_episodes
    from tether_env.provenance import git_commit

    agents = split_list("--agents", args.agents)
    parameters = split_list("--parameters", args.parameters)
    laws = split_list("--thrust-laws", args.thrust_laws)
    check_at_least("--episodes", args.episodes, 1)
    check_at_least("--stress-episodes", args.stress_episodes, 0)
    check_seed("--seed", args.seed)
    check_workers("--workers", args.workers)
    check_agent_folders("--agents", agents)
    try:  # fail fast, before any worker starts, on a bad name, keyword or agent
        plan = tolerance.plan_tolerance(
            agents, parameters, laws, args.episodes, args.seed, args.workers, args.episode_duration_s
        )
    except ValueError as err:
        raise UserError(f"{err}") from None
    prepare_output_folder(args.out, args.overwrite)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    start, commit = time.time(), git_commit()  # the code the episodes run, not the checkout's at the end
    log.info(
        "%d grid points x %d thrust laws x %d episodes x %d agents on %d workers",
        len(plan.cases) // len(plan.thrust_laws),
        len(plan.thrust_laws),
        plan.n_episodes,
        len(plan.agents),
        plan.workers,
    )
    result = tolerance.run_tolerance(plan)
    log.info("tolerance episodes in %.0f s", result.elapsed_s)
    steady: list[dict[str, Any]] = []
    density = next((g for g in plan.grids if g.name == "density_scale"), None)
    if density is not None:
        log.info("steady states at %d density scales", len(density.values))
        steady = tolerance.steady_states(density.values, plan.thrust_laws, workers=plan.workers)
    stress: list[dict[str, Any]] = []
    stress_rows: list[dict[str, Any]] = []
    if args.stress_episodes:
        specs = suite_episodes("stress", args.seed, args.stress_episodes)
        if plan.env_kwargs:
            specs = [tolerance.with_env_kwargs(spec, plan.env_kwargs) for spec in specs]
        episodes = tolerance.run_stress(plan.agents, specs, plan.thrust_laws, plan.workers)
        stress = tolerance.stress_split(specs, episodes)
        stress_rows = tolerance.stress_episode_rows(specs, episodes)
    tolerance.write_tolerance(
        result,
        args.out,
        command,
        steady,
        stress,
        args.stress_episodes or None,
        time.time() - start,
        stress_rows,
        commit,
    )
    print((args.out / "tolerance.md").read_text())
    log.info("wrote %s in %.0f s", args.out, time.time() - start)
    return {"rows": result.rows, "steady_states": steady, "stress_split": stress}
