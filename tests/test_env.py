"""AtmoTether-v0 as a Gymnasium environment."""

import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import tether_env
from agents.lqr import LQRAgent
from tether_env.envs.atmotether import AtmoTetherEnv


@pytest.fixture
def env():
    e = gym.make("AtmoTether-v0")
    yield e
    e.close()


def test_gymnasium_checker_with_warnings_as_errors():
    env = gym.make("AtmoTether-v0", render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    env.close()


def test_stable_baselines3_checker():
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    sb3_check_env(AtmoTetherEnv(), warn=True)


def test_registration_is_idempotent_and_module_qualified():
    import importlib

    importlib.reload(tether_env)
    env = gym.make("tether_env:AtmoTether-v0")
    assert isinstance(env.unwrapped, AtmoTetherEnv)
    env.close()


def _rollout(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(np.array([a], np.float32))
        out.append(np.concatenate([obs, [reward, info["tension_N"]]]))
        if terminated or truncated:
            break
    return out


def test_same_seed_and_actions_give_identical_trajectories():
    actions = np.random.default_rng(1).uniform(0.3, 0.7, size=200)
    a = _rollout(gym.make("AtmoTether-v0"), 7, actions)
    b = _rollout(gym.make("AtmoTether-v0"), 7, actions)
    c = _rollout(gym.make("AtmoTether-v0"), 8, actions)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0], c[0])


def test_observation_is_float32_in_space_and_decodes_the_state(env):
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    dx = AtmoTetherEnv.state_deviation(obs)
    assert dx[0] / 1e3 == pytest.approx(info["altitude_error_km"], rel=1e-6)
    assert obs[9] == pytest.approx(0.5)  # the previous lambda: the equilibrium's at reset


def test_truncation_at_the_time_limit():
    env = gym.make("AtmoTether-v0", scenario="paper-fig10", episode_duration_s=5.0)
    agent = LQRAgent(env)
    obs, _ = env.reset(seed=0)
    for step in range(1, 11):
        obs, _, terminated, truncated, info = env.step(agent.predict(obs)[0])
        assert not terminated
        assert truncated == (step == 10)
    assert info["time_s"] == pytest.approx(5.0)


@pytest.mark.parametrize(("action", "reason"), [(-1.0, "slack_tether"), (0.0, "altitude_error")])
def test_termination_names_its_reason(action, reason):
    env = gym.make("AtmoTether-v0", scenario="paper-fig10")
    env.reset(seed=0)
    for _ in range(3000):
        _, _, terminated, truncated, info = env.step(np.array([action], np.float32))
        if terminated or truncated:
            break
    assert terminated and info["termination"] == reason


def test_altitude_bound_is_the_documented_keyword():
    env = gym.make("AtmoTether-v0", scenario="paper-fig10", max_altitude_error_km=5.0)
    env.reset(seed=0)
    _, _, terminated, _, info = env.step(np.array([0.5], np.float32))
    assert terminated and info["termination"] == "altitude_error"


def test_info_has_physical_quantities(env):
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([0.5], np.float32))
    for key in ("time_s", "altitude_km", "altitude_error_km", "lambda_applied", "tension_N", "dynamic_pressure_Pa"):
        assert np.isfinite(info[key]), key
    assert 50.0 < info["altitude_km"] < 100.0 and info["dynamic_pressure_Pa"] > 1.0


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_actions_raise(env, bad):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="must be finite"):
        env.step(np.array([bad], np.float32))


def test_out_of_range_actions_saturate_and_bad_shapes_raise(env):
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([3.0], np.float32))
    assert info["lambda_applied"] == 1.0
    with pytest.raises(ValueError, match="one value"):
        env.step(np.array([0.1, 0.2], np.float32))


@pytest.mark.parametrize("offset_km", [-30.0, 30.0])
def test_every_allowed_offset_starts(offset_km):
    """At +30 km on the bulge's thin side no pitch balance exists: the plate starts untrimmed, no error."""
    env = gym.make("AtmoTether-v0", bulge_amplitude=0.9, bulge_apex_longitude_rad=math.pi)
    obs, info = env.reset(seed=0, options={"altitude_offset_km": offset_km})
    assert np.all(np.isfinite(obs)) and info["altitude_error_km"] == pytest.approx(offset_km)


