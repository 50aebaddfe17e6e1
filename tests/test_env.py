"""AtmoTether-v0 as a Gymnasium environment."""

import math
import pickle
import tracemalloc
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env

import tether_env
from agents.controllers.lqr import LQRAgent
from tether_env.envs import atmotether
from tether_env.envs.atmotether import RENDER_HISTORY_STEPS, AtmoTetherEnv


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
        ({"tether_lenght_km": 300.0}, "unexpected keyword argument 'tether_lenght_km'", TypeError),
        ({"tether_length_km": -5.0}, r"tether_length_km = -5.0 is outside the allowed range \[250, 340\]", ValueError),
        ({"control_period_s": 0.0}, "control_period_s = 0.0", ValueError),
        ({"substeps": 2.5}, "substeps = 2.5", ValueError),
        ({"scenario": "fig12"}, "scenario = 'fig12'", ValueError),
        ({"scenario": "paper-fig11", "bulge_amplitude": 0.1}, r"fixes \['bulge_amplitude'\]", ValueError),
        ({"plant_overrides": {"rcp": 4.0}}, "unknown model parameter 'rcp'", ValueError),
        ({"plant_overrides": {"I_p": -1.0}}, "I_p = -1.0", ValueError),
        (
            {"density_scale_range": (1.3, 0.7)},
            r"density_scale_range = \(1.3, 0.7\): the low end exceeds the high end",
            ValueError,
        ),
        (
            {"density_scale_range": [0.2, 1.0]},
            r"density_scale_range low end = 0.2 is outside the allowed range \[0.5, 1.5\]",
            ValueError,
        ),
        (
            {"bulge_amplitude_range": [0.0, 1.0]},
            r"bulge_amplitude_range high end = 1.0 is outside the allowed range \[0, 0.9\]",
            ValueError,
        ),
        ({"r_cp_scale_range": 1.1}, r"r_cp_scale_range = 1.1 must be a range \[low, high\]", ValueError),
        ({"I_p_scale_range": [0.9, 1.0, 1.1]}, r"I_p_scale_range = \[0.9, 1.0, 1.1\] must be a range", ValueError),
        ({"I_p_scale_range": ["0.9", 1.1]}, r"I_p_scale_range low end = '0.9' is not a number", ValueError),
        ({"density_scale_range": [0.9, math.nan]}, r"density_scale_range high end = nan", ValueError),
        ({"bulge_amplitude_range": [0.0, 0.4], "bulge_amplitude": 0.1}, "do not pass it with", ValueError),
        ({"bulge_amplitude_range": [0.0, 0.4], "scenario": "paper-fig11"}, "do not pass it with", ValueError),
        (
            {"density_scale_range": [0.8, 1.2], "plant_overrides": {"density_scale": 1.1}},
            r"plant_overrides\['density_scale'\] and density_scale_range both set density_scale",
            ValueError,
        ),
        ({"untrimmed_start_probability": 1.5}, r"untrimmed_start_probability = 1.5 is outside .*\[0, 1\]", ValueError),
        ({"held_thrust_probability": -0.1}, r"held_thrust_probability = -0.1 is outside", ValueError),
        ({"held_thrust_probability": 0.5, "thrust_law": "held"}, "needs thrust_law = 'bulge_tracking'", ValueError),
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


# ---------------------------------------------------------------------- call order


def test_step_before_reset_raises_wrapped_or_not():
    with pytest.raises(ResetNeeded, match=r"reset\(\)"):
        AtmoTetherEnv().step(np.array([0.5], np.float32))
    with pytest.raises(ResetNeeded):
        gym.make("AtmoTether-v0").step(np.array([0.5], np.float32))
    with pytest.raises(ResetNeeded, match=r"call reset\(\) before render\(\)"):
        AtmoTetherEnv(render_mode="rgb_array").render()


