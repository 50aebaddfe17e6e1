"""A planner's solve times reach the evaluation's results (the PlannerStatistics protocol), and ``--stride``
subsamples a suite on the same episodes as the whole suite."""

import math
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest

from agents.controllers.base import PLANNER_STATISTICS, PlannerStatistics
from agents.workbench.evaluation import EPISODE_COLUMNS, aggregate, run_episode, run_episodes
from agents.workbench.report import metric_rows
from agents.workbench.runner import plan_evaluation
from agents.workbench.suites import suite_episodes

SHORT = {"episode_duration_s": 20.0}


class CountingPlanner:
    """Commands lambda = 0.5 and reports, per row, as solve times the steps it saw since the row's start."""

    def __init__(self) -> None:
        self.steps: dict[int, int] = {}

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        rows = np.atleast_2d(observation)
        starts = np.zeros(len(rows), bool) if episode_start is None else np.asarray(episode_start, bool)
        for i in range(len(rows)):
            self.steps[i] = 1 if starts[i] or i not in self.steps else self.steps[i] + 1
        return np.full((*np.shape(observation)[:-1], 1), 0.5, dtype=np.float32), state

    def episode_statistics(self, row: int) -> dict[str, float]:
        n = self.steps.get(row, 0)
        return {"solve_time_median_ms": float(n), "solve_time_p99_ms": 2.0 * n, "solve_time_max_ms": 3.0 * n,
                "planner_failures": row}  # fmt: skip


def test_a_planner_statistics_land_in_each_episode_and_the_aggregate():
    agent = CountingPlanner()
    assert isinstance(agent, PlannerStatistics)
    specs = [replace(s, env_kwargs=SHORT) for s in suite_episodes("nominal", 0, 3)]
    results = run_episodes(SHORT, agent, specs)
    for i, result in enumerate(results):
        assert result.solve_time_median_ms == result.steps == 40
        assert result.planner_failures == i
        assert set(PLANNER_STATISTICS) <= set(result.row()) <= set(EPISODE_COLUMNS)
    summary = aggregate(results)["planner"]
    assert summary == {"solve_time_median_ms": 40.0, "solve_time_p99_ms_worst_episode": 80.0,
                       "solve_time_max_ms": 120.0, "planner_failures": 3}  # fmt: skip
    assert "solve time per step" in "\n".join(metric_rows({"planner": aggregate(results)}))
    env = gym.make("AtmoTether-v0", **SHORT)
    single = run_episode(env, CountingPlanner(), specs[0])
    assert single.solve_time_median_ms == 40 and single.planner_failures == 0


def test_an_agent_without_statistics_has_none():
    class Constant:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.full((*np.shape(observation)[:-1], 1), 0.5, dtype=np.float32), state

    results = run_episodes(SHORT, Constant(), [replace(s, env_kwargs=SHORT) for s in suite_episodes("nominal", 0, 2)])
    assert all(math.isnan(r.solve_time_median_ms) and r.planner_failures == 0 for r in results)
    assert "planner" not in aggregate(results)


def test_stride_keeps_every_nth_episode_the_same_as_in_the_whole_suite():
    whole = suite_episodes("orbit", 0)
    sub = suite_episodes("orbit", 0, stride=10)
    assert [s.index for s in sub if not s.scenario] == list(range(0, 100, 10))
    assert [s.scenario for s in sub if s.scenario] == ["paper-fig11"]  # named scenarios are always kept
    by_index = {(s.index, s.scenario): s for s in whole}
    assert all(by_index[(s.index, s.scenario)] == s for s in sub)
    phases = [s.options["bulge_apex_longitude_rad"] for s in sub if not s.scenario]
    assert np.all(np.diff(phases) > 0) and phases[-1] > 5.0  # stratified over the whole orbit
    assert len(plan_evaluation(["lqr"], ["nominal"], stride=25, anchors=False).specs) == 4
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="stride"):
            suite_episodes("nominal", 0, stride=bad)
