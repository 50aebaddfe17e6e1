"""Training from the zoo-format configs: validation, tiny runs, determinism, resume, save/load/predict."""

import copy
import csv
import json

import numpy as np
import pytest
import yaml

from agents.config import load_config, parse_config
from agents.sb3 import SB3Agent
from scripts import train

ENV = "AtmoTether-v0"


def _raw(algorithm: str) -> dict:
    return yaml.safe_load(open(f"configs/{algorithm}.yaml"))


def _tiny_config(tmp_path, algorithm: str, **changes) -> str:
    raw = _raw(algorithm)
    raw[ENV].update(changes)
    path = tmp_path / f"{algorithm}.yaml"
    path.write_text(yaml.safe_dump(raw))
    return str(path)


TINY = {
    "ppo": {"n_envs": 4, "n_steps": 128, "batch_size": 256, "n_epochs": 2, "env_kwargs": {"episode_duration_s": 100.0}},
    "sac": {
        "n_envs": 2,
        "learning_starts": 200,
        "buffer_size": 5000,
        "batch_size": 64,
        "env_kwargs": {"episode_duration_s": 100.0},
    },
}


def _train(tmp_path, algorithm: str, out: str = "runs", timesteps: int = 1024, seed: int = 0):
    cfg = _tiny_config(tmp_path, algorithm, **TINY[algorithm])
    return train.main(
        [
            "--config",
            cfg,
            "--out",
            str(tmp_path / out),
            "--timesteps",
            str(timesteps),
            "--seed",
            str(seed),
            "--eval-freq",
            "512",
            "--eval-episodes",
            "2",
            "--checkpoint-freq",
            "512",
            "--no-progress",
        ]
    )


@pytest.mark.parametrize("algorithm", ["ppo", "sac"])
def test_shipped_configs_validate(algorithm):
    cfg = load_config(f"configs/{algorithm}.yaml")
    assert cfg.algorithm == algorithm and cfg.n_timesteps > 0
    assert callable(cfg.algorithm_kwargs()["learning_rate"])  # lin_ schedule resolved


@pytest.mark.parametrize(
    ("change", "pattern"),
    [
        ({"n_stepz": 128}, r"unknown key\(s\) \['n_stepz'\]"),
        ({"policy_kwargs": "dict(net_arch=[64])"}, "must be a mapping"),
        ({"policy_kwargs": {"activation_fn": "swish"}}, "activation_fn = 'swish'"),
        ({"policy_kwargs": {"features": 3}}, r"unknown policy_kwargs key\(s\) \['features'\]"),
        ({"learning_rate": "cos_3e-4"}, "learning_rate = 'cos_3e-4'"),
        ({"learning_rate": "lin_x"}, "'lin_' must be followed by a number"),
        ({"seed": 3}, "set by the training script"),
        ({"env_kwargs": {"tether_len": 3}}, "env_kwargs: .*unknown keyword"),
        ({"env_kwargs": {"tether_length_km": 10.0}}, "tether_length_km = 10.0"),
        ({"normalize": {"norm_obsv": True}}, r"unknown normalize key\(s\)"),
        ({"n_envs": 0}, "n_envs = 0"),
        ({"policy": "CnnPolicy"}, "policy = 'CnnPolicy'"),
    ],
)
def test_config_errors_name_the_key(change, pattern):
    raw = _raw("ppo")
    raw[ENV].update(change)
    with pytest.raises(ValueError, match=pattern):
        parse_config(raw, "ppo")


def test_config_needs_the_env_id_at_the_top():
    with pytest.raises(ValueError, match="must map exactly 'AtmoTether-v0'"):
        parse_config({"CartPole-v1": {}}, "ppo")


@pytest.mark.parametrize("algorithm", ["ppo", "sac"])
def test_tiny_training_run_saves_loads_and_predicts(tmp_path, algorithm):
    run = _train(tmp_path, algorithm)
    for name in ("model.zip", "vecnormalize.pkl", "config.yaml", "run.json", "learning_curve.csv"):
        assert (run / name).exists(), name
    info = json.loads((run / "run.json").read_text())
    assert info["seed"] == 0 and info["algorithm"] == algorithm and "git_commit" in info and info["wall_s"] > 0
    assert (run / "checkpoints" / "latest.json").exists()
    assert any((run / "tb").iterdir())
    agent = SB3Agent(run)
    from tether_env.envs.sb3 import AtmoTetherSB3VecEnv

    venv = AtmoTetherSB3VecEnv(3)
    obs = venv.reset()
    action, _ = agent.predict(obs)
    assert action.shape == (3, 1) and np.all(np.abs(action) <= 1.0)
    direct, _ = agent.model.predict(agent.normalize(obs), deterministic=True)
    assert np.array_equal(action, direct)