def test_step_after_termination_raises_until_reset():
    env = AtmoTetherEnv(scenario="paper-fig10")
    env.reset(seed=0)
    _, _, terminated, _, info = env.step(np.array([-1.0], np.float32))
    assert terminated and info["termination"] == "slack_tether"
    with pytest.raises(ResetNeeded, match=r"terminated \(slack_tether\); call reset\(\) before step\(\)"):
        env.step(np.array([0.5], np.float32))
    env.reset(seed=0)
    assert not env.step(np.array([0.5], np.float32))[2]


def test_step_after_truncation_raises_until_reset():
    env = AtmoTetherEnv(scenario="paper-fig10", episode_duration_s=1.0)
    env.reset(seed=0)
    assert not env.step(np.array([0.5], np.float32))[3]
    assert env.step(np.array([0.5], np.float32))[3]
    with pytest.raises(ResetNeeded, match=r"truncated at its time limit \(1 s\)"):
        env.step(np.array([0.5], np.float32))
    env.reset()
    env.step(np.array([0.5], np.float32))


def test_a_failed_reset_leaves_the_env_needing_one():
    env = AtmoTetherEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="altitude_offset_km"):
        env.reset(options={"altitude_offset_km": 99.0})
    with pytest.raises(ResetNeeded, match="last reset"):
        env.step(np.array([0.5], np.float32))


