"""Evaluate many training seeds of several configs beside the LQR and summarise them across seeds.

    atmotether seeds runs/ppo_residual_s* runs/ppo_s* --out seeds [--suite nominal] [--episodes 100]
        [--seed 0] [--workers 2] [--last 10] [--lqr-episodes 64] [--checkpoint final|best] [--overwrite]
        [--no-progress]

(or ``python -m scripts.seeds ...`` in the repository). Every run folder (a finished ``atmotether train`` run;
one without ``model.zip`` is refused) is evaluated on the suite's episodes together with the LQR agent, on the
same episodes (the paired runner of ``atmotether evaluate``; the suites' seeds are disjoint from training's).
The runs are grouped by their config's stem (``ppo_residual``). ``--checkpoint best`` evaluates each run's best
checkpoint (``RUN/best``) instead of its final model, and the tables say so. Writes into ``--out``:

* ``seeds.md``: per config, the interquartile mean (IQM) across seeds of the seeds' mean returns and of their
  paired return differences vs the LQR, each with a 95% percentile-bootstrap interval across seeds, and the
  seed ``atmotether ship`` would ship (chosen by the training-time evaluations only, never by this suite);
  per seed, its training steps, wall-clock and validation score and its suite mean return, success rate
  and paired difference vs the LQR. Markdown tables a README can include as they are.
* ``seeds.json``: the same numbers, with the command, the commit and the versions;
* ``seeds.png``: per config, every seed's learning curve against training wall-clock minutes, with the LQR's
  mean return on that config's training distribution (``--lqr-episodes`` episodes; 0: the suite's LQR mean
  instead) and a mark at 30 minutes (a seed counts as at the LQR's level once the mean of 3 consecutive
  training-time evaluations is);
* ``episodes.csv``: every episode of every agent.

The statistics are :mod:`agents.workbench.seeds`'. A mistake (a bad flag, an unfinished or incomplete run, a non-empty
``--out`` without ``--overwrite``) is one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from agents.cli.common import (
    add_output_arguments,
    add_workers_argument,
    check_at_least,
    check_folder_path,
    check_run_folder,
    check_seed,
    check_workers,
    prepare_output_folder,
)
from agents.errors import UserError
from agents.workbench.suites import SUITE_SPECS
from agents.workbench.validation import CHECKPOINTS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``seeds``."""
    parser.add_argument("runs", type=Path, nargs="+", help="finished run folders of atmotether train, any configs")
    add_output_arguments(parser, Path("seeds"), "the tables and the figure")
    parser.add_argument("--suite", choices=list(SUITE_SPECS), default="nominal", help="the evaluation suite")
    parser.add_argument("--episodes", type=int, help="episodes of the suite, >= 1 (default: the suite's own)")
    parser.add_argument("--seed", type=int, default=0, help="the suite's master seed, an integer >= 0")
    add_workers_argument(parser, 2, " for the episodes")
    parser.add_argument(
        "--last", type=int, default=10, help="training-time evaluations averaged to choose the seed to ship, >= 1"
    )
    parser.add_argument(
        "--lqr-episodes",
        type=int,
        default=64,
        help="episodes of the LQR on each config's training distribution, for the figure's line, >= 0 "
        "(0: the suite's LQR mean instead)",
    )
    parser.add_argument(
        "--checkpoint",
        choices=CHECKPOINTS,
        default="final",
        help="each run's final model or its best checkpoint (RUN/best)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace, command: str = "") -> dict[str, Any]:
    """Evaluate the runs, write the files into ``--out`` and print the tables; the report (``seeds.json``)."""
    from agents.workbench.seeds import read_seed_runs, seeds_report, write_seeds
    from tether_env.provenance import git_commit

    check_at_least("--episodes", args.episodes, 1)
    check_seed("--seed", args.seed)
    check_workers("--workers", args.workers)
    check_at_least("--last", args.last, 1)
    check_at_least("--lqr-episodes", args.lqr_episodes, 0)
    check_folder_path("--out", args.out)
    for path in args.runs:
        check_run_folder("runs", path)
    runs = read_seed_runs(args.runs, args.last, args.checkpoint)
    if args.out.resolve() in {run.path.resolve() for run in runs}:
        raise UserError(f"--out {args.out} is one of the run folders: choose another folder")
    prepare_output_folder(args.out, args.overwrite)
    commit = git_commit()  # the code the episodes run, not what the checkout holds when they end
    report = seeds_report(
        runs,
        suite=args.suite,
        n_episodes=args.episodes,
        seed=args.seed,
        workers=args.workers,
        last=args.last,
        lqr_episodes=args.lqr_episodes,
        progress=not args.no_progress,
    )
    saved = write_seeds(report, args.out, command, commit)
    print((args.out / "seeds.md").read_text())
    print(
        f"wrote {args.out}/seeds.md, seeds.json, seeds.png and episodes.csv in {report['elapsed_s']:.0f} s of episodes"
    )
    return saved