def _curve(run):
    with (run / "learning_curve.csv").open() as fh:
        return [(r["timesteps"], r["mean_eval_return"]) for r in csv.DictReader(fh)]


def test_same_seed_same_learning_curve(tmp_path):
    a = _train(tmp_path, "ppo", out="a")
    b = _train(tmp_path, "ppo", out="b")
    c = _train(tmp_path, "ppo", out="c", seed=1)
    assert _curve(a) == _curve(b) and len(_curve(a)) >= 2
    assert _curve(a) != _curve(c)


def test_resume_continues_from_the_last_checkpoint(tmp_path):
    run = _train(tmp_path, "ppo")
    done = json.loads((run / "run.json").read_text())["timesteps_done"]
    raw = yaml.safe_load((run / "config.yaml").read_text())
    raw[ENV]["n_timesteps"] = 2 * done
    (run / "config.yaml").write_text(yaml.safe_dump(raw))
    train.main(["--resume", str(run), "--eval-freq", "512", "--eval-episodes", "2", "--no-progress"])
    assert json.loads((run / "run.json").read_text())["timesteps_done"] >= 2 * done
    steps = [int(t) for t, _ in _curve(run)]
    assert steps == sorted(steps) and steps[-1] >= 2 * done


def test_existing_run_is_not_overwritten(tmp_path):
    _train(tmp_path, "ppo")
    with pytest.raises(SystemExit):
        _train(tmp_path, "ppo")


def test_config_saved_in_the_run_is_the_resolved_one(tmp_path):
    run = _train(tmp_path, "ppo", timesteps=777)
    saved = yaml.safe_load((run / "config.yaml").read_text())
    expected = copy.deepcopy(_raw("ppo"))
    expected[ENV].update(TINY["ppo"], n_timesteps=777)
    assert saved == expected


def test_ship_and_compare_a_trained_policy(tmp_path, monkeypatch):
    import agents
    from agents import make_agent
    from scripts import compare, ship

    monkeypatch.setattr(agents, "MODELS_DIR", tmp_path / "models")
    run = _train(tmp_path, "ppo")
    ship.main([str(run)])
    import gymnasium as gym

    env = gym.make(ENV)
    agent = make_agent("ppo", env)
    obs, _ = env.reset(seed=0)
    assert env.action_space.contains(agent.predict(obs)[0])
    report = compare.main(["--out", str(tmp_path / "cmp"), "--agents", "ppo", "--lqr-episodes", "2"])
    assert len(report["gains"]["ppo"]["K"]) == 7 and len(report["gains"]["ppo"]["closed_loop_eigenvalues"]) <= 8
    assert report["gains"]["lqr"]["closed_loop_stable"]
    assert (tmp_path / "cmp" / "learning_curves.png").exists()


def test_ship_chooses_among_seeds_by_their_last_training_evaluations(tmp_path, monkeypatch):
    import agents
    from scripts import ship

    monkeypatch.setattr(agents, "MODELS_DIR", tmp_path / "models")
    runs = [_train(tmp_path, "ppo", seed=seed) for seed in (0, 1)]
    scores = [ship.validation_score(run, 2) for run in runs]
    target = ship.main([*map(str, runs), "--last", "2"])
    best = runs[int(np.argmax(scores))]
    assert (target / "run.json").read_text() == (best / "run.json").read_text()
    with pytest.raises(SystemExit):
        ship.main([str(runs[0]), str(_train(tmp_path, "sac"))])  # one algorithm at a time


def test_evaluate_a_run_directory_beside_the_lqr(tmp_path):
    from scripts import evaluate

    run = _train(tmp_path, "ppo")
    out = tmp_path / "eval"
    argv = ["--agents", f"lqr,mine={run}", "--suite", "nominal", "--episodes", "2", "--workers", "1", "--out"]
    results = evaluate.main([*argv, str(out)])
    assert set(results["nominal"]) == {"lqr", "mine"}
    assert "paired_return_difference_vs_lqr" in results["nominal"]["mine"]
    with pytest.raises(SystemExit):
        evaluate.main(["--agents", f"ppo={run}", "--out", str(out)])  # a label must not hide a shipped agent


