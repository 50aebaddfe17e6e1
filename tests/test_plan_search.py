"""The oracle's plan search (agents/workbench/plan_search.py): a batch of corrected LQRs runs each row as that
row's episode alone would, the search is never worse than the LQR it starts from and improves on it, its
best plan replays to the return the search measured, and bad settings are named. Skipped without cma. The
episodes are short (a few hundred steps), so the file takes seconds."""

from __future__ import annotations

from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("cma")

import tether_env  # noqa: F401
from agents.controllers.lqr import LQRAgent
from agents.workbench.evaluation import run_episode
from agents.workbench.feasibility import CorrectedAgent
from agents.workbench.plan_search import SearchSettings, episode_returns, knot_times, replay, search_plans
from agents.workbench.suites import suite_episodes
from tests.helpers import record_commit_order
from tether_env.envs.atmotether import RECOVERY_S

SHORT = {"thrust_law": "held", "episode_duration_s": 150.0}


def _specs(*indices: int, **env_kwargs):
    episodes = suite_episodes("orbit_held", 0)
    return [replace(episodes[i], env_kwargs={**SHORT, **env_kwargs}) for i in indices]


def _lqr_and_knots(n_knots: int = 4):
    env = gym.make("AtmoTether-v0", **SHORT)
    return env, LQRAgent(env), np.linspace(0.0, SHORT["episode_duration_s"], n_knots)


def test_a_batch_of_corrections_runs_each_row_as_its_episode_alone():
    env, lqr, knots = _lqr_and_knots()
    specs = _specs(1, 2, 1)
    corrections = np.array([[0.0, 0.05, -0.05, 0.0], [0.02, 0.0, 0.0, 0.0], [0.0, -0.1, 0.1, 0.0]])
    batched, _ = episode_returns(lqr, knots, specs, corrections, batch_size=4)
    alone = [
        run_episode(env, CorrectedAgent(lqr, knots, c), s).episode_return
        for s, c in zip(specs, corrections, strict=True)
    ]
    np.testing.assert_allclose(batched, alone, rtol=0, atol=1e-9)
    assert batched[0] != batched[2]  # the same episode, two corrections: each row has its own


def test_no_correction_is_the_lqr_itself():
    env, lqr, knots = _lqr_and_knots()
    spec = _specs(3)[0]
    corrected = run_episode(env, CorrectedAgent(lqr, knots, np.zeros(knots.size)), spec)
    assert corrected.episode_return == run_episode(env, lqr, spec).episode_return


def test_the_correction_is_piecewise_linear_through_its_knots_and_held_after_them():
    _, lqr, knots = _lqr_and_knots(3)  # knots at 0, 75 and 150 s
    agent = CorrectedAgent(lqr, knots, np.array([[0.0, 0.3, -0.3], [1.0, 1.0, 1.0]]))
    np.testing.assert_allclose(agent.extra(np.array([37.5, 37.5])), [0.15, 1.0])
    np.testing.assert_allclose(agent.extra(np.array([112.5, 500.0])), [0.0, 1.0])
    np.testing.assert_allclose(agent.extra(np.array([500.0, 0.0])), [-0.3, 1.0])
    with pytest.raises(ValueError, match=r"correction must have shape \(3,\) or \(rows, 3\)"):
        CorrectedAgent(lqr, knots, np.zeros(4))


def test_the_early_knots_are_geometric_in_the_recovery_window_beside_the_even_grid():
    even = knot_times(SearchSettings(n_knots=5), 8000.0)
    np.testing.assert_allclose(even, [0.0, 2000.0, 4000.0, 6000.0, 8000.0])
    knots = knot_times(SearchSettings(n_knots=5, early_knots=4, first_knot_s=2.0), 8000.0)
    early = np.geomspace(2.0, RECOVERY_S, 4)
    np.testing.assert_allclose(knots, np.sort(np.concatenate([even, early])))
    assert knots[-1] == 8000.0 and np.all(np.diff(knots) > 0)
    short = knot_times(SearchSettings(n_knots=2, early_knots=4), 100.0)  # early knots past the end are dropped
    np.testing.assert_allclose(short, [0.0, *[t for t in early if t < 100.0], 100.0])


def test_the_search_improves_on_the_lqr_and_its_plan_replays_to_the_return_it_measured():
    specs = _specs(1, 2)
    settings = SearchSettings(n_knots=4, population=6, generations=4, patience=4, min_improvement=0.0, sigma=0.05)
    seen = []
    results = search_plans(specs, settings, lambda g, best: seen.append((g, best)))
    assert [g for g, _ in seen] == [1, 2, 3, 4]
    for result in results:
        assert result.best_return > result.reference_return  # the LQR is not the return's optimum
        assert list(result.history) == sorted(result.history)  # the incumbent never gets worse
        assert result.history[0] == result.reference_return and result.evaluations == 1 + 4 * 6
        assert np.all(np.abs(result.correction) <= settings.bound)
        episode = replay(result)
        assert episode.agent == "oracle" and episode.series
        assert episode.episode_return == pytest.approx(result.best_return, abs=1e-9)


