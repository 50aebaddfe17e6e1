"""Shipping a trained run as the package's model: choose among seeds, check, and replace atomically.

:func:`choose_run` picks, among runs of one config (the same config stem and algorithm: the seeds of
``configs/ppo_residual.yaml``), the one whose last evaluations during training score highest
(:func:`validation_score`: those episodes come from the training distribution on seeds of their own, never
from the evaluation suites, so choosing by them does not tune on the numbers that get reported), and
:func:`ship` copies its model folder (:mod:`agents.workbench.runs`) to ``agents/models/<name>``
(:func:`shipped_folder`), where ``name`` is one of the registry's trained agents (:data:`SHIPPABLE`): by default the
runs'
config stem (:func:`ship_name`), so that ``ppo_residual`` and ``ppo``, both PPO, ship side by side. The run
goes first to a staging folder beside the target, which is loaded as the agent it will be (a residual policy
on its LQR) and run on AtmoTether-v0 (:func:`check_model`); only if that works does the staging folder take
the old one's place. The final model is shipped, not the best checkpoint.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Sequence
from pathlib import Path

import gymnasium as gym
import numpy as np

from agents.controllers.model_folder import copy_model_folder, read_info, read_model_folder
from agents.controllers.registry import AGENT_SPECS, AgentKind
from agents.errors import UserError
from agents.workbench.runs import learning_curve_returns
from tether_env import ENV_ID

#: The names a model can be shipped as: the registered agents of the trained kinds.
SHIPPABLE = tuple(spec.name for spec in AGENT_SPECS.values() if spec.shippable)


def validation_score(run: Path, last: int) -> float:
    """Mean evaluation return of the last ``last`` rows of a run's ``learning_curve.csv``."""
    returns = learning_curve_returns(run)
    if not returns:
        raise UserError(f"{run}/learning_curve.csv has no evaluations")
    return float(np.mean(returns[-last:]))


def config_stem(run: Path) -> str:
    """The stem of the config a run was trained from (``run.json``'s ``config``: ``configs/ppo_residual.yaml``
    gives ``ppo_residual``); the run's algorithm when ``run.json`` does not name the file."""
    info = read_info(Path(run))
    path = info.get("config")
    return Path(str(path)).stem if path else str(info["algorithm"])


def check_model(folder: Path, algorithm: str, steps: int) -> None:
    """Load the model folder as its agent (:func:`agents.controllers.sb3.load_policy_agent`: a residual policy
    on the LQR) and run it ``steps`` steps on AtmoTether-v0; a failure is a UserError."""
    from agents.controllers.sb3 import load_policy_agent

    try:
        env = gym.make(ENV_ID)
        agent = load_policy_agent(folder, env, algorithm)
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
    """The best of ``runs`` (complete model folders of one config: one config stem and one algorithm) by
    :func:`validation_score`, the training-time evaluations only.

    :param last: evaluations averaged to choose among several runs.
    :return: the run chosen, the runs' config stem, and every run's score.
    :raises UserError: for an incomplete folder (naming the file), or runs of several configs (naming each
        run's config stem and algorithm).
    """
    folders = [read_model_folder(run) for run in runs]  # each complete, or an error naming the file
    kinds = {Path(run): (config_stem(Path(run)), folder.algorithm) for run, folder in zip(runs, folders, strict=True)}
    if len(set(kinds.values())) != 1:
        named = ", ".join(f"{run} ({stem}, {algorithm})" for run, (stem, algorithm) in kinds.items())
        raise UserError(
            f"the runs mix algorithms or configs: {named}; ship the seeds of one config (config stem, algorithm) "
            "at a time"
        )
    scores = {Path(run): validation_score(Path(run), last) for run in runs}
    return max(scores, key=scores.__getitem__), next(iter(kinds.values()))[0], scores


def check_ship_name(name: str, algorithm: str, residual: bool, flag: str = "--as") -> None:
    """A :class:`UserError` unless ``name`` is one of :data:`SHIPPABLE` and its spec fits runs of ``algorithm``
    that are residual policies or not as ``residual`` says (the spec's kind and algorithm)."""
    if name not in SHIPPABLE:
        raise UserError(
            f"{flag} {name!r} is not an agent a model can be shipped as: choose one of {', '.join(SHIPPABLE)}"
        )
    kind = AgentKind.RESIDUAL if residual else AgentKind.LEARNED
    spec = AGENT_SPECS[name]
    if spec.algorithm != algorithm or spec.kind is not kind:
        what = f"{'residual ' if residual else ''}{algorithm} policies"
        fits = [n for n in SHIPPABLE if AGENT_SPECS[n].algorithm == algorithm and AGENT_SPECS[n].kind is kind]
        hint = f"ship them as {fits[0]}" if fits else f"none of {', '.join(SHIPPABLE)} holds them"
        raise UserError(f"{flag} {name!r} does not fit the runs, which are {what}: {hint}")


def ship_name(runs: Sequence[Path], name: str | None = None) -> str:
    """The name the runs ship as: ``name`` if given, else their config stem; checked by :func:`check_ship_name`
    against the first run (:func:`choose_run` checks that they are all alike)."""
    folder = read_model_folder(runs[0])
    stem = config_stem(Path(runs[0]))
    residual = folder.config.residual_scale is not None
    if name is None:
        if stem not in SHIPPABLE:
            raise UserError(
                f"the runs' config stem {stem!r} is not an agent a model can be shipped as: give --as NAME, "
                f"one of {', '.join(SHIPPABLE)}"
            )
        name = stem
    check_ship_name(name, folder.algorithm, residual)
    return name


def shipped_folder(name: str) -> Path:
    """Where the model of agent ``name`` (one of :data:`SHIPPABLE`) is shipped: its spec's ``model_dir``."""
    if name not in SHIPPABLE:
        raise UserError(f"agent {name!r} is not one a model can be shipped as: choose one of {', '.join(SHIPPABLE)}")
    return AGENT_SPECS[name].model_dir
