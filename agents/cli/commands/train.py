"""Train a Stable-Baselines3 agent on AtmoTether-v0 from a zoo-format config.

    atmotether train --config configs/ppo.yaml [--algo ppo] [--seed N] [--timesteps N] [--out runs/]
    atmotether train --resume runs/ppo_s0 [--timesteps N]   # continue (and extend to N steps in all)

(or ``python -m scripts.train ...`` in the repository). The algorithm is ``--algo``, or the config file's stem
when that names one (``ppo.yaml``, ``sac.yaml``). A new run goes into ``OUT/<config stem>_s<seed>``; the folder's
contents are described in :mod:`agents.workbench.runs`, the training in :mod:`agents.workbench.training`.

Training stops only at whole rollouts (``n_steps * n_envs`` steps for PPO, ``train_freq * n_envs`` for SAC), at
the one nearest the budget: a budget (``--timesteps`` or the config's ``n_timesteps``) below one rollout is
refused, naming the rollout, and the log says how many steps it will train.

Ctrl-C or SIGTERM (``kill``, a scheduler's stop) saves a checkpoint, and ``--resume RUN_DIR`` continues from it
with the run's own config, seed, evaluation and checkpoint frequencies. A run stopped before its first
checkpoint (killed with SIGKILL, out of memory) is restarted by the same ``--resume RUN_DIR``: from step 0, with
its own config and seed, so that it learns what it would have. A mistake (a bad config or flag, a missing or
unreadable file, an existing run folder, one in use by another process) is one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from agents.cli.common import check_at_least, check_folder_path, check_seed
from agents.config import ALGORITHMS
from agents.errors import UserError
from agents.workbench.settings import TrainSettings

_FREQUENCIES = ("eval_freq", "eval_episodes", "checkpoint_freq")
#: Where new run folders go without ``--out``.
RUNS = Path("runs")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``train``."""
    parser.add_argument("--config", type=Path, help="a zoo-format config, e.g. configs/ppo.yaml")
    parser.add_argument("--algo", choices=ALGORITHMS, help="the config's algorithm (default: the file's stem)")
    parser.add_argument("--seed", type=int, help="training seed, an integer >= 0 (default: 0)")
    parser.add_argument(
        "--timesteps",
        type=int,
        help="the budget in steps, at least one rollout: overrides n_timesteps, or extends --resume to it "
        "(default: the config's n_timesteps)",
    )
    parser.add_argument("--out", type=Path, help=f"where new run folders go (default: {RUNS})")
    parser.add_argument(
        "--resume",
        type=Path,
        help="a run folder to continue from its newest checkpoint, or to restart if it has none",
    )
    defaults = TrainSettings()
    parser.add_argument("--eval-freq", type=int, help=f"steps between evaluations (default: {defaults.eval_freq})")
    parser.add_argument(
        "--eval-episodes", type=int, help=f"episodes per evaluation (default: {defaults.eval_episodes})"
    )
    parser.add_argument(
        "--checkpoint-freq", type=int, help=f"steps between checkpoints (default: {defaults.checkpoint_freq})"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace, command: str = "") -> Path:
    """Train or resume a run; its folder."""
    from agents.config import load_config
    from agents.workbench.training import resume_run, start_run

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    given = {name: getattr(args, name) for name in _FREQUENCIES if getattr(args, name) is not None}
    for name, value in given.items():
        check_at_least(f"--{name.replace('_', '-')}", value, 1)
    check_at_least("--timesteps", args.timesteps, 1)
    if args.resume is not None:
        own = [f"--{name}" for name in ("config", "algo", "seed", "out") if getattr(args, name) is not None]
        if own:
            raise UserError(f"--resume continues a run with its own config, seed and folder: leave out {' '.join(own)}")
        with _advice(args.resume):
            resume_run(args.resume, args.timesteps, command, progress=not args.no_progress, **given)
        return args.resume
    if args.config is None:
        raise UserError("give --config CONFIG (or --resume RUN_DIR)")
    seed = 0 if args.seed is None else args.seed
    check_seed("--seed", seed)
    out = args.out or RUNS
    check_folder_path("--out", out)
    cfg = load_config(args.config, args.algo)
    if args.timesteps is not None:
        cfg = cfg.with_timesteps(args.timesteps)
    cfg.check_budget(
        f"--timesteps {args.timesteps}"
        if args.timesteps is not None
        else f"n_timesteps = {cfg.n_timesteps} in {args.config}"
    )
    run_dir = out / f"{args.config.stem}_s{seed}"  # ppo_residual_s0 beside ppo_s0
    with _advice(run_dir):
        start_run(cfg, run_dir, seed, TrainSettings(**given), command, str(args.config), progress=not args.no_progress)
    return run_dir


@contextmanager
def _advice(run_dir: Path) -> Iterator[None]:
    """After Ctrl-C or SIGTERM (a checkpoint has been saved, if there were steps to save), say how to continue."""
    try:
        yield
    except KeyboardInterrupt:
        if run_dir.is_dir():
            logging.getLogger(__name__).warning("continue with: atmotether train --resume %s", run_dir)
        raise