def test_rate_limit():
    env = gym.make("AtmoTether-v0", action_rate_limit_per_s=0.1)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1.0], np.float32))
    assert info["lambda_applied"] == pytest.approx(0.55)


@pytest.mark.parametrize(
    ("kwargs", "pattern", "error"),
    [
        ({"tether_lenght_km": 300.0}, "unknown keyword.*tether_lenght_km", TypeError),
        ({"tether_length_km": -5.0}, r"tether_length_km = -5.0 is outside the allowed range \[250, 340\]", ValueError),
        ({"control_period_s": 0.0}, "control_period_s = 0.0", ValueError),
        ({"substeps": 2.5}, "substeps = 2.5", ValueError),
        ({"scenario": "fig12"}, "scenario = 'fig12'", ValueError),
        ({"scenario": "paper-fig11", "bulge_amplitude": 0.1}, r"fixes \['bulge_amplitude'\]", ValueError),
        ({"plant_overrides": {"rcp": 4.0}}, "unknown model parameter 'rcp'", ValueError),
        ({"plant_overrides": {"I_p": -1.0}}, "I_p = -1.0", ValueError),
    ],
)
def test_bad_keywords_name_themselves(kwargs, pattern, error):
    with pytest.raises(error, match=pattern):
        gym.make("AtmoTether-v0", **kwargs)


def test_bad_render_mode():
    with pytest.warns(UserWarning, match="render_mode"), pytest.raises(ValueError, match="render_mode = 'ascii'"):
        gym.make("AtmoTether-v0", render_mode="ascii")


def test_reset_options(env):
    _, info = env.reset(seed=0, options={"altitude_offset_km": -3.0, "bulge_amplitude": 0.0})
    assert info["altitude_error_km"] == pytest.approx(-3.0)
    assert info["bulge_amplitude"] == 0.0
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(seed=0, options={"offset": 1.0})
    with pytest.raises(ValueError, match=r"altitude_offset_km = 45\.0"):
        env.reset(seed=0, options={"altitude_offset_km": 45.0})


def test_pickling_mid_episode_continues_identically(env):
    env.reset(seed=4)
    for _ in range(20):
        env.step(np.array([0.6], np.float32))
    clone = pickle.loads(pickle.dumps(env))
    a = env.step(np.array([0.4], np.float32))
    b = clone.step(np.array([0.4], np.float32))
    assert np.array_equal(a[0], b[0]) and a[1] == b[1]


def test_close_twice():
    env = gym.make("AtmoTether-v0", render_mode="rgb_array")
    env.reset(seed=0)
    env.render()
    env.close()
    env.close()


def test_render_rgb_array_frame():
    env = gym.make("AtmoTether-v0", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.array([0.5], np.float32))
    frame = env.render()
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8
    assert frame.std() > 5  # something is drawn
    env.close()


def test_render_human_runs_headless():
    env = gym.make("AtmoTether-v0", render_mode="human")
    env.reset(seed=0)
    env.step(np.array([0.5], np.float32))
    assert env.render() is None
    env.close()


def test_a_better_controller_earns_a_higher_return():
    """The reward ranks like the metrics: the LQR beats holding lambda at its trim value."""
    env = gym.make("AtmoTether-v0")
    agent = LQRAgent(env)
    returns = {}
    for name, policy in (("lqr", lambda o: agent.predict(o)[0]), ("trim", lambda o: np.array([0.5], np.float32))):
        obs, _ = env.reset(seed=11)
        total = 0.0
        while True:
            obs, r, terminated, truncated, _ = env.step(policy(obs))
            total += r
            if terminated or truncated:
                break
        returns[name] = total
    assert returns["lqr"] > returns["trim"] + 100.0


def test_default_substep_is_the_verified_rk4_step():
    """The conservation tests run RK4 at RK4_SUBSTEP_S: the environment must integrate at that step."""
    from tether_env.physics.model import RK4_SUBSTEP_S

    assert AtmoTetherEnv().task.substep_s == pytest.approx(RK4_SUBSTEP_S)
