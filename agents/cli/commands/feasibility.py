"""Is there a lambda history that holds the probe where the reference LQR loses it? (``docs/orbit.md``)

    atmotether feasibility --thrust-law held --out feasibility        (or: python -m scripts.feasibility ...)

Runs the orbit suite with the reference LQR under the chosen thrust law, picks up to ``--cases`` of the
episodes it loses (spread over their bulge phases), and for each searches a correction of the command over
the whole episode (:mod:`agents.workbench.feasibility`). Writes ``feasibility.json`` (per case: the episode, how the
reference ended, the optimised episode's largest error after the recovery, its smallest tension and lambda
range), ``feasibility.md``, ``feasibility.png`` and ``run.json``; docs/orbit.md gives the time it takes with
the defaults. A non-empty ``--out`` is refused unless ``--overwrite`` is given.
"""

from __future__ import annotations

import argparse
import json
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


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``feasibility``."""
    add_output_arguments(parser, Path("feasibility"), "the study")
    parser.add_argument(
        "--thrust-law",
        default="held",
        choices=["held", "bulge_tracking"],
        help="the orbiter's thrust: held (the paper's) or following the bulge",
    )
    parser.add_argument("--seed", type=int, default=0, help="master seed of the orbit suite, >= 0")
    parser.add_argument("--cases", type=int, default=4, help="lost episodes to optimise, >= 1")
    parser.add_argument("--knots", type=int, default=16, help="knots of the correction, >= 2")
    parser.add_argument("--max-evaluations", type=int, default=800, help="episodes per optimisation, >= 1")
    add_workers_argument(parser, 2)


def run(args: argparse.Namespace, command: str = "") -> dict[str, Any]:
    """Run the study, write the files into ``--out`` and print the table; the results."""
    from agents.workbench.feasibility import plot_study, study
    from tether_env.provenance import git_commit, run_provenance

    check_seed("--seed", args.seed)
    for flag, value, low in (("--cases", args.cases, 1), ("--knots", args.knots, 2)):
        check_at_least(flag, value, low)
    check_workers("--workers", args.workers)
    check_at_least("--max-evaluations", args.max_evaluations, 1)
    prepare_output_folder(args.out, args.overwrite)
    start, commit = time.time(), git_commit()  # the code the episodes run, not the checkout's at the end
    lost, cases, results = study(args.thrust_law, args.seed, args.cases, args.knots, args.max_evaluations, args.workers)
    rows = [
        {"seed": c.seed, **c.options, "initial_altitude_error_km": c.initial_altitude_error_km, **r.summary()}
        for c, r in zip(cases, results, strict=True)
    ]  # fmt: skip
    out = {"thrust_law": args.thrust_law, "orbit_suite_episodes_lost": lost, "cases": rows}
    (args.out / "feasibility.json").write_text(json.dumps(out, indent=1))
    lines = [
        f"# Feasibility, thrust {args.thrust_law}",
        "",
        f"`{command}`",
        "",
        f"The reference LQR lost {lost} of the orbit suite's 100 episodes.",
        "",
        "| apex phase (rad) | start (km) | reference | optimised: ends | max error after recovery (km) | "
        "min tension (N) | lambda range |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lo, hi = row["optimised_lambda_range"]
        lines.append(
            f"| {row['bulge_apex_longitude_rad']:.2f} | {row['initial_altitude_error_km']:+.1f} | "
            f"{row['reference_termination']} at {row['reference_end_s']:.0f} s | "
            f"{row['optimised_termination'] or 'runs to the end'} | "
            f"{row['optimised_max_error_after_recovery_km']:.2f} | {row['optimised_min_tension_N']:.0f} | "
            f"{lo:.2f} to {hi:.2f} |"
        )
    (args.out / "feasibility.md").write_text("\n".join(lines) + "\n")
    if cases:
        plot_study(cases, results, str(args.out / "feasibility.png"))
    run_info = {
        **run_provenance(command, commit),
        "args": {k: str(v) for k, v in vars(args).items() if not k.startswith("_")},
        "elapsed_s": time.time() - start,
    }
    (args.out / "run.json").write_text(json.dumps(run_info, indent=1))
    print("\n".join(lines))
    return out
