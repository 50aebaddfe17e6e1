"""The paired evaluation runner: every agent on the same episodes of the suites, spread over processes.

::

    from agents.runner import plan_evaluation, run_evaluation

    plan = plan_evaluation(["lqr", "ppo"], ["nominal"], seed=0, workers=2)  # checks everything first
    evaluation = run_evaluation(plan)
    evaluation.results["nominal"]["ppo"]["paired_return_difference_vs_lqr"]

The episodes (:func:`agents.evaluation.suite_episodes`) are grouped by their environment keywords and cut
into chunks of at most :data:`agents.evaluation.BATCH_SIZE` consecutive episodes, whatever the number of
workers; each chunk is one task, run by one process as one batch (:func:`agents.evaluation.run_episodes`).
The chunks and their batches are the same for any number of workers, so the results do not depend on it.
The files written from an :class:`Evaluation` are :mod:`agents.report`'s.
"""

from __future__ import annotations

import json
import multiprocessing
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from agents import agent_label, make_agent
from agents.evaluation import (
    BATCH_SIZE,
    SUITES,
    EpisodeSpec,
    aggregate,
    paired_difference,
    run_episodes,
    suite_episodes,
)
from tether_env import ENV_ID

#: The agent that every other is paired against, when it is among those evaluated.
REFERENCE = "lqr"

Task = tuple[str, list[EpisodeSpec]]  # an agent's name and episodes sharing their environment keywords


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


@dataclass(frozen=True)
class Evaluation:
    """What a plan gave: every episode's metrics (in suite, agent, episode order) and the aggregates.

    :param results: ``{suite: {label: metrics}}`` (:func:`agents.evaluation.aggregate`, plus
        ``paired_return_difference_vs_lqr`` for every agent but the LQR when it was evaluated).
    :param elapsed_s: wall-clock seconds of the episodes.
    """

    plan: EvaluationPlan
    episodes: list[dict[str, Any]]
    results: dict[str, dict[str, dict[str, Any]]]
    elapsed_s: float


def expand_suites(suite: str) -> tuple[str, ...]:
    """The suites ``suite`` stands for: itself, or all of :data:`agents.evaluation.SUITES` for ``"all"``."""
    if suite == "all":
        return SUITES
    if suite not in SUITES:
        raise ValueError(f"suite = {suite!r} is not one of {(*SUITES, 'all')}")
    return (suite,)


def plan_evaluation(
    agents: Sequence[str],
    suites: Sequence[str],
    seed: int = 0,
    n_episodes: int | None = None,
    tether_length_km: float | None = None,
    workers: int = 1,
    thrust_law: str | None = None,
) -> EvaluationPlan:
    """Check an evaluation before anything runs and list its episodes.

    Every agent is built once on an environment made with ``tether_length_km`` and ``thrust_law``, so that a
    bad environment keyword, agent name or model folder fails here, before a worker starts.

    :param agents: names of :data:`agents.AGENTS` or ``LABEL=MODEL_DIR``, each with its own label.
    :param suites: names of :data:`agents.evaluation.SUITES`.
    :param seed: the master seed of the suites' episodes (an integer >= 0).
    :param n_episodes: episodes per random suite (default: the suite's own).
    :param tether_length_km: tether length of the random suites (default: the environment's).
    :param thrust_law: the orbiter's thrust law in the random suites (default: the environment's).
    :param workers: processes to spread the episodes over (>= 1).
    :raises ValueError: naming what is wrong (:class:`agents.cli.MissingFileError` for a missing model).
    """
    if not agents:
        raise ValueError("agents = []: name at least one agent")
    labels = tuple(agent_label(name) for name in agents)
    if len(set(labels)) != len(labels):
        raise ValueError(f"agents = {list(agents)}: every agent needs its own label")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed = {seed!r} must be an integer >= 0")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers = {workers!r} must be an integer >= 1")
    specs = tuple(
        spec for suite in suites for spec in suite_episodes(suite, int(seed), n_episodes, tether_length_km, thrust_law)
    )
    keywords = {"tether_length_km": tether_length_km, "thrust_law": thrust_law}
    env = gym.make(ENV_ID, **{k: v for k, v in keywords.items() if v is not None})
    try:
        for name in agents:
            make_agent(name, env)
    finally:
        env.close()
    return EvaluationPlan(tuple(agents), labels, tuple(suites), int(seed), n_episodes, workers, specs)


def _tasks(plan: EvaluationPlan) -> list[Task]:
    """Each agent's episodes, grouped by suite and environment keywords, in chunks of at most
    :data:`~agents.evaluation.BATCH_SIZE` consecutive episodes (independent of ``plan.workers``)."""
    groups: dict[tuple[str, str], list[EpisodeSpec]] = {}
    for spec in plan.specs:
        groups.setdefault((spec.suite, json.dumps(spec.env_kwargs, sort_keys=True)), []).append(spec)
    return [
        (agent, group[first : first + BATCH_SIZE])
        for agent in plan.agents
        for group in groups.values()
        for first in range(0, len(group), BATCH_SIZE)
    ]


def run_task(task: Task) -> list[dict[str, Any]]:
    """Run one agent on episodes that share their environment keywords, as one batch
    (:func:`agents.evaluation.run_episodes`)."""
    agent_name, specs = task
    if agent_name != REFERENCE:
        import torch

        torch.set_num_threads(1)  # one per worker process: several would oversubscribe the cores
    env = gym.make(ENV_ID, **specs[0].env_kwargs)
    try:
        agent = make_agent(agent_name, env)
    finally:
        env.close()
    out = run_episodes(specs[0].env_kwargs, agent, specs)
    for result in out:
        result["agent"] = agent_label(agent_name)
    return out


def summarize(
    episodes: Sequence[dict[str, Any]], suites: Sequence[str], labels: Sequence[str]
) -> dict[str, dict[str, dict[str, Any]]]:
    """``{suite: {label: metrics}}`` of the episodes, each agent paired against the LQR when it is there."""
    results: dict[str, dict[str, dict[str, Any]]] = {}
    for suite in suites:
        results[suite] = {}
        reference = [e for e in episodes if e["suite"] == suite and e["agent"] == REFERENCE]
        for label in labels:
            mine = [e for e in episodes if e["suite"] == suite and e["agent"] == label]
            results[suite][label] = aggregate(mine)
            if label != REFERENCE and REFERENCE in labels:
                results[suite][label]["paired_return_difference_vs_lqr"] = paired_difference(mine, reference)
    return results


def run_evaluation(plan: EvaluationPlan, progress: bool = True) -> Evaluation:
    """Run every agent of ``plan`` on every episode, on ``plan.workers`` processes (one: in this one).

    :param progress: show a progress bar of the episodes.
    """
    tasks = _tasks(plan)
    start = time.time()
    episodes: list[dict[str, Any]] = []
    with tqdm(total=len(plan.specs) * len(plan.agents), desc="episodes", unit="ep", disable=not progress) as bar:
        if plan.workers == 1:
            for task in tasks:
                episodes += run_task(task)
                bar.update(len(task[1]))
        else:
            with multiprocessing.get_context().Pool(plan.workers) as pool:
                for group in pool.imap_unordered(run_task, tasks):
                    episodes += group
                    bar.update(len(group))
    episodes.sort(key=lambda e: (plan.suites.index(e["suite"]), plan.labels.index(e["agent"]), e["episode"]))
    elapsed = time.time() - start
    return Evaluation(plan, episodes, summarize(episodes, plan.suites, plan.labels), elapsed)
