"""The batched episode runner (agents.workbench.evaluation.run_episodes) against run_episode, and its determinism."""

import math
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest

from agents import make_agent
from agents.config import load_config, parse_config
from agents.workbench.evaluation import BATCH_SIZE, is_recurrent, run_episode, run_episodes
from agents.workbench.runner import _tasks, plan_evaluation
from agents.workbench.settings import TrainSettings
from agents.workbench.suites import EpisodeSpec, suite_episodes
from agents.workbench.training import start_run

SHORT = {"episode_duration_s": 150.0}
TINY = {"n_envs": 2, "n_steps": 32, "batch_size": 64, "n_epochs": 1}


def _train(root, stem, extra=None):
    raw = load_config(f"configs/{stem}.yaml").raw
    params = {**raw["AtmoTether-v0"], **TINY, **(extra or {})}
    params["env_kwargs"] = {**params["env_kwargs"], **SHORT}
    algorithm = "ppo_lstm" if stem == "ppo_lstm" else "ppo"
    cfg = parse_config({"AtmoTether-v0": params}, algorithm).with_timesteps(64)
    run = root / f"{stem}_s0"
    start_run(cfg, run, seed=0, settings=TrainSettings(eval_freq=64, eval_episodes=1), progress=False)
    return run


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    return {stem: _train(root, stem) for stem in ("ppo", "ppo_residual")}


class Saturating:
    """Commands lambda = 1 always: the tether's attachment at the end, an episode that terminates."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.ones((*np.shape(observation)[:-1], 1), dtype=np.float32), state


def _specs():
    """Short episodes: random ones that truncate, stress ones, and recorded ones far off that terminate."""
    specs = [replace(s, env_kwargs=SHORT) for s in suite_episodes("nominal", 0, 3)]
    specs += [replace(s, env_kwargs=SHORT, index=10 + s.index) for s in suite_episodes("stress", 0, 3)]
    specs += [EpisodeSpec("nominal", 20 + i, SHORT, 100 + i, {"altitude_offset_km": 30.0}, True) for i in range(2)]
    return specs


def _fields(result):
    return {**result.row(), "series": result.series}


def _same(a, b):
    """Whether two results are equal, NaN equal to NaN."""
    a, b = _fields(a), _fields(b)
    assert a.keys() == b.keys()
    for key in a:
        x, y = a[key], b[key]
        if isinstance(x, float) and math.isnan(x):
            assert isinstance(y, float) and math.isnan(y), key
        else:
            assert x == y, (key, x, y)


def _close(a, b, rtol):
    a, b = _fields(a), _fields(b)
    assert a.keys() == b.keys()
    for key in a:
        x, y = a[key], b[key]
        if isinstance(x, float) and not isinstance(x, bool):
            assert x == pytest.approx(y, rel=rtol, abs=1e-9, nan_ok=True), key
        elif key == "series" and x is not None:
            for name in x:
                scale = np.max(np.abs(y[name]))  # relative to the series' range: some values cross zero
                np.testing.assert_allclose(x[name], y[name], rtol=rtol, atol=rtol * scale, err_msg=name)
        else:
            assert x == y, key


def _agent(name, runs):
    env = gym.make("AtmoTether-v0", **SHORT)
    return make_agent(name if name == "lqr" else f"mine={runs[name]}", env)


def test_lqr_batched_equals_run_episode_exactly():
    env = gym.make("AtmoTether-v0", **SHORT)
    specs = _specs()
    ends = []
    for agent in (make_agent("lqr", env), Saturating()):
        single = [run_episode(env, agent, spec) for spec in specs]
        batched = run_episodes(SHORT, agent, specs)
        assert [r.episode for r in batched] == [s.index for s in specs]
        for a, b in zip(single, batched, strict=True):
            _same(a, b)
        ends += [(r.steps, r.termination) for r in batched]
        assert len(batched[-1].series["lambda"]) == batched[-1].steps + 1  # recorded like run_episode
    assert (300, "") in ends and any(0 < steps < 300 and why for steps, why in ends)  # truncated, terminated


@pytest.mark.parametrize("name", ["ppo", "ppo_residual"])
def test_learned_batched_equals_run_episode(runs, name):
    # run_episode asks the policy for one observation at a time, the batch for BATCH_SIZE: PyTorch's linear
    # layers round a few float32 actions differently (one ulp) for a single row, so the trajectories agree to
    # the accumulated rounding, not bit for bit. How each episode ends agrees exactly.
    agent = _agent(name, runs)
    env = gym.make("AtmoTether-v0", **SHORT)
    specs = _specs()
    single = [run_episode(env, agent, spec) for spec in specs]
    batched = run_episodes(SHORT, agent, specs)
    for a, b in zip(single, batched, strict=True):
        _close(a, b, rtol=1e-4)
    assert {r.steps for r in single} >= {300}  # some truncate at the limit


@pytest.mark.parametrize("name", ["lqr", "ppo", "ppo_residual"])
def test_an_episode_does_not_depend_on_the_rest_of_its_batch(runs, name):
    agent = _agent(name, runs)
    specs = _specs()
    many = run_episodes(SHORT, agent, specs)
    for i, spec in enumerate(specs):
        _same(run_episodes(SHORT, agent, [spec])[0], many[i])
    # The same episodes in another order, and several blocks of a smaller size than the padding.
    reordered = run_episodes(SHORT, agent, specs[::-1])[::-1]
    for a, b in zip(many, reordered, strict=True):
        _same(a, b)


def test_recurrent_agents_run_episode_by_episode(tmp_path):
    run = _train(tmp_path, "ppo_lstm", {"n_steps": 16, "batch_size": 32})
    env = gym.make("AtmoTether-v0", **SHORT)
    agent = make_agent(f"mine={run}", env)
    assert is_recurrent(agent) and not is_recurrent(make_agent("lqr", env))
    specs = _specs()[:2]
    for a, b in zip([run_episode(env, agent, s) for s in specs], run_episodes(SHORT, agent, specs), strict=True):
        _same(a, b)


def test_chunks_do_not_depend_on_workers():
    one = plan_evaluation(["lqr"], ["nominal", "orbit"], n_episodes=60, workers=1, anchors=False)
    four = replace(one, workers=4)
    assert _tasks(one) == _tasks(four)
    sizes = [len(specs) for _, specs in _tasks(one)]
    assert max(sizes) == BATCH_SIZE and sum(sizes) == len(one.specs)
