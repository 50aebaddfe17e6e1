"""Ship a trained run as the package's model: ``atmotether ship runs/ppo_s0 [runs/ppo_s1 ...] [--as NAME]``.

Copies the run's final ``model.zip``, its ``normalization.npz``, ``config.yaml``, ``run.json`` and
``learning_curve.csv`` into ``agents/models/NAME/``, where ``atmotether evaluate --agents NAME`` finds them.
``NAME`` is one of the learned agents (``ppo``, ``sac``, ``tqc``, ``ppo_residual``, ``sac_residual``), by
default the runs' config stem (``configs/ppo_residual.yaml`` ships as ``ppo_residual``); it must fit the runs
(a ``*_residual`` name holds a residual policy of its algorithm, any other a plain policy of it). By default the
final model is shipped, not the best evaluation checkpoint.

Given several runs of one config (seeds; runs of several configs are refused, naming each), it ships the one
whose last ``--last`` evaluations during training score highest on average against the LQR on the same
episodes (each seed draws its own; a run evaluated without the LQR scores its mean return): those episodes come
from the training distribution on seeds of their own, never from the evaluation suites, so choosing by them
does not tune on the numbers that get reported.

``--checkpoint best`` or ``both`` makes each run's best checkpoint (``RUN/best``) a candidate, alone or beside
its final model; it needs ``--validation-episodes N``. With N given, the training-time scores no longer choose:
every candidate and the LQR play the same N held-out episodes of the runs' training distribution (seeds of
their own, neither the runs' evaluation episodes nor the suites'), the table is printed, the candidate with the
largest mean paired difference is shipped, and the shipped folder's ``shipping.json`` keeps the table
(:mod:`agents.workbench.validation`). A best checkpoint was picked by its run's training-time evaluations, so
they cannot also choose between it and the final model.

Before anything in ``agents/models`` is replaced, the chosen run is copied to a staging folder beside it, its
``manifest.json`` written there (what the folder is: the algorithm, the config's hash, each file's SHA-256), and
it is loaded from there as the agent it will be and run on AtmoTether-v0 for ``--check-steps`` steps. A model
already shipped as ``NAME`` is replaced only with ``--force``, and then the two are first evaluated on the same
``--compare-episodes`` episodes of the nominal suite and their mean returns and paired difference (new minus
shipped, with its 95% interval) printed. Only then does the staging folder take the old one's place. A run
folder that is incomplete, not what its manifest says, or whose model does not load or act is an error (one
line, exit status 2), and ``agents/models`` is left as it was (:mod:`agents.workbench.shipping`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from agents.cli.common import check_at_least
from agents.workbench.validation import CHOICES


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``ship``."""
    parser.add_argument("runs", type=Path, nargs="+", help="run folders of atmotether train, one config")
    parser.add_argument("--last", type=int, default=10, help="evaluations averaged to choose among several runs")
    parser.add_argument("--check-steps", type=int, default=20, help="steps the chosen model runs before shipping")
    parser.add_argument(
        "--force", action="store_true", help="replace a model already shipped as NAME (after comparing the two)"
    )
    parser.add_argument(
        "--compare-episodes",
        type=int,
        default=8,
        help="paired episodes of the nominal suite on which a replacement is compared with the model it replaces",
    )
    parser.add_argument(
        "--checkpoint",
        choices=CHOICES,
        default="final",
        help="each run's final model, its best checkpoint, or both as candidates (best and both need "
        "--validation-episodes)",
    )
    parser.add_argument(
        "--validation-episodes",
        type=int,
        default=0,
        help="choose on this many held-out episodes of the training distribution, paired with the LQR; 0: by "
        "the runs' training-time evaluations, final models only",
    )
    parser.add_argument("--workers", type=int, default=1, help="processes for the validation episodes")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--as",
        dest="name",
        metavar="NAME",
        help="the agent to ship as: ppo, sac, tqc, ppo_residual or sac_residual (default: the runs' config stem)",
    )


def run(args: argparse.Namespace, command: str = "") -> Path:
    """Choose among the runs, check the chosen one and ship it; the folder shipped to."""
    from agents.errors import UserError
    from agents.workbench.shipping import SHIPPABLE, choose_model, ship, ship_name, shipped_folder

    check_at_least("--last", args.last, 1)
    check_at_least("--check-steps", args.check_steps, 1)
    check_at_least("--compare-episodes", args.compare_episodes, 2)
    if args.name is not None and args.name not in SHIPPABLE:
        raise UserError(
            f"--as {args.name!r} is not an agent a model can be shipped as: choose one of {', '.join(SHIPPABLE)}"
        )
    check_at_least("--workers", args.workers, 1)
    if args.validation_episodes:
        check_at_least("--validation-episodes", args.validation_episodes, 2)
    name = ship_name(args.runs, args.name)
    chosen, scores, validation = choose_model(
        args.runs, args.checkpoint, args.validation_episodes, args.workers, args.last, not args.no_progress
    )
    for folder, score in scores.items():
        print(f"{folder}: score of the last {args.last} evaluations (return minus the LQR's, if recorded) {score:.1f}")
    if validation is not None:
        print("\n".join(validation.lines()))
    target = shipped_folder(name)
    choice = validation.record() if validation is not None else None
    comparison = ship(
        chosen.run, target, args.check_steps, args.force, args.compare_episodes, chosen.checkpoint, choice
    )
    if comparison is not None:
        print("\n".join(comparison.lines()))
    print(f"{'replaced' if comparison is not None else 'shipped'} {target} with {chosen.folder}")
    return target
