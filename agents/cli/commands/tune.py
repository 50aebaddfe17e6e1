"""Tune a config's hyperparameters with Optuna: short trials, pruning, a study that several workers share.

    atmotether tune --config configs/ppo_residual.yaml --trials 4 [--study NAME] [--storage URL|FILE]

(or ``python -m scripts.tune ...`` in the repository). Each worker runs ``--trials`` trials of the study
(default: the config's stem), created on first use and joined by every later worker that runs the same
command: in a local journal file ``tune/<study>.log`` by default (several processes on one machine), or in a
database given by URL (``postgresql://USER@HOST/DB``: workers on many machines). ``--trials 0`` only writes the
best config of a study that exists.

A trial trains the config with sampled hyperparameters for ``--trial-timesteps`` steps (by default 300000 for PPO
and RecurrentPPO, 30000 for SAC and TQC), in whole rollouts: the nearest to ``--trial-timesteps``, at least one,
so a trial whose sampled ``n_steps * n_envs`` is larger trains one whole rollout (the log says which, and each
trial's line its steps; a ``--trial-timesteps`` below every rollout a trial can sample is refused). It is pruned
when its evaluations fall below the median of the completed trials' (from a third of its steps on), and scores
the mean return of its last evaluation: the config's own training distribution on the training run's
evaluation seeds, never the evaluation suites. At the end the study's best trial is written as a config
(``--best-config``, default ``tune/<study>_best.yaml``) that ``atmotether train`` reads. The search spaces, the
objective and the sampler's seeding are described in :mod:`agents.workbench.tuning`; watching a study:
``optuna-dashboard tune/<study>.log``. A mistake is one line on stderr and exit status 2, and creates nothing.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from agents.cli.common import check_at_least, check_file_path, check_seed
from agents.config import ALGORITHMS
from agents.errors import UserError

#: Defaults of the flags (the trial length's is per algorithm: ``agents.workbench.tuning.DEFAULT_TRIAL_TIMESTEPS``).
TRIALS = 10
EVALUATIONS = 5
EVAL_EPISODES = 8
STARTUP_TRIALS = 5


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``tune``."""
    parser.add_argument("--config", type=Path, help="a zoo-format config, e.g. configs/ppo_residual.yaml")
    parser.add_argument("--algo", choices=ALGORITHMS, help="the config's algorithm (default: the file's stem)")
    parser.add_argument(
        "--trials", type=int, default=TRIALS, help="trials this worker runs, >= 0 (0: only write the best config)"
    )
    parser.add_argument("--study", help="the study's name (default: the config's stem)")
    parser.add_argument(
        "--storage",
        help="a database URL (postgresql://USER@HOST/DB, mysql://..., sqlite:///FILE) or a journal file "
        "(default: tune/<study>.log)",
    )
    parser.add_argument(
        "--trial-timesteps",
        type=int,
        help="training steps per trial, in whole rollouts (default: 300000 for ppo, ppo_lstm; 30000 for sac, tqc)",
    )
    parser.add_argument("--evaluations", type=int, default=EVALUATIONS, help="evaluations per trial, >= 1")
    parser.add_argument("--eval-episodes", type=int, default=EVAL_EPISODES, help="episodes per evaluation, >= 1")
    parser.add_argument("--seed", type=int, default=0, help="training seed of every trial and the sampler's seed, >= 0")
    parser.add_argument(
        "--startup-trials",
        type=int,
        default=STARTUP_TRIALS,
        help="random trials before TPE, and completed trials before pruning, >= 0",
    )
    parser.add_argument(
        "--pruner",
        choices=("median", "none"),
        default="median",
        help="median: prune a trial whose evaluations fall below the median of the completed trials'; none: never",
    )
    parser.add_argument("--best-config", type=Path, help="where the best config goes (default: tune/<study>_best.yaml)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace, command: str = "") -> Path:
    """Run this worker's trials and write the best config; its path."""
    import optuna

    from agents.config import config_algorithm, load_config
    from agents.workbench.tuning import (
        DEFAULT_TRIAL_TIMESTEPS,
        STUDY_NAME,
        TuneSettings,
        check_trial_timesteps,
        run_study,
    )

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    logging.getLogger("agents.workbench.training").setLevel(logging.WARNING)  # a line per trial is this command's
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    if args.config is None:
        raise UserError("give --config CONFIG")
    check_at_least("--trials", args.trials, 0)
    check_at_least("--evaluations", args.evaluations, 1)
    check_at_least("--eval-episodes", args.eval_episodes, 1)
    check_at_least("--startup-trials", args.startup_trials, 0)
    check_seed("--seed", args.seed)
    study = args.study if args.study is not None else args.config.stem
    if not STUDY_NAME.fullmatch(study):
        raise UserError(f"--study {study!r} must be letters, digits, '.', '_' and '-', starting with a letter or digit")
    cfg = load_config(args.config, args.algo)
    algorithm = config_algorithm(args.config, args.algo)
    timesteps = DEFAULT_TRIAL_TIMESTEPS[algorithm] if args.trial_timesteps is None else args.trial_timesteps
    least = args.evaluations * cfg.n_envs
    if timesteps < least:
        raise UserError(
            f"--trial-timesteps {timesteps} must be at least {least}: --evaluations {args.evaluations} times the "
            f"config's n_envs = {cfg.n_envs}"
        )
    budget, more = check_trial_timesteps(cfg, timesteps)
    best = args.best_config or Path("tune") / f"{study}_best.yaml"
    check_file_path("--best-config", best)
    if args.storage is not None and "://" not in args.storage:  # a journal file (a URL is checked by opening it)
        check_file_path("--storage", Path(args.storage))
    settings = TuneSettings(
        trial_timesteps=timesteps,
        evaluations=args.evaluations,
        eval_episodes=args.eval_episodes,
        seed=args.seed,
        startup_trials=args.startup_trials,
        pruner=args.pruner,
    )
    if args.trials:
        logging.getLogger(__name__).log(logging.WARNING if more else logging.INFO, "%s", budget)
    run_study(args.config, algorithm, args.trials, study, settings, args.storage, best, command, not args.no_progress)
    return best
