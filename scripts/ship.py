"""Ship a trained run as the package's model: ``python -m scripts.ship runs/ppo_s0 [runs/ppo_s1 ...]``.

Copies the run's final ``model.zip``, its ``normalization.npz``, ``config.yaml``, ``run.json`` and
``learning_curve.csv`` into ``agents/models/<algorithm>/``, where ``scripts.evaluate --agents ppo,sac`` finds
them. The final model is shipped, not the best evaluation checkpoint.

Given several runs of one algorithm (seeds), it ships the one whose last ``--last`` evaluations during
training score highest on average: those episodes come from the training distribution on seeds of their own,
never from the evaluation suites, so choosing by them does not tune on the numbers that get reported.

Before anything in ``agents/models`` is replaced, the chosen run is copied to a staging folder beside it,
loaded from there and run on AtmoTether-v0 for ``--check-steps`` steps; only if that works does the staging
folder take the old one's place. A run folder that is incomplete or whose model does not load or act is
an error (one line, exit status 2), and ``agents/models`` is left as it was.
"""

from __future__ import annotations

import argparse
import os
import shutil
from pathlib import Path

import gymnasium as gym
import numpy as np

import agents
import tether_env  # registers AtmoTether-v0
from agents.cli import ArgumentParser, UserError, run_cli
from agents.runs import copy_model_folder, learning_curve_returns, read_model_folder
from agents.sb3 import SB3Agent


def validation_score(run: Path, last: int) -> float:
    """Mean evaluation return of the last ``last`` rows of a run's ``learning_curve.csv``."""
    returns = learning_curve_returns(run)
    if not returns:
        raise UserError(f"{run}/learning_curve.csv has no evaluations")
    return float(np.mean(returns[-last:]))


def check_model(folder: Path, algorithm: str, steps: int) -> None:
    """Load the model folder and run it ``steps`` steps on AtmoTether-v0; a failure is a UserError."""
    try:
        agent = SB3Agent(folder, algorithm)
        env = gym.make(tether_env.ENV_ID)
        obs, _ = env.reset(seed=0)
        for _ in range(steps):
            action, _ = agent.predict(obs)
            if not env.action_space.contains(action):
                raise ValueError(f"action {action!r} is outside the action space {env.action_space}")
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                obs, _ = env.reset()
    except Exception as err:  # whatever a broken model raises: it must not be shipped
        reason = err if isinstance(err, UserError) else f"{type(err).__name__}: {err}"
        raise UserError(f"the model does not load or act: {reason}") from None


def ship(run: Path, target: Path, steps: int) -> None:
    """Copy the model folder ``run`` to ``target`` through a checked staging folder."""
    folder = read_model_folder(run)
    staging = target.with_name(f".{target.name}.staging")
    previous = target.with_name(f".{target.name}.previous")
    for stale in (staging, previous):
        shutil.rmtree(stale, ignore_errors=True)
    try:
        copy_model_folder(folder, staging)
        try:
            check_model(staging, folder.algorithm, steps)
        except UserError as err:
            raise UserError(f"{run}: {err}; nothing shipped") from None
        if target.exists():
            os.replace(target, previous)
        try:
            os.replace(staging, target)
        except BaseException:
            if previous.exists():
                os.replace(previous, target)
            raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        shutil.rmtree(previous, ignore_errors=True)


def main(argv: list[str] | None = None) -> Path:
    """Choose among the runs, check the chosen one and ship it; returns the folder shipped to."""
    parser = ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", type=Path, nargs="+", help="run directories of scripts.train, one algorithm")
    parser.add_argument("--last", type=int, default=10, help="evaluations averaged to choose among several runs")
    parser.add_argument("--check-steps", type=int, default=20, help="steps the chosen model runs before shipping")
    args = parser.parse_args(argv)
    for name in ("last", "check_steps"):
        if getattr(args, name) < 1:
            raise UserError(f"--{name.replace('_', '-')} {getattr(args, name)} must be at least 1")
    folders = [read_model_folder(run) for run in args.runs]  # each complete, or an error naming the file
    algorithms = {folder.algorithm for folder in folders}
    if len(algorithms) != 1:
        raise UserError(f"the runs mix algorithms {sorted(algorithms)}: ship one algorithm at a time")
    scores = {run: validation_score(run, args.last) for run in args.runs}
    for run, score in scores.items():
        print(f"{run}: mean of the last {args.last} evaluations {score:.1f}")
    chosen = max(scores, key=scores.__getitem__)
    target = agents.MODELS_DIR / algorithms.pop()
    ship(chosen, target, args.check_steps)
    print(f"shipped {chosen} to {target}")
    return target


def cli() -> None:
    """The command line: mistakes are one line on stderr and exit status 2 (:func:`agents.cli.run_cli`)."""
    run_cli(main)


if __name__ == "__main__":
    cli()