def test_a_search_that_stalls_without_a_held_plan_restarts_with_twice_the_population():
    """Episode 1 starts 9.9 km off: 150 s are too short to settle, so no plan holds it and the first stall
    restarts the search (IPOP); episode 0 (-3.5 km) is held by the LQR already and stops at its stall."""
    stall = {"patience": 1, "min_improvement": 1e9, "population": 6, "generations": 5, "restarts": 1}
    unheld, held = search_plans(_specs(1, 0), SearchSettings(n_knots=3, **stall))
    assert not unheld.held and unheld.restarts == 1 and unheld.stop == "patience"
    assert unheld.evaluations == 1 + 6 + 12 and len(unheld.history) == 3
    assert held.held and held.restarts == 0 and held.evaluations == 1 + 6


def test_an_episodes_search_does_not_depend_on_the_episodes_searched_beside_it():
    settings = SearchSettings(n_knots=3, population=4, generations=2, sigma=0.05)
    alone = search_plans(_specs(3), settings)[0]
    beside = search_plans(_specs(1, 3), settings)[1]
    assert beside.spec == alone.spec
    np.testing.assert_array_equal(beside.correction, alone.correction)
    assert beside.history == alone.history


def test_the_search_refuses_episodes_of_different_environments():
    with pytest.raises(ValueError, match="share their env_kwargs"):
        search_plans([*_specs(1), *_specs(2, thrust_law="bulge_tracking")], SearchSettings(generations=1))


@pytest.mark.parametrize(
    "settings, message",
    [
        ({"n_knots": 1}, r"n_knots = 1.*\[2, 200\]"),
        ({"population": 1}, r"population = 1.*\[2, 1000\]"),
        ({"generations": 0}, r"generations = 0"),
        ({"sigma": 0.6}, r"sigma = 0.6"),
        ({"bound": 0.0}, r"bound = 0.0"),
        ({"seed": -1}, r"seed = -1"),
        ({"restarts": 11}, r"restarts = 11.*\[0, 10\]"),
        ({"early_knots": -1}, r"early_knots = -1.*\[0, 100\]"),
        ({"first_knot_s": 0.0}, r"first_knot_s = 0.0"),
    ],
)
def test_bad_search_settings_are_named(settings, message):
    with pytest.raises(ValueError, match=message):
        SearchSettings(**settings)


@pytest.mark.parametrize(
    "flags, name",
    [
        (["--population", "1"], "population"),
        (["--knots", "1"], "n_knots"),
        (["--restarts", "11"], "restarts"),
        (["--indices", "2,x"], "--indices '2,x' must be comma-separated integers"),
        (["--indices", "2,100"], r"--indices: indices = \[100\] are not among the episodes 0 to 99"),
    ],
)
def test_the_command_names_a_bad_search_setting_before_it_runs(tmp_path, flags, name):
    from agents.errors import UserError
    from scripts import oracle

    with pytest.raises(UserError, match=name):
        oracle.main(["--method", "search", *flags, "--out", str(tmp_path / "oracle")])
    assert not (tmp_path / "oracle").exists()


def test_the_command_runs_the_search_and_writes_its_study(tmp_path, monkeypatch):
    """... and records the code's version of the study's start, not of its end."""
    from agents.workbench import oracle as workbench
    from scripts import oracle

    events = record_commit_order(monkeypatch, workbench, "study")
    out = tmp_path / "oracle"
    oracle.main(["--suite", "orbit_held", "--indices", "3", "--method", "search", "--generations", "1",
                 "--population", "2", "--workers", "1", "--out", str(out)])  # fmt: skip
    text = (out / "results.md").read_text()
    assert "1 episodes solved of the 1 considered" in text
    import json

    rows = json.loads((out / "oracle.json").read_text())["episodes"]
    assert [r["oracle"]["method"] for r in rows] == ["search"]
    assert all(r["oracle"]["return"] >= r["lqr"]["return"] - 1e-9 for r in rows)
    assert events[:2] == ["commit", "work"]
    assert json.loads((out / "run.json").read_text())["git_commit"] == "commit 1"


def test_the_commands_defaults_are_the_search_settings_defaults():
    import argparse

    from agents.cli.commands import oracle

    parser = argparse.ArgumentParser()
    oracle.add_arguments(parser)
    args = parser.parse_args([])
    flags = {"n_knots": args.knots, "early_knots": args.early_knots, "population": args.population,
             "generations": args.generations, "patience": args.patience, "restarts": args.restarts,
             "sigma": args.sigma}  # fmt: skip
    assert flags == {name: getattr(SearchSettings(), name) for name in flags}


def test_the_search_on_two_workers_finds_what_one_finds():
    from agents.workbench.oracle import search_episodes

    specs, settings = _specs(1, 2, 3), SearchSettings(n_knots=3, population=4, generations=2, sigma=0.05)
    one, two = search_episodes(specs, settings, workers=1), search_episodes(specs, settings, workers=2)
    assert [r.spec for r in two] == specs  # in the order given, though the workers finish in any order
    for a, b in zip(one, two, strict=True):
        assert a.method == b.method == "search" and a.episode.episode_return == b.episode.episode_return
        assert a.details["correction"] == b.details["correction"]
