"""Shipping a trained run as the package's model: choose among seeds, check, and replace atomically.

:func:`choose_run` picks, among runs of one algorithm, the one whose last evaluations during training score
highest (:func:`validation_score`: those episodes come from the training distribution on seeds of their own,
never from the evaluation suites, so choosing by them does not tune on the numbers that get reported), and
:func:`ship` copies its model folder (:mod:`agents.runs`) to ``agents/models/<algorithm>``: first to a
staging folder beside it, which is loaded and run on AtmoTether-v0 (:func:`check_model`); only if that works
does the staging folder take the old one's place. The final model is shipped, not the best checkpoint.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Sequence
from pathlib import Path

import gymnasium as gym
import numpy as np

import agents
from agents.cli import UserError
from agents.runs import copy_model_folder, learning_curve_returns, read_model_folder
from tether_env import ENV_ID


def validation_score(run: Path, last: int) -> float:
    """Mean evaluation return of the last ``last`` rows of a run's ``learning_curve.csv``."""
    returns = learning_curve_returns(run)
    if not returns:
        raise UserError(f"{run}/learning_curve.csv has no evaluations")
    return float(np.mean(returns[-last:]))


def check_model(folder: Path, algorithm: str, steps: int) -> None:
    """Load the model folder and run it ``steps`` steps on AtmoTether-v0; a failure is a UserError."""
    from agents.sb3 import SB3Agent

    try:
        agent = SB3Agent(folder, algorithm)
        env = gym.make(ENV_ID)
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


def choose_run(runs: Sequence[Path], last: int = 10) -> tuple[Path, str, dict[Path, float]]:
    """The best of ``runs`` (complete model folders of one algorithm) by :func:`validation_score`.

    :param last: evaluations averaged to choose among several runs.
    :return: the run chosen, its algorithm, and every run's score.
    """
    folders = [read_model_folder(run) for run in runs]  # each complete, or an error naming the file
    algorithms = {folder.algorithm for folder in folders}
    if len(algorithms) != 1:
        raise UserError(f"the runs mix algorithms {sorted(algorithms)}: ship one algorithm at a time")
    scores = {Path(run): validation_score(Path(run), last) for run in runs}
    return max(scores, key=scores.__getitem__), algorithms.pop(), scores


def shipped_folder(algorithm: str) -> Path:
    """Where the model of ``algorithm`` is shipped: ``agents.MODELS_DIR / algorithm``."""
    return agents.MODELS_DIR / algorithm
