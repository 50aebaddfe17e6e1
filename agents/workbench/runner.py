"""The paired evaluation runner: every agent on the same episodes of the suites, spread over processes.

::

    from agents.workbench.runner import plan_evaluation, run_evaluation

    plan = plan_evaluation(["lqr", "ppo"], ["nominal"], seed=0, workers=2)  # checks everything first
    evaluation = run_evaluation(plan)
    evaluation.results["nominal"]["ppo"]["paired_return_difference_vs_lqr"]

The episodes (:func:`agents.workbench.suites.suite_episodes`) are grouped by their environment keywords and cut
into chunks of at most :data:`agents.workbench.evaluation.BATCH_SIZE` consecutive episodes, whatever the number of
workers; each chunk is one task, run by one process as one batch (:func:`agents.workbench.evaluation.run_episodes`).
The chunks and their batches are the same for any number of workers, so the results do not depend on it.
The files written from an :class:`Evaluation` are :mod:`agents.workbench.report`'s.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, replace
from typing import Any, TypeVar

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from agents.controllers.base import Agent
from agents.controllers.registry import BASELINE, REFERENCE, agent_label, make_agent
from agents.workbench.evaluation import (
    BATCH_SIZE,
    EpisodeResult,
    aggregate,
    normalized_score,
    paired_difference,
    run_episodes,
)
from agents.workbench.suites import FLEXIBLE_SUFFIX, EpisodeSpec, base_suite, suite_episodes
from tether_env import ENV_ID

Task = tuple[str, list[EpisodeSpec]]  # an agent's name and episodes sharing their environment keywords
#: The plants an evaluation can run: the rod, the bead tether, or both on the same episodes.
PLANTS = ("rigid", "flexible", "both")

Item = TypeVar("Item")
Result = TypeVar("Result")


@dataclass(frozen=True)
class EvaluationPlan:
    """A checked evaluation: the agents (as given and as labelled), the suites and their episodes."""

    agents: tuple[str, ...]
    labels: tuple[str, ...]
    suites: tuple[str, ...]
    seed: int
    n_episodes: int | None
    workers: int
    specs: tuple[EpisodeSpec, ...]
    stride: int = 1
    plant: str = "rigid"


@dataclass(frozen=True)
class Evaluation:
    """What a plan gave: every episode's metrics (in suite, agent, episode order) and the aggregates.

    Attributes
    ----------
    plan
        The plan it ran.
    episodes
        Every episode's metrics, in suite, agent, episode order.
    results
        ``{suite: {label: metrics}}`` (:func:`agents.workbench.evaluation.aggregate`, plus
        ``paired_return_difference_vs_lqr`` for every agent but the LQR when it was evaluated).
    elapsed_s
        Wall-clock seconds of the episodes.
    """

    plan: EvaluationPlan
    episodes: list[EpisodeResult]
    results: dict[str, dict[str, dict[str, Any]]]
    elapsed_s: float


def plan_evaluation(
    agents: Sequence[str],
    suites: Sequence[str],
    seed: int = 0,
    n_episodes: int | None = None,
    tether_length_km: float | None = None,
    workers: int = 1,
    thrust_law: str | None = None,
    anchors: bool = True,
    stride: int = 1,
    plant: str = "rigid",
) -> EvaluationPlan:
    """Check an evaluation before anything runs and list its episodes.

    Every agent is built once on an environment made with ``tether_length_km`` and ``thrust_law``, so that a
    bad environment keyword, agent name or model folder fails here, before a worker starts.

    Parameters
    ----------
    agents
        Names of :data:`agents.controllers.registry.AGENT_SPECS` or ``LABEL=MODEL_DIR``, each with its own label.
    suites
        Names of :data:`agents.workbench.suites.SUITE_SPECS`.
    seed
        The master seed of the suites' episodes (an integer >= 0).
    n_episodes
        Episodes per random suite (default: the suite's own).
    tether_length_km
        Tether length of the random suites (default: the environment's).
    workers
        Processes to spread the episodes over (>= 1).
    thrust_law
        The orbiter's thrust law in the random suites (default: the environment's).
    anchors
        Add the reference (the LQR) and the baseline (trim) if they are not named, so that every agent is
        paired with the LQR and has a normalised score.
    stride
        Run every ``stride``-th episode of each random suite (:func:`~agents.workbench.suites.suite_episodes`).
    plant
        ``"rigid"`` (the rod), ``"flexible"`` (the bead tether, every episode; the agents are still designed
        on the rigid model) or ``"both"``: each suite on the rod and, as the suite ``<name>@flexible``, on the
        bead tether, the same episodes, each agent's flexible episodes paired with its rigid ones.

    Returns
    -------
    EvaluationPlan
        The checked plan, its episodes listed.

    Raises
    ------
    ValueError
        Naming what is wrong.
    MissingFileError
        For a missing model (:class:`agents.errors.MissingFileError`).
    """
    if not agents:
        raise ValueError("agents = []: name at least one agent")
    if anchors:  # the pairing's reference and the score's zero run on the same episodes as everyone
        agents = [*agents, *(name for name in (REFERENCE, BASELINE) if name not in agents)]
    labels = tuple(agent_label(name) for name in agents)
    if len(set(labels)) != len(labels):
        raise ValueError(f"agents = {list(agents)}: every agent needs its own label")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed = {seed!r} must be an integer >= 0")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers = {workers!r} must be an integer >= 1")
    if plant not in PLANTS:
        raise ValueError(f"plant = {plant!r} is not one of {list(PLANTS)}")
    plants = ("rigid", "flexible") if plant == "both" else (plant,)
    specs = tuple(
        spec if kind == "rigid" or plant != "both" else replace(spec, suite=spec.suite + FLEXIBLE_SUFFIX)
        for suite in suites
        for kind in plants
        for spec in suite_episodes(suite, int(seed), n_episodes, tether_length_km, thrust_law, stride, kind)
    )
    if plant == "both":
        suites = [name for suite in suites for name in (suite, suite + FLEXIBLE_SUFFIX)]
    keywords = {"tether_length_km": tether_length_km, "thrust_law": thrust_law}
    env = gym.make(ENV_ID, **{k: v for k, v in keywords.items() if v is not None})
    try:
        for name in agents:
            make_agent(name, env)
    finally:
        env.close()
    return EvaluationPlan(tuple(agents), labels, tuple(suites), int(seed), n_episodes, workers, specs, stride, plant)


def _tasks(plan: EvaluationPlan) -> list[Task]:
    """Each agent's episodes, grouped by suite and environment keywords, in chunks of at most
    :data:`~agents.workbench.evaluation.BATCH_SIZE` consecutive episodes (independent of ``plan.workers``)."""
    return [(agent, chunk) for agent in plan.agents for chunk in chunks(plan.specs)]


def chunks(specs: Sequence[EpisodeSpec]) -> list[list[EpisodeSpec]]:
    """The episodes grouped by suite and environment keywords, in chunks of at most
    :data:`~agents.workbench.evaluation.BATCH_SIZE` consecutive episodes: each chunk is one batch."""
    groups: dict[tuple[str, str], list[EpisodeSpec]] = {}
    for spec in specs:
        groups.setdefault((spec.suite, json.dumps(dict(spec.env_kwargs), sort_keys=True)), []).append(spec)
    return [
        group[first : first + BATCH_SIZE] for group in groups.values() for first in range(0, len(group), BATCH_SIZE)
    ]


def share_cores(threads: int) -> None:
    """Give this process ``threads`` threads for numba's parallel loops and for torch: a worker among several,
    or a training run beside another, that kept the default (one per core each) would oversubscribe the cores,
    and numba's parallel batch step then waits for threads that are not running (measured on the 2-core machine:
    a PPO run beside another trained 250,000 steps, with one evaluation, in 271 s with the default and in 77 s
    with one thread, though a third process shared the cores then; docs/training.md)."""
    import numba
    import torch

    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    torch.set_num_threads(threads)


def run_task(task: Task) -> list[EpisodeResult]:
    """Run one agent on episodes that share their environment keywords, as one batch
    (:func:`agents.workbench.evaluation.run_episodes`)."""
    agent_name, specs = task
    return run_labelled(build_agent(agent_name, specs[0].env_kwargs), agent_label(agent_name), specs)


def run_tasks(
    tasks: Sequence[Task], workers: int, progress: bool = True, desc: str = "episodes"
) -> list[EpisodeResult]:
    """Every task (:func:`run_task`) on ``workers`` processes, with a progress bar of the episodes; the results
    in the order they finished."""
    episodes: list[EpisodeResult] = []
    with tqdm(total=sum(len(specs) for _, specs in tasks), desc=desc, unit="ep", disable=not progress) as bar:
        for _, group in as_finished(run_task, tasks, workers):
            episodes += group
            bar.update(len(group))
    return episodes


def run_specs(
    agents: Sequence[str], specs: Sequence[EpisodeSpec], workers: int = 1, progress: bool = True, desc: str = ""
) -> list[EpisodeResult]:
    """Every agent on every episode of ``specs`` (distinct indices), as the paired runner runs a suite: the
    episodes grouped by their keywords into batches (:func:`chunks`), each batch one task (:func:`run_task`) on
    one of ``workers`` processes. The results are labelled,
    in agent then episode order, and do not depend on ``workers``."""
    tasks = [(agent, chunk) for agent in agents for chunk in chunks(specs)]
    labels = [agent_label(agent) for agent in agents]
    episodes = run_tasks(tasks, workers, progress, desc or "episodes")
    episodes.sort(key=lambda e: (labels.index(e.agent), e.episode))
    return episodes


def as_finished(
    function: Callable[[Item], Result], items: Iterable[Item], workers: int
) -> Iterator[tuple[int, Result]]:
    """``(i, function(items[i]))`` of every item, computed on ``workers`` fresh processes (one: in this process)
    and yielded as each finishes.

    The workers are spawned, not forked: a fork copies the locks that this process's threads hold (tqdm's
    monitor, a pool's own handler threads) without the threads that would release them, and a forked pool was
    seen to hang for an hour in CI. A worker's exception is raised here; closing the iterator early cancels the
    items that have not started.

    Parameters
    ----------
    function
        A module-level function (spawned workers import it by name).
    items
        Its arguments, each picklable.
    workers
        Processes (>= 1); at most one per item is started.
    """
    if isinstance(workers, bool) or not isinstance(workers, int | np.integer) or workers < 1:
        raise ValueError(f"workers = {workers!r} must be an integer >= 1")
    items = list(items)
    if workers == 1 or len(items) <= 1:
        yield from enumerate(map(function, items))
        return
    n = min(workers, len(items))
    threads = max(1, (os.cpu_count() or 1) // n)
    pool = ProcessPoolExecutor(
        n, mp_context=multiprocessing.get_context("spawn"), initializer=share_cores, initargs=(threads,)
    )
    try:
        pending: dict[Future[Result], int] = {pool.submit(function, item): i for i, item in enumerate(items)}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                yield pending.pop(future), future.result()
    except BaseException:  # an error, an interrupt or an iterator closed early: do not wait for the rest
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def parallel_map(function: Callable[[Item], Result], items: Iterable[Item], workers: int) -> list[Result]:
    """``[function(item) for item in items]``, computed on ``workers`` fresh processes (:func:`as_finished`)."""
    results = dict(as_finished(function, items, workers))
    return [results[i] for i in range(len(results))]


def build_agent(name: str, env_kwargs: Mapping[str, Any]) -> Agent:
    """The agent ``name`` (:func:`~agents.controllers.registry.make_agent`) designed for an environment made with
    ``env_kwargs``."""
    env = gym.make(ENV_ID, **dict(env_kwargs))
    try:
        return make_agent(name, env)
    finally:
        env.close()


def run_labelled(agent: Agent, label: str, specs: Sequence[EpisodeSpec]) -> list[EpisodeResult]:
    """:func:`~agents.workbench.evaluation.run_episodes` of ``agent`` on episodes that share their environment
    keywords, each result labelled ``label``."""
    return [replace(result, agent=label) for result in run_episodes(dict(specs[0].env_kwargs), agent, specs)]


def summarize(
    episodes: Sequence[EpisodeResult], suites: Sequence[str], labels: Sequence[str]
) -> dict[str, dict[str, dict[str, Any]]]:
    """``{suite: {label: metrics}}`` of the episodes: each agent paired against the reference (the LQR) when it
    is there, and scored between the baseline and the reference when both are (:func:`normalized_score`)."""
    results: dict[str, dict[str, dict[str, Any]]] = {}
    for suite in suites:
        results[suite] = {}
        reference = [e for e in episodes if e.suite == suite and e.agent == REFERENCE]
        for label in labels:
            mine = [e for e in episodes if e.suite == suite and e.agent == label]
            results[suite][label] = aggregate(mine)
            if label != REFERENCE and REFERENCE in labels:
                results[suite][label]["paired_return_difference_vs_lqr"] = paired_difference(mine, reference)
            rigid = base_suite(suite)
            if rigid != suite and rigid in suites:  # the same agent on the same episodes of the rod
                on_rod = [e for e in episodes if e.suite == rigid and e.agent == label]
                results[suite][label]["paired_return_difference_vs_rigid"] = paired_difference(mine, on_rod)
        if REFERENCE in labels and BASELINE in labels:
            zero, hundred = results[suite][BASELINE]["mean_return"], results[suite][REFERENCE]["mean_return"]
            for metrics in results[suite].values():
                metrics["normalized_score"] = normalized_score(metrics["mean_return"], zero, hundred)
    return results


def run_evaluation(plan: EvaluationPlan, progress: bool = True) -> Evaluation:
    """Run every agent of ``plan`` on every episode, on ``plan.workers`` processes (one: in this one).

    Parameters
    ----------
    plan
        The checked evaluation (:func:`plan_evaluation`).
    progress
        Show a progress bar of the episodes.

    Returns
    -------
    Evaluation
        Every episode's metrics and the aggregates.
    """
    start = time.time()
    episodes = run_tasks(_tasks(plan), plan.workers, progress)
    episodes.sort(key=lambda e: (plan.suites.index(e.suite), plan.labels.index(e.agent), e.episode))
    elapsed = time.time() - start
    return Evaluation(plan, episodes, summarize(episodes, plan.suites, plan.labels), elapsed)
