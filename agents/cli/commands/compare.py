"""Compare the learned policies with the LQR: learning curves, and gains on the linear model.

    atmotether compare --out comparison [--agents ppo,ppo_residual]   (or: python -m scripts.compare ...)

For each learned agent (the registry's trained ones, ``agents.controllers.registry.TRAINED``:
``agents/models/<name>``; or ``LABEL=MODEL_DIR``, a run folder; by default every one of them that is shipped):

* ``learning_curves.png``: mean evaluation return against timesteps and against wall-clock time, from the
  training run's ``learning_curve.csv``, with the LQR's mean return on the same (nominal) distribution as a
  line;
* the policy's Jacobian at the equilibrium, by central differences of its command (before the agents'
  slew limit, which no linear law has) through its observation normalisation; for a residual agent the
  command is the whole residual controller's (the LQR's command plus the scaled correction),
  written as an equivalent gain ``K`` (``delta_lambda = -K dx``, SI state of Eq. 13) beside the LQR agent's
  and the paper's continuous one, plus its sensitivity to the previous lambda (the observation's last
  entry) and its offset from trim at the equilibrium;
* the closed-loop eigenvalues that gain implies on the linear model sampled at the control period (the
  previous lambda is a state of that loop), as continuous-time equivalents ``log(z) / T``.

Writes ``comparison.json``, ``comparison.md`` and the figure (:mod:`agents.workbench.policy_analysis`). A non-empty
``--out`` is refused unless ``--overwrite`` is given.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from agents.cli.common import (
    add_output_arguments,
    check_agent_folders,
    check_at_least,
    check_folder_path,
    prepare_output_folder,
    split_list,
)
from agents.controllers.registry import TRAINED
from agents.errors import UserError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``compare``."""
    add_output_arguments(parser, Path("comparison"), "the comparison")
    parser.add_argument(
        "--agents",
        help=f"comma-separated: {', '.join(TRAINED)} or LABEL=MODEL_DIR "
        "(default: those of them that are shipped in agents/models)",
    )
    parser.add_argument("--lqr-episodes", type=int, default=100, help="episodes for the LQR's reference line, >= 1")


def run(args: argparse.Namespace, command: str = "") -> dict[str, Any]:
    """Compare, write the files into ``--out`` and print the table; the report (``comparison.json``)."""
    from agents.controllers.registry import shipped_agents
    from agents.workbench.policy_analysis import LEARNED, check_policies, compare_policies, write_comparison

    if args.agents is None:
        names = shipped_agents()
        if not names:
            raise UserError(
                f"--agents: no learned agent is shipped (none of {', '.join(LEARNED)} has agents/models/<name>/"
                "model.zip); ship one with `atmotether ship RUN_DIR` or name a run with --agents LABEL=RUN_DIR"
            )
    else:
        names = split_list("--agents", args.agents)
    check_at_least("--lqr-episodes", args.lqr_episodes, 1)
    check_folder_path("--out", args.out)
    check_agent_folders("--agents", names)
    try:
        check_policies(names)
    except ValueError as err:
        raise UserError(f"--agents {args.agents or ','.join(names)!r}: {err}") from None
    prepare_output_folder(args.out, args.overwrite)
    saved = write_comparison(compare_policies(names, args.lqr_episodes), args.out)
    print((args.out / "comparison.md").read_text())
    return saved
