"""The LQR reference agent and the evaluation harness."""

import json

import gymnasium as gym
import numpy as np
import pytest

from agents import make_agent
from agents.controllers.lqr import LQRAgent
from agents.errors import UserError
from agents.workbench.evaluation import EpisodeResult, aggregate
from agents.workbench.report import METRICS
from agents.workbench.suites import suite_episodes
from scripts import evaluate
from tests.helpers import record_commit_order


@pytest.mark.parametrize("scenario", ["paper-fig10", "paper-fig11"])
def test_lqr_recovers_the_paper_scenarios(scenario):
    env = gym.make("AtmoTether-v0", scenario=scenario)
    agent = LQRAgent(env)
    obs, _ = env.reset(seed=0)
    errors = []
    while True:
        obs, _, terminated, truncated, info = env.step(agent.predict(obs)[0])
        errors.append(info["altitude_error_km"])
        if terminated or truncated:
            break
    assert truncated and not terminated
    assert np.max(np.abs(errors[-200:])) < 1.0


def test_lqr_design_is_stable_on_the_linear_sampled_model():
    agent = LQRAgent(gym.make("AtmoTether-v0"))
    assert np.max(np.abs(agent.design.closed_loop_eigenvalues)) < 1.0


def test_predict_interface_single_and_batched():
    env = gym.make("AtmoTether-v0")
    agent = LQRAgent(env)
    obs, _ = env.reset(seed=0)
    action, state = agent.predict(obs, state=None, episode_start=np.array([True]), deterministic=True)
    assert action.shape == (1,) and action.dtype == np.float32 and state is None
    batch, _ = agent.predict(np.stack([obs, obs, obs]))
    assert batch.shape == (3, 1) and np.allclose(batch, action)
    assert env.action_space.contains(action)


def test_lqr_needs_the_tether_env():
    with pytest.raises(ValueError, match="AtmoTether-v0"):
        LQRAgent(gym.make("CartPole-v1"))


def test_unavailable_agents_say_so(monkeypatch, tmp_path):
    import agents

    monkeypatch.setattr(agents.controllers.registry, "MODELS_DIR", tmp_path)
    env = gym.make("AtmoTether-v0")
    with pytest.raises(FileNotFoundError, match="no trained model is shipped"):
        make_agent("ppo", env)
    with pytest.raises(ValueError, match="agent = 'dqn'"):
        make_agent("dqn", env)


def test_suites_are_deterministic_and_paired():
    a = suite_episodes("stress", seed=3, n_episodes=5)
    b = suite_episodes("stress", seed=3, n_episodes=5)
    c = suite_episodes("stress", seed=4, n_episodes=5)
    assert a == b and a != c
    assert all(0.0 <= s.options["bulge_amplitude"] <= 0.4 for s in a)
    assert [s.seed for s in suite_episodes("nominal", 3, 5)] != [s.seed for s in a]
    with pytest.raises(ValueError, match="suite = 'hard'"):
        suite_episodes("hard", 0)


def test_aggregate_metrics():
    episodes = [
        EpisodeResult(
            suite="nominal",
            episode=i,
            seed=i,
            episode_return=r,
            steps=10,
            terminated=bool(term),
            termination=term,
            success=s,
            rms_altitude_error_km=1.0,
            max_altitude_error_km=m,
            settling_time_s=t,
            lambda_squared_integral=2.0,
            saturation_fraction=0.1,
            initial_altitude_error_km=1.0,
            residual_altitude_oscillation_km=float("nan"),
            scenario="",
            bulge_apex_longitude_rad=float("nan"),
        )
        for i, (r, s, m, t, term) in enumerate(
            ((10.0, True, 3.0, 100.0, ""), (20.0, False, 5.0, float("nan"), "slack_tether"))
        )
    ]
    agg = aggregate(episodes)
    assert agg["mean_return"] == 15.0 and agg["success_rate"] == 0.5 and agg["max_altitude_error_km"] == 5.0
    assert agg["settling_time_s"] == 100.0 and agg["settled_fraction"] == 0.5
    lo, hi = agg["mean_return_ci95"]
    assert lo < 15.0 < hi
    assert agg["terminations"] == {"slack_tether": 1}


def test_evaluate_paper_suite_end_to_end(tmp_path, monkeypatch, capsys):
    from agents.workbench import runner

    events = record_commit_order(monkeypatch, runner, "run_evaluation")
    argv = ["--agents", "lqr", "--suite", "paper", "--out", str(tmp_path), "--workers", "1", "--no-progress"]
    results = evaluate.main(argv)
    assert "episodes:" not in capsys.readouterr().err  # the progress bar's label
    lqr = results["paper"]["lqr"]
    for metric in METRICS:
        assert metric in lqr
    assert lqr["success_rate"] == 1.0
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["paper"]["lqr"]["mean_return"] == pytest.approx(lqr["mean_return"])
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["seed"] == 0 and "numpy" in run["versions"]
    assert events[:2] == ["commit", "work"] and run["git_commit"] == "commit 1"  # the code the episodes ran
    for name in run["figures"]:
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "episodes.csv").read_text().count("\n") == 5  # the LQR and the trim baseline
    assert "| success_rate | 1 | 0 |" in (tmp_path / "results.md").read_text()


def test_evaluate_is_deterministic_across_worker_counts(tmp_path):
    one = evaluate.main(["--suite", "nominal", "--episodes", "4", "--out", str(tmp_path / "a"), "--workers", "1"])
    two = evaluate.main(["--suite", "nominal", "--episodes", "4", "--out", str(tmp_path / "b"), "--workers", "2"])
    assert json.dumps(one, sort_keys=True) == json.dumps(two, sort_keys=True)


def test_evaluate_rejects_unknown_agents(tmp_path):
    with pytest.raises(UserError, match="agent = 'dqn' is not one of"):
        evaluate.main(["--agents", "lqr,dqn", "--out", str(tmp_path / "out")])
    assert not (tmp_path / "out").exists()