# ---------------------------------------------------------------------- numbers must be real numbers


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"lambda_eq": "0.5"}, r"lambda_eq = '0.5' is not a number \(str\); allowed range \(-1, 1\)"),
        ({"tether_length_km": "300"}, r"tether_length_km = '300' is not a number \(str\); allowed range \[250, 340\]"),
        ({"max_altitude_error_km": b"40"}, r"max_altitude_error_km = b'40' is not a number \(bytes\)"),
        ({"control_period_s": True}, r"control_period_s = True is not a number \(bool\)"),
        ({"episode_duration_s": "100"}, r"episode_duration_s = '100' is not a number"),
        ({"bulge_amplitude": "0.1"}, r"bulge_amplitude = '0.1' is not a number"),
        ({"action_rate_limit_per_s": "0.1"}, r"action_rate_limit_per_s = '0.1' is not a number"),
        ({"plant_overrides": {"r_cp": "4.0"}}, r"r_cp = '4.0' is not a number"),
        ({"scenario": {}}, r"scenario = \{\} is not one of"),
        ({"thrust_law": ["held"]}, r"thrust_law = \['held'\] is not one of"),
    ],
)
def test_keywords_must_be_real_numbers_not_strings_or_bools(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        AtmoTetherEnv(**kwargs)


def test_numpy_scalars_are_numbers():
    env = AtmoTetherEnv(lambda_eq=np.float32(0.5), tether_length_km=np.int64(300), substeps=np.int32(5))
    env.reset(seed=np.int64(1), options={"altitude_offset_km": np.float64(2.0)})
    assert env.step(np.float32(0.5))[4]["lambda_applied"] == 0.5


@pytest.mark.parametrize(
    ("options", "pattern"),
    [
        ({"altitude_offset_km": "5"}, r"altitude_offset_km = '5' is not a number \(str\); allowed range \[-30, 30\]"),
        ({"bulge_amplitude": True}, r"bulge_amplitude = True is not a number"),
        ({"bulge_apex_longitude_rad": "1"}, r"bulge_apex_longitude_rad = '1' is not a number"),
        ({"plant_overrides": {"I_p": "400"}}, r"I_p = '400' is not a number"),
        ({"plant_overrides": "r_cp"}, r"options\['plant_overrides'\] = 'r_cp' must be a dict of model parameters"),
        ("abc", r"options = 'abc' \(str\) must be a dict of reset options or None; known: \['altitude_offset_km'"),
        ([("altitude_offset_km", 1.0)], r"options = \[\('altitude_offset_km', 1.0\)\] \(list\) must be a dict"),
        ({1: 2.0}, r"unknown reset option\(s\) \[1\]"),
    ],
)
def test_bad_reset_options_name_themselves(env, options, pattern):
    with pytest.raises(ValueError, match=pattern):
        env.reset(seed=0, options=options)


@pytest.mark.parametrize(
    "action", ["0.5", True, {}, None, b"1", 0.5j, [0.1, "a"], np.array([True]), [[0.1], [0.2, 0.3]]]
)
def test_actions_must_be_one_real_number(env, action):
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action .*a commanded lambda in \[-1, 1\]"):
        env.step(action)


@pytest.mark.parametrize("action", [0.5, 1, np.float64(0.5), np.array(0.5), [0.5], np.array([[0.5]]), (0.5,)])
def test_real_actions_of_one_value_are_accepted(env, action):
    env.reset(seed=0)
    assert env.step(action)[4]["lambda_applied"] == pytest.approx(min(float(np.ravel(action)[0]), 1.0))


@pytest.mark.parametrize("seed", ["3", True, -1, 3.0, [3]])
def test_seeds_must_be_non_negative_integers(seed):
    with pytest.raises(ValueError, match=r"seed = .* must be an integer in \[0, inf\) or None"):
        AtmoTetherEnv().reset(seed=seed)
    with pytest.raises(ValueError, match=r"seed = .* must be an integer in \[0, inf\) or None"):
        gym.make("AtmoTether-v0").reset(seed=seed)


def test_a_numpy_integer_seed_is_the_same_seed():
    a, _ = AtmoTetherEnv().reset(seed=np.int64(3))
    b, _ = AtmoTetherEnv().reset(seed=3)
    assert np.array_equal(a, b)


# ---------------------------------------------------------------------- plant overrides applied or rejected


@pytest.mark.parametrize(
    ("key", "value", "instead"),
    [
        ("bulge_amplitude", 0.1, "the bulge_amplitude keyword or reset option"),
        ("bulge_apex_longitude_rad", 1.0, "the bulge_apex_longitude_rad keyword or reset option"),
        ("thrust_law", "held", "the thrust_law keyword"),
    ],
)
def test_overrides_the_episode_sets_itself_are_rejected(key, value, instead):
    pattern = rf"\['{key}'\] = .* would be ignored: each episode sets {key} itself; use {instead} instead"
    with pytest.raises(ValueError, match=r"^plant_overrides" + pattern):
        AtmoTetherEnv(plant_overrides={key: value})
    env = AtmoTetherEnv()
    with pytest.raises(ValueError, match=r"^options\['plant_overrides'\]" + pattern):
        env.reset(seed=0, options={"plant_overrides": {key: value}})


def test_plant_overrides_are_applied():
    env = AtmoTetherEnv(bulge_amplitude=0.0)
    nominal = env.reset(seed=0)[1]["dynamic_pressure_Pa"]
    denser = env.reset(seed=0, options={"plant_overrides": {"density_scale": 1.5}})[1]["dynamic_pressure_Pa"]
    assert denser == pytest.approx(1.5 * nominal)
    shorter = AtmoTetherEnv(plant_overrides={"l_t": 290e3})
    assert shorter.reset(seed=0)[1]["tension_N"] != env.reset(seed=0)[1]["tension_N"]


# ---------------------------------------------------------------------- the reward's range


@pytest.mark.parametrize("lambda_eq", [-0.5, 0.0, 0.5, 0.9])
def test_rewards_lie_in_the_documented_range_for_every_lambda_eq(lambda_eq):
    env = AtmoTetherEnv(lambda_eq=lambda_eq)
    low, high = env.reward_range
    assert (low, high) == (pytest.approx(-0.1 * (1.0 + abs(lambda_eq)) ** 2), 1.0)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    rewards = []
    for _ in range(300):
        _, r, terminated, truncated, _ = env.step(rng.uniform(-1.5, 1.5, size=1).astype(np.float32))
        rewards.append(r)
        if terminated or truncated:
            env.reset()
    assert low <= min(rewards) and max(rewards) <= high
    # The far end of the range: 10 km off (the altitude term ~ 1e-22) at the farthest lambda.
    env.reset(seed=0, options={"altitude_offset_km": 10.0})
    far = -1.0 if lambda_eq >= 0 else 1.0
    assert env.step(np.array([far], np.float32))[1] == pytest.approx(low, abs=1e-9)


def test_the_old_range_was_only_true_at_lambda_eq_one_half():
    assert AtmoTetherEnv().reward_range == (pytest.approx(-0.225), 1.0)
    assert AtmoTetherEnv(lambda_eq=0.9).reward_range[0] == pytest.approx(-0.361)
    assert "-0.1 (1 + |lambda_eq|)^2" in atmotether.__doc__


# ---------------------------------------------------------------------- documentation tables


def test_info_table_lists_exactly_the_info_keys(env):
    section = atmotether.__doc__.split("## Info")[1].split("##")[0]
    rows = [line.split("|") for line in section.splitlines() if line.startswith("| ")]
    documented = {row[1].strip() for row in rows} - {"key", ""}
    flexible_only = {row[1].strip() for row in rows if "the flexible plant only" in row[3]}
    _, info = env.reset(seed=0)
    assert documented - flexible_only == set(info)
    _, info = gym.make("AtmoTether-v0", plant="flexible", tether_segments=6).reset(seed=0)
    assert documented == set(info) and flexible_only == {"tension_orbiter_N", "slack", "bow_km"}


# ---------------------------------------------------------------------- memory over long episodes


def test_memory_stays_flat_over_a_long_episode():
    """The render history is a ring buffer: over a long episode memory does not grow with the steps."""
    env = AtmoTetherEnv(scenario="paper-fig10", episode_duration_s=1e6, render_mode="rgb_array")  # 2M steps
    agent = LQRAgent(env)
    obs, _ = env.reset(seed=0)

    def run(steps):
        nonlocal obs
        for _ in range(steps):
            obs, _, terminated, truncated, info = env.step(agent.act(obs))
            assert not (terminated or truncated)
        return info

    tracemalloc.start()
    try:
        run(RENDER_HISTORY_STEPS + 1000)  # the buffer is full
        filled = tracemalloc.get_traced_memory()[0]
        info = run(5_000)
        grown = tracemalloc.get_traced_memory()[0] - filled
    finally:
        tracemalloc.stop()
    assert grown < 100_000  # bytes; the whole history kept: ~1 MB more
    history = env.unwrapped._history
    assert len(history) == RENDER_HISTORY_STEPS and history[-1] == (info["time_s"], info["altitude_error_km"])
    assert history[0][0] == pytest.approx(info["time_s"] - (RENDER_HISTORY_STEPS - 1) * 0.5)
    frame = env.render()
    assert frame.shape == (480, 640, 3)


RANDOMIZED = {
    "density_scale_range": [0.7, 1.3],
    "bulge_amplitude_range": (0.0, 0.4),
    "r_cp_scale_range": (0.85, 1.15),
    "I_p_scale_range": (0.85, 1.15),
    "untrimmed_start_probability": 0.5,
    "held_thrust_probability": 0.5,
}


def _plants(env, seeds):
    """The packed plant parameters and the episode's bulge amplitude after each reset."""
    out = []
    for seed in seeds:
        _, info = env.reset(seed=seed)
        out.append((env.unwrapped._p.copy(), info["bulge_amplitude"], env.unwrapped._x.copy()))
    return out


def test_domain_randomization_draws_each_episode_within_its_ranges():
    from tether_env.physics import core
    from tether_env.physics.model import pack_params, thrust_law_of
    from tether_env.physics.params import TetherModel
    from tether_env.physics.thrust import ThrustLaw

    env = gym.make("AtmoTether-v0", **RANDOMIZED)
    nominal = TetherModel().system
    plants = _plants(env, range(40))
    amplitudes = np.array([a for _, a, _ in plants])
    assert np.all((amplitudes >= 0.0) & (amplitudes <= 0.4)) and np.ptp(amplitudes) > 0.2
    tracks = np.array([thrust_law_of(p) == ThrustLaw.BULGE_TRACKING for p, _, _ in plants])
    assert 5 < tracks.sum() < 35  # both thrust laws occur
    # Each episode's plant is the nominal one with its density, r_cp and I_p scaled within the ranges.
    p0 = pack_params(TetherModel())
    for index, (low, high) in ((core.P_RHO0, (0.7, 1.3)), (core.P_R_CP, (0.85, 1.15)), (core.P_I_P, (0.85, 1.15))):
        ratios = np.array([p[index] / p0[index] for p, _, _ in plants])
        assert np.all((ratios >= low - 1e-12) & (ratios <= high + 1e-12)), index
        assert np.ptp(ratios) > 0.5 * (high - low), index
    assert nominal.r_cp == p0[core.P_R_CP]
    assert env.unwrapped.task.config.randomized
    # Same seed, same plant; an unrandomised task's episodes are those it always had.
    again = _plants(env, range(3))
    for (p1, a1, x1), (p2, a2, x2) in zip(plants[:3], again, strict=True):
        np.testing.assert_array_equal(p1, p2)
        assert a1 == a2
        np.testing.assert_array_equal(x1, x2)
    plain = gym.make("AtmoTether-v0")
    assert not plain.unwrapped.task.config.randomized


def test_randomization_keeps_unrandomized_episodes_and_reset_options_win():
    base = gym.make("AtmoTether-v0")
    randomized = gym.make("AtmoTether-v0", density_scale_range=(0.7, 1.3))
    _, a = base.reset(seed=7)
    _, b = randomized.reset(seed=7)
    # The starting state's draws come first, so the offset is the same; only the plant differs.
    assert a["altitude_error_km"] == b["altitude_error_km"]
    assert a["bulge_amplitude"] == b["bulge_amplitude"]
    _, c = randomized.reset(seed=7, options={"plant_overrides": {"density_scale": 1.0}})
    np.testing.assert_array_equal(randomized.unwrapped._p, base.unwrapped._p)
    assert c["altitude_error_km"] == a["altitude_error_km"]


def test_untrimmed_starts_keep_the_equilibrium_attitude():
    trimmed = gym.make("AtmoTether-v0", attitude_perturbation_rad=0.0, pitch_rate_perturbation_rad_s=0.0)
    still = {"attitude_perturbation_rad": 0.0, "pitch_rate_perturbation_rad_s": 0.0}
    untrimmed = gym.make("AtmoTether-v0", **still, untrimmed_start_probability=1.0)
    theta_eq = trimmed.unwrapped.equilibrium.x[atmotether.THETA_P]
    trimmed.reset(seed=3, options={"altitude_offset_km": 10.0})
    untrimmed.reset(seed=3, options={"altitude_offset_km": 10.0})
    assert untrimmed.unwrapped._x[atmotether.THETA_P] == theta_eq
    assert abs(trimmed.unwrapped._x[atmotether.THETA_P] - theta_eq) > 1e-3
    # Below the equilibrium an untrimmed plate would slacken the tether at once: those starts stay trimmed.
    for offset in (-20.0, -5.0):
        trimmed.reset(seed=3, options={"altitude_offset_km": offset})
        untrimmed.reset(seed=3, options={"altitude_offset_km": offset})
        np.testing.assert_array_equal(untrimmed.unwrapped._x, trimmed.unwrapped._x)

    # Untrimmed starts lose no episode before the controller can act that the trimmed ones would not lose
    # (the deepest starts of a denser plant can slacken at once either way).
    def lost_at_once(probability):
        env = gym.make("AtmoTether-v0", **{**RANDOMIZED, "untrimmed_start_probability": probability})
        lqr, lost = LQRAgent(env), set()
        for seed in range(40):
            obs, _ = env.reset(seed=seed)
            for _ in range(4):
                obs, _, terminated, _, _ = env.step(lqr.predict(obs)[0])
                if terminated:
                    lost.add(seed)
                    break
        return lost

    assert lost_at_once(1.0) == lost_at_once(0.0)


def test_randomized_vector_envs_match_the_single_env():
    from tether_env.envs.sb3 import AtmoTetherSB3VecEnv

    single = gym.make("AtmoTether-v0", **RANDOMIZED)
    venv = AtmoTetherSB3VecEnv(2, **RANDOMIZED)
    venv.seed(11)
    venv.reset()
    single.reset(seed=12)
    np.testing.assert_array_equal(venv.batch.P[1, : single.unwrapped._p.size], single.unwrapped._p)
