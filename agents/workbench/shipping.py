"""Shipping a trained run as the package's model: choose among seeds, check, compare, and replace atomically.

:func:`choose_run` picks, among runs of one config (the same config stem and algorithm: the seeds of
``configs/ppo_residual.yaml``), the one whose last evaluations during training score highest against the LQR
on the same episodes (:func:`validation_score`: those episodes come from the training distribution on seeds
of their own, never from the evaluation suites, so choosing by them does not tune on the numbers that get
reported), and
:func:`ship` copies its model folder (:mod:`agents.workbench.runs`) to ``agents/models/<name>``
(:func:`shipped_folder`), where ``name`` is one of the registry's trained agents (:data:`SHIPPABLE`): by default the
runs' config stem (:func:`ship_name`), so that ``ppo_residual`` and ``ppo``, both PPO, ship side by side.

The run must be a model folder that is what its manifest says
(:func:`agents.controllers.model_folder.read_model_folder`). It goes first to a staging folder beside the
target, gets its manifest written there (:func:`agents.controllers.model_folder.write_manifest`), and is loaded
as the agent it will be (a residual policy on its LQR) and run on AtmoTether-v0 (:func:`check_model`). A model
already shipped there is replaced only when asked (``force``), and then only after the two are evaluated on the
same episodes of the nominal suite (:func:`compare_models`: their mean returns and the paired difference with
its 95% interval, for the one who ships to read); only then does the staging folder take the old one's place.
By default the final model is shipped. :func:`choose_model` can choose among each run's final model, its best
checkpoint or both instead, and then only on held-out validation episodes (:mod:`agents.workbench.validation`):
a best checkpoint was picked by the training-time evaluations, so those cannot also pick between it and the
final model. The shipped folder then keeps the choice in ``shipping.json`` (every candidate's validation score),
and a best checkpoint ships with its run's ``run.json`` and ``learning_curve.csv`` and its ``best.json`` (the
step it was saved at).
"""

from __future__ import annotations

import json
import math
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.controllers.model_folder import (
    INFO,
    LEARNING_CURVE,
    copy_model_folder,
    read_info,
    read_model_folder,
    write_manifest,
)
from agents.controllers.registry import AGENT_SPECS, TRAINED, AgentKind
from agents.errors import UserError, one_line
from agents.workbench.runs import BEST_INFO, learning_curve_returns
from agents.workbench.validation import Candidate, Validation, candidates, validate
from tether_env import ENV_ID

#: The names a model can be shipped as: the registered agents of the trained kinds.
SHIPPABLE = TRAINED
#: The suite and master seed of the comparison with the model a new one replaces.
COMPARE_SUITE = "nominal"
COMPARE_SEED = 0
#: Paired episodes of that comparison by default (``atmotether ship --compare-episodes``).
COMPARE_EPISODES = 8
#: Where a shipped folder keeps how it was chosen (when it was chosen by held-out validation).
SHIPPING_INFO = "shipping.json"


def validation_score(run: Path, last: int) -> float:
    """The run's training-time score: the mean return of the last ``last`` rows of its ``learning_curve.csv``
    minus the LQR's mean return on the same evaluation episodes (``run.json``'s ``evaluation_reference``), that
    is the mean paired difference with the LQR. Each seed draws its own evaluation episodes, so raw returns
    would favour the seed whose episodes are easier. A run evaluated without the LQR (no reference recorded)
    scores its mean return."""
    returns = learning_curve_returns(run)
    if not returns:
        raise UserError(f"{run}/learning_curve.csv has no evaluations")
    reference = read_info(Path(run)).get("evaluation_reference") or {}
    return float(np.mean(returns[-last:])) - float(reference.get("lqr_mean_return", 0.0))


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


