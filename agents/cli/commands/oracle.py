"""The best lambda history per episode, known in advance: the trajectory-optimisation oracle (``docs/orbit.md``).

    atmotether oracle --suite orbit_held --lost --out oracle        (or: python -m scripts.oracle ...)

Runs the reference LQR on the suite's episodes (``--stride`` keeps every N-th, as ``evaluate`` does), keeps
those it loses if ``--lost`` is given, and solves the oracle of each, then replays the plan on the environment:
``--method shooting`` (:mod:`agents.workbench.oracle`: direct multiple shooting over the whole episode with
IPOPT) or ``--method search`` (:mod:`agents.workbench.plan_search`: CMA-ES over a correction of the LQR's
command, the populations of the episodes run as rows of shared batches). Writes
``progress.jsonl`` (one line per episode as it is solved), ``oracle.json`` (per episode: the LQR's and the
oracle's outcome and the solve), ``episodes.csv`` (the LQR's
and the oracle's episodes, the columns of ``evaluate``'s), ``results.json`` and ``results.md`` (both agents on
the solved episodes, the oracle paired with the LQR), ``oracle.png`` (dh, lambda and tension of the episodes
the LQR loses, both agents) and ``run.json``. A non-empty ``--out`` is refused unless ``--overwrite`` is given.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path
from typing import Any

from agents.cli.common import (
    add_output_arguments,
    add_workers_argument,
    check_at_least,
    check_seed,
    check_workers,
    prepare_output_folder,
)
from agents.errors import UserError
from agents.workbench.suites import SUITE_SPECS

log = logging.getLogger(__name__)

SEARCH_FLAGS = "--knots / --early-knots / --population / --generations / --patience / --restarts / --sigma"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``oracle``."""
    add_output_arguments(parser, Path("oracle"), "the study")
    parser.add_argument(
        "--suite",
        default="orbit_held",
        choices=[name for name in SUITE_SPECS if name != "stress"] + ["stress"],
        help="the suite whose episodes are solved (default: orbit_held)",
    )
    parser.add_argument("--seed", type=int, default=0, help="master seed of the suite's episodes, >= 0")
    parser.add_argument(
        "--episodes", type=int, default=None, help="episodes of a random suite, >= 1 (default: the suite's own, 100)"
    )
    parser.add_argument("--stride", type=int, default=1, help="solve every N-th episode (as evaluate's), >= 1")
    parser.add_argument("--lost", action="store_true", help="solve only the episodes the reference LQR loses")
    parser.add_argument(
        "--indices", default=None, help="solve only these episodes of the suite, comma-separated indices (e.g. 2,98)"
    )
    parser.add_argument(
        "--method",
        choices=("shooting", "search"),
        default="shooting",
        help="shooting: direct multiple shooting with IPOPT (needs casadi); search: CMA-ES over a correction of "
        "the LQR's command, populations batched (needs cma) (default: shooting)",
    )
    parser.add_argument(
        "--knot-steps", type=int, default=4, help="shooting: control steps between lambda knots, in [1, 100]"
    )
    parser.add_argument("--max-iterations", type=int, default=400, help="shooting: IPOPT's iteration limit, >= 1")
    parser.add_argument("--knots", type=int, default=16, help="search: the correction's knots, in [2, 200]")
    parser.add_argument("--population", type=int, default=16, help="search: candidates per generation, >= 2")
    parser.add_argument("--generations", type=int, default=40, help="search: most generations per episode, >= 1")
    parser.add_argument(
        "--patience", type=int, default=10, help="search: stop an episode after this many generations without gain"
    )
    parser.add_argument(
        "--early-knots", type=int, default=0, help="search: more knots, geometric over the recovery window, in [0, 100]"
    )
    parser.add_argument("--sigma", type=float, default=0.1, help="search: CMA-ES's initial step size, in (0, 0.5]")
    parser.add_argument(
        "--restarts",
        type=int,
        default=0,
        help="search: restarts of an episode that stalls unheld, twice the population each (IPOP), in [0, 10]",
    )
    add_workers_argument(parser, 2)


def run(args: argparse.Namespace, command: str = "") -> dict[str, Any]:
    """Run the study, write the files into ``--out`` and print the table; the results."""
    from agents.workbench.oracle import OracleSettings, plot_oracle, study, write_study
    from agents.workbench.plan_search import SearchSettings
    from tether_env.provenance import git_commit

    check_seed("--seed", args.seed)
    check_at_least("--episodes", args.episodes, 1)
    check_at_least("--stride", args.stride, 1)
    check_workers("--workers", args.workers)
    settings: OracleSettings | SearchSettings
    try:
        if args.method == "search":
            settings = SearchSettings(
                n_knots=args.knots,
                early_knots=args.early_knots,
                population=args.population,
                generations=args.generations,
                patience=args.patience,
                restarts=args.restarts,
                sigma=args.sigma,
            )
        else:
            settings = OracleSettings(knot_steps=args.knot_steps, max_iterations=args.max_iterations)
    except ValueError as err:
        flags = SEARCH_FLAGS if args.method == "search" else "--knot-steps / --max-iterations"
        raise UserError(f"{flags}: {err}") from None
    indices = _indices(args.indices)
    if indices is not None:
        from agents.workbench.oracle import select_indices
        from agents.workbench.suites import suite_episodes

        try:
            select_indices(suite_episodes(args.suite, args.seed, args.episodes, stride=args.stride), indices)
        except ValueError as err:
            raise UserError(f"--indices: {err}") from None
    prepare_output_folder(args.out, args.overwrite)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    start, commit = time.time(), git_commit()
    progress = args.out / "progress.jsonl"

    def record(solved: Any) -> None:  # one line per solved episode, as it comes: a cut-off run keeps them
        row = {"episode": solved.spec.index, "scenario": solved.spec.scenario, **solved.episode.row(),
               **solved.summary()}  # fmt: skip
        with open(progress, "a") as fh:
            fh.write(json.dumps(row, default=float) + "\n")

    result = study(
        args.suite, args.seed, args.episodes, args.stride, args.lost, settings, args.workers, record, indices
    )
    markdown = write_study(result, args.out, command, time.time() - start, commit)
    if result.lost:
        plot_oracle(result, str(args.out / "oracle.png"))
    print(markdown)
    return json.loads((args.out / "results.json").read_text())


def _indices(text: str | None) -> list[int] | None:
    """``--indices``: a comma-separated list of episode indices, each an integer >= 0."""
    if text is None:
        return None
    try:
        values = [int(part) for part in text.split(",")]
    except ValueError:
        raise UserError(f"--indices {text!r} must be comma-separated integers, e.g. 2,98") from None
    if not values or min(values) < 0:
        raise UserError(f"--indices {text!r} must be integers >= 0")
    return values