@pytest.mark.parametrize("name", ["ppo", "sac"])
def test_shipped_models_load_and_act(name):
    import gymnasium as gym

    import agents
    from agents import make_agent

    folder = agents.MODELS_DIR / name
    for file in ("model.zip", "vecnormalize.pkl", "config.yaml", "run.json", "learning_curve.csv"):
        assert (folder / file).exists(), file
    env = gym.make(ENV)
    agent = make_agent(name, env)
    obs, _ = env.reset(seed=0)
    actions = []
    for _ in range(20):
        action, _ = agent.predict(obs)
        assert env.action_space.contains(action)
        actions.append(float(action[0]))
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset()
    assert np.std(actions) > 0.0  # it reacts to what it observes
    shipped = yaml.safe_load((folder / "config.yaml").read_text())
    assert shipped == _raw(name)  # the shipped model was trained from configs/<name>.yaml as it is


def test_altitude_potential_is_validated():
    raw = _raw("ppo")
    raw[ENV]["altitude_potential"] = -1.0
    with pytest.raises(ValueError, match=r"altitude_potential = -1.0 is outside the allowed range"):
        parse_config(raw, "ppo")
    raw[ENV]["altitude_potential"] = "100"
    with pytest.raises(ValueError, match="altitude_potential = '100' must be a number"):
        parse_config(raw, "ppo")


@pytest.mark.parametrize("weight", [0.0, 50.0])
def test_shaping_adds_a_telescoping_potential(weight):
    """With gamma = 1 the shaped minus the task's rewards of an episode sum to Phi(s_T) - Phi(s_0) when the
    time limit cuts it and to -Phi(s_0) when it terminates: the shaping cannot change which policy is best."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    from agents.shaping import PotentialShaping
    from tether_env.envs.sb3 import AtmoTetherSB3VecEnv

    class Recorder(VecEnvWrapper):
        def reset(self):
            return self.venv.reset()

        def step_wait(self):
            obs, self.rewards, dones, infos = self.venv.step_wait()
            return obs, self.rewards.copy(), dones, infos

    n = 6
    base = Recorder(
        AtmoTetherSB3VecEnv(n, episode_duration_s=20.0, altitude_offset_km=30.0, max_altitude_error_km=25.0)
    )
    venv = PotentialShaping(base, weight, weight, gamma=1.0, max_error_km=25.0)
    venv.seed(3)
    obs = venv.reset()
    start = venv.potential(obs)
    added = np.zeros(n)
    rng = np.random.default_rng(0)
    ended = {"truncated": 0, "terminated": 0}
    for _ in range(200):
        venv.step_async(rng.uniform(0.45, 0.55, size=(n, 1)).astype(np.float32))
        obs, shaped, dones, infos = venv.step_wait()
        added += shaped.astype(np.float64) - base.rewards
        for i in np.flatnonzero(dones):
            truncated = infos[i]["TimeLimit.truncated"]
            end = venv.potential(infos[i]["terminal_observation"][None])[0] if truncated else 0.0
            np.testing.assert_allclose(added[i], end - start[i], atol=1e-3 * max(weight, 1.0))
            ended["truncated" if truncated else "terminated"] += 1
            added[i], start[i] = 0.0, venv.potential(obs[i][None])[0]
    assert ended["truncated"] > 0 and ended["terminated"] > 0
    if weight == 0.0:
        assert np.all(added == 0.0)


def test_sb3_agent_applies_the_slew_limit_it_was_trained_with(tmp_path):
    import shutil

    run = _train(tmp_path, "ppo")
    limited = tmp_path / "limited"
    shutil.copytree(run, limited)
    raw = yaml.safe_load((limited / "config.yaml").read_text())
    raw[ENV]["env_kwargs"] = {"action_rate_limit_per_s": 0.02}
    (limited / "config.yaml").write_text(yaml.safe_dump(raw))
    free, slewed = SB3Agent(run), SB3Agent(limited)
    assert free.max_step is None and slewed.max_step == pytest.approx(0.01)
    obs = np.zeros((64, 10), dtype=np.float32)
    obs[:, 0] = np.linspace(-5, 5, 64)  # altitude errors from -50 to +50 km
    obs[:, 9] = 0.5
    a_free, _ = free.predict(obs)
    a_slewed, _ = slewed.predict(obs)
    assert np.all(np.abs(a_slewed - 0.5) <= 0.01 + 1e-6)
    np.testing.assert_allclose(a_slewed, np.clip(a_free, 0.49, 0.51), atol=1e-6)