@dataclass(frozen=True)
class Comparison:
    """A new model against the one it replaces, on the same episodes.

    Attributes
    ----------
    source
        The run the new model comes from.
    shipped
        The model folder of the one it replaces.
    suite, seed, n_episodes
        The episodes: ``n_episodes`` of ``suite`` for master ``seed``, the same for both.
    new_mean, shipped_mean
        Mean returns (NaN when the shipped model does not load: see ``reason``).
    difference, ci95
        Mean paired return difference (new - shipped) and its 95% t-interval.
    reason
        Why there is no comparison (the shipped model does not load), or "".
    """

    source: Path
    shipped: Path
    suite: str
    seed: int
    n_episodes: int
    new_mean: float = math.nan
    shipped_mean: float = math.nan
    difference: float = math.nan
    ci95: tuple[float, float] = (math.nan, math.nan)
    reason: str = ""

    def lines(self) -> list[str]:
        """The comparison as the command line prints it."""
        if self.reason:
            return [f"no comparison with the model in {self.shipped}: {self.reason}"]
        lo, hi = self.ci95
        return [
            f"new {self.source} against the model it replaces in {self.shipped}, paired on {self.n_episodes} "
            f"episodes of the {self.suite} suite (seed {self.seed}):",
            f"  mean return: new {self.new_mean:.1f}, shipped {self.shipped_mean:.1f}",
            f"  paired difference new - shipped: {self.difference:+.1f} (95% CI [{lo:+.1f}, {hi:+.1f}])",
        ]


def compare_models(
    new: Path, shipped: Path, source: Path, episodes: int = COMPARE_EPISODES, seed: int = COMPARE_SEED
) -> Comparison:
    """Evaluate the model folders ``new`` (the model of the run ``source``, as staged) and ``shipped`` on the same
    ``episodes`` episodes of :data:`COMPARE_SUITE` (:func:`agents.workbench.runner.plan_evaluation` without the
    anchors). A ``shipped`` folder that does not load gives a :class:`Comparison` whose ``reason`` says why."""
    from agents.controllers.registry import make_agent
    from agents.workbench.evaluation import paired_difference
    from agents.workbench.runner import plan_evaluation, run_evaluation

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 2:
        raise UserError(f"compare_episodes = {episodes!r} must be an integer >= 2 (a paired interval needs two)")
    base = Comparison(source, shipped, COMPARE_SUITE, seed, episodes)
    env = gym.make(ENV_ID)
    try:
        make_agent(f"shipped={shipped}", env)
    except UserError as err:
        return replace(base, reason=f"it does not load ({one_line(err)})")
    finally:
        env.close()
    played: dict[str, list[Any]] = {}
    means: dict[str, float] = {}
    for label, folder in (("new", new), ("shipped", shipped)):  # one plan each: the same episodes, one agent's
        plan = plan_evaluation([f"{label}={folder}"], [COMPARE_SUITE], seed, episodes, anchors=False)
        result = run_evaluation(plan, progress=False)
        played[label], means[label] = list(result.episodes), result.results[COMPARE_SUITE][label]["mean_return"]
    paired = paired_difference(played["new"], played["shipped"])
    return replace(
        base,
        new_mean=float(means["new"]),
        shipped_mean=float(means["shipped"]),
        difference=float(paired["mean"]),
        ci95=(float(paired["ci95"][0]), float(paired["ci95"][1])),
    )


def ship(
    run: Path,
    target: Path,
    steps: int,
    force: bool = False,
    compare_episodes: int = COMPARE_EPISODES,
    checkpoint: str = "final",
    choice: dict[str, Any] | None = None,
) -> Comparison | None:
    """Copy the model folder ``run`` (or its best checkpoint) to ``target`` through a checked staging folder.

    Parameters
    ----------
    run
        The run (a model folder that is what its manifest says).
    target
        Where it is shipped (:func:`shipped_folder`).
    steps
        Steps the staged model runs on AtmoTether-v0 (:func:`check_model`).
    force
        Replace a model already shipped in ``target``; without it that is a :class:`UserError`.
    compare_episodes
        Paired episodes of the comparison with the model replaced (>= 2).
    checkpoint
        ``"final"`` (the run's final model) or ``"best"`` (``run/best``, shipped with the run's ``run.json``
        and ``learning_curve.csv`` and its own ``best.json``).
    choice
        How the model was chosen (:meth:`Validation.record`), written to :data:`SHIPPING_INFO`; None: no file.

    Returns
    -------
    Comparison | None
        The comparison with the model replaced, or None when ``target`` held none.

    Raises
    ------
    UserError
        If ``target`` holds a model and ``force`` is not given, or the staged model fails :func:`check_model`
        (nothing is shipped then); :class:`~agents.errors.MissingFileError` or
        :class:`~agents.errors.RunFolderError` (both a :class:`UserError`) naming the file of ``run`` at fault.
    """
    source = Candidate(Path(run), checkpoint)
    folder = read_model_folder(source.folder)
    if target.exists() and not force:
        raise UserError(
            f"{target} holds a shipped model already: give --force to replace it (it is then compared with "
            f"{run} on {compare_episodes} paired episodes of the {COMPARE_SUITE} suite first)"
        )
    staging = target.with_name(f".{target.name}.staging")
    previous = target.with_name(f".{target.name}.previous")
    for stale in (staging, previous):
        shutil.rmtree(stale, ignore_errors=True)
    comparison = None
    try:
        if checkpoint == "best":  # with the run's record and curve, which describe the checkpoint's run too
            copy_model_folder(folder, staging, skip=(INFO, LEARNING_CURVE))
            for name in (INFO, LEARNING_CURVE):
                shutil.copy2(Path(run) / name, staging / name)
            shutil.copy2(source.folder / BEST_INFO, staging / BEST_INFO)
        else:
            copy_model_folder(folder, staging)
        if choice is not None:
            (staging / SHIPPING_INFO).write_text(json.dumps(choice, indent=1) + "\n")
        write_manifest(staging, folder.algorithm)
        try:
            check_model(staging, folder.algorithm, steps)
        except UserError as err:
            raise UserError(f"{run}: {err}; nothing shipped") from None
        if target.exists():
            comparison = compare_models(staging, target, Path(run), compare_episodes)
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
    return comparison


def choose_run(runs: Sequence[Path], last: int = 10) -> tuple[Path, str, dict[Path, float]]:
    """The best of ``runs`` (complete model folders of one config: one config stem and one algorithm) by
    :func:`validation_score`, the training-time evaluations only.

    Parameters
    ----------
    runs
        The model folders to choose among.
    last
        Evaluations averaged to choose among several runs.

    Returns
    -------
    tuple[Path, str, dict[Path, float]]
        The run chosen, the runs' config stem, and every run's score.

    Raises
    ------
    UserError
        For an incomplete folder (naming the file), or runs of several configs (naming each run's config stem
        and algorithm).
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


def choose_model(
    runs: Sequence[Path],
    checkpoint: str = "final",
    validation_episodes: int = 0,
    workers: int = 1,
    last: int = 10,
    progress: bool = True,
) -> tuple[Candidate, dict[Path, float], Validation | None]:
    """The model to ship among ``runs`` (seeds of one config, :func:`choose_run`'s check).

    Parameters
    ----------
    runs
        The run folders.
    checkpoint
        ``"final"``, ``"best"`` or ``"both"`` (:data:`agents.workbench.validation.CHOICES`): which models of each
        run are candidates.
    validation_episodes
        0: choose the run by its training-time evaluations (:func:`choose_run`), final models only; otherwise
        every candidate and the LQR play that many held-out validation episodes and the one furthest above the
        LQR is chosen (:func:`agents.workbench.validation.validate`).
    workers, progress
        Processes and progress bar of the validation.
    last
        Evaluations averaged by :func:`validation_score`.

    Returns
    -------
    tuple[Candidate, dict[Path, float], Validation | None]
        The chosen candidate, every run's training-time score, and the validation (None without one).

    Raises
    ------
    UserError
        For runs of several configs, a missing best checkpoint, or a best checkpoint to be chosen without
        validation episodes (its training-time evaluations picked it; they cannot also judge it).
    """
    chosen, _, scores = choose_run(runs, last)
    if not validation_episodes:
        if checkpoint != "final":
            raise UserError(
                f"--checkpoint {checkpoint} needs --validation-episodes N: a best checkpoint is the one its "
                "training-time evaluations scored highest, so those cannot also choose between it and the "
                "final model; held-out validation episodes can"
            )
        return Candidate(chosen, "final"), scores, None
    result = validate(candidates(runs, checkpoint), validation_episodes, workers, progress=progress)
    return result.chosen, scores, result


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
