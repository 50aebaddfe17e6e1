"""The native vector environment, the SB3 VecEnv, and the batched core they share."""

import re

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.vector import AutoresetMode

import tether_env  # noqa: F401
from agents.controllers.lqr import LQRAgent
from tether_env.envs.sb3 import AtmoTetherSB3VecEnv
from tether_env.envs.vector import AtmoTetherVectorEnv
from tether_env.physics import core
from tether_env.physics.model import pack_params


def test_make_vec_returns_the_native_vector_env():
    venv = gym.make_vec("AtmoTether-v0", num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(venv.unwrapped, AtmoTetherVectorEnv)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert venv.observation_space.shape == (3, 10) and venv.action_space.shape == (3, 1)
    obs, infos = venv.reset(seed=0)
    assert obs.dtype == np.float32 and venv.observation_space.contains(obs)
    assert infos["altitude_error_km"].shape == (3,) and infos["_altitude_error_km"].all()


@pytest.mark.parametrize("num_envs", [2, 40])  # the serial and the parallel kernel
def test_each_sub_env_follows_the_single_env(num_envs):
    venv = gym.make_vec("AtmoTether-v0", num_envs=num_envs, bulge_amplitude=0.3)
    agent = LQRAgent(venv)
    obs, _ = venv.reset(seed=100)
    history, actions = [obs], []
    for _ in range(120):
        a = agent.predict(obs)[0] + np.float32(0.02) * np.sin(np.arange(num_envs, dtype=np.float32))[:, None]
        actions.append(a)
        obs, _, terminated, truncated, _ = venv.step(a)
        assert not (terminated.any() or truncated.any())
        history.append(obs)
    for i in (0, num_envs - 1):
        env = gym.make("AtmoTether-v0", bulge_amplitude=0.3)
        single = [env.reset(seed=100 + i)[0]]
        for a in actions:
            single.append(env.step(a[i])[0])
        assert np.array_equal(np.array(single), np.array(history)[:, i])


def test_truncation_counted_inside_and_next_step_autoreset():
    venv = AtmoTetherVectorEnv(num_envs=2, episode_duration_s=2.0)
    venv.reset(seed=1)
    action = np.full((2, 1), 0.5, np.float32)
    for _ in range(3):
        _, _, terminated, truncated, _ = venv.step(action)
        assert not truncated.any() and not terminated.any()
    _, _, terminated, truncated, _ = venv.step(action)
    assert truncated.all() and not terminated.any()
    obs, rewards, terminated, truncated, infos = venv.step(action)
    assert not truncated.any() and np.all(rewards == 0.0)
    assert np.all(infos["time_s"] == 0.0)
    assert np.array_equal(obs[:, 9], [0.5, 0.5])


def test_termination_reason_in_infos():
    venv = AtmoTetherVectorEnv(num_envs=2, scenario="paper-fig10")
    venv.reset(seed=0)
    _, _, terminated, _, infos = venv.step(np.array([[-1.0], [0.5]], np.float32))
    assert terminated.tolist() == [True, False]
    assert infos["termination"].tolist() == ["slack_tether", ""] and infos["_termination"].tolist() == [True, True]


def test_vector_env_rejects_bad_input():
    venv = AtmoTetherVectorEnv(num_envs=2)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="must be finite"):
        venv.step(np.array([[np.nan], [0.5]], np.float32))
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((3, 1), np.float32))
    with pytest.raises(ValueError, match="num_envs = 0"):
        AtmoTetherVectorEnv(num_envs=0)
    with pytest.raises(TypeError, match="unexpected keyword argument 'bulge'"):
        AtmoTetherVectorEnv(num_envs=2, bulge=0.1)


def test_batched_rk4_agrees_with_the_single_integrator():
    from tether_env.physics.params import TetherModel

    model = TetherModel().replace(bulge_amplitude=0.25)
    env = gym.make("AtmoTether-v0")
    eq = env.unwrapped.equilibrium
    p = pack_params(model)
    X = np.tile(eq.x, (3, 1))
    X[:, 0] += [-3e3, 0.0, 4e3]
    U = np.tile(eq.u, (3, 1))
    out = np.empty(8)
    core.rk4(X[2], U[2], p, 0.1, 3000, out)
    core.rk4_batch(X, U, np.tile(p, (3, 1)), 0.1, 3000, np.empty(3), np.empty((3, 5, 8)))
    assert np.allclose(X[2], out, rtol=1e-12, atol=0.0)


def test_sb3_vec_env_protocol():
    from stable_baselines3.common.vec_env import VecCheckNan

    venv = VecCheckNan(AtmoTetherSB3VecEnv(3, episode_duration_s=2.0), raise_exception=True)
    venv.seed(5)
    obs = venv.reset()
    reference, _ = AtmoTetherVectorEnv(num_envs=3, episode_duration_s=2.0).reset(seed=5)
    assert np.array_equal(obs, reference)
    action = np.full((3, 1), 0.5, np.float32)
    for _ in range(3):
        _, _, dones, _ = venv.step(action)
        assert not dones.any()
    obs, rewards, dones, infos = venv.step(action)
    assert dones.all() and rewards.dtype == np.float32
    assert all(info["TimeLimit.truncated"] for info in infos)
    assert all(info["terminal_observation"].shape == (10,) for info in infos)
    assert np.array_equal(obs[:, 9], [0.5, 0.5, 0.5])  # already reset: the next episode's first observation
    terminal = AtmoTetherSB3VecEnv(2, scenario="paper-fig10")
    terminal.reset()
    _, _, dones, infos = terminal.step(np.array([[-1.0], [0.5]], np.float32))
    assert dones.tolist() == [True, False]
    assert infos[0]["termination"] == "slack_tether" and not infos[0]["TimeLimit.truncated"]


def test_sb3_ppo_learns_on_the_batched_vec_env():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    venv = VecNormalize(VecMonitor(AtmoTetherSB3VecEnv(4, episode_duration_s=50.0)))
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=128, n_epochs=1, seed=0, device="cpu")
    model.learn(512)
    assert model.num_timesteps >= 512
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (4, 1)


def test_sb3_env_method_reset_resets_only_the_chosen_environment():
    venv = AtmoTetherSB3VecEnv(4)
    venv.seed(0)
    venv.reset()
    for _ in range(5):
        obs, *_ = venv.step(np.full((4, 1), 0.5, np.float32))
    steps_before = venv.batch.steps.copy()
    [(first, info)] = venv.env_method("reset", indices=[0])
    assert info == {} and np.array_equal(first, venv.batch.obs[0])
    assert venv.batch.steps.tolist() == [0, *steps_before[1:]]
    assert np.array_equal(venv.batch.obs[1:], obs[1:])  # the others kept their episodes
    reseeded = venv.env_method("reset", seed=11, indices=2)[0][0]
    single = gym.make("AtmoTether-v0").reset(seed=11)[0]
    assert np.array_equal(reseeded, single)  # environment 2 alone, reset as the single env with that seed
    with pytest.raises(AttributeError, match="'step' is a method of the whole batch"):
        venv.env_method("step", np.zeros((4, 1)), indices=[1])


def test_sb3_set_attr_and_get_attr_honour_indices():
    venv = AtmoTetherSB3VecEnv(5)
    venv.set_attr("label", "probe", indices=[3])
    assert venv.get_attr("label", indices=[3]) == ["probe"]
    with pytest.raises(AttributeError):
        venv.get_attr("label", indices=[0])
    venv.set_attr("label", "all")
    assert venv.get_attr("label") == ["all"] * 5
    assert venv.get_attr("render_mode", indices=[1, 2]) == [None, None]  # shared attributes read through
    with pytest.raises(ValueError, match="'render_mode' is shared by all 5 environments"):
        venv.set_attr("render_mode", "rgb_array", indices=[3])
    with pytest.raises(ValueError, match=r"indices = \[7\]: each must be an integer in \[0, 4\]"):
        venv.get_attr("render_mode", indices=[7])


@pytest.mark.parametrize("seed", ["3", True, 3.0, -1])
def test_sb3_seed_rejects_what_is_not_a_non_negative_integer(seed):
    venv = AtmoTetherSB3VecEnv(2)
    with pytest.raises(ValueError, match=rf"seed = {re.escape(repr(seed))} must be an integer in \[0, inf\) or None"):
        venv.seed(seed)
    assert venv.seed(np.int64(7)) == [7, 8]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"action_rate_limit_per_s": 0.05},
        {"plant_overrides": {"l_t": 250e3}},  # fewer tether-drag quadrature nodes than the task's model
        {"tether_length_km": 250.0, "plant_overrides": {"H": 7.5e3}},  # more
    ],
)
def test_sub_envs_follow_the_single_env_with_rate_limits_and_overrides(kwargs):
    venv = gym.make_vec("AtmoTether-v0", num_envs=2, **kwargs)
    agent = LQRAgent(venv)
    obs, _ = venv.reset(seed=5)
    history, actions, lams = [obs], [], []
    for k in range(60):
        a = agent.predict(obs)[0] + np.float32(0.2 * (-1) ** k)  # steps larger than the slew limit
        obs, _, terminated, truncated, infos = venv.step(a)
        assert not (terminated.any() or truncated.any())
        history.append(obs)
        actions.append(a)
        lams.append(infos["lambda_applied"])
    for i in range(2):
        env = gym.make("AtmoTether-v0", **kwargs)
        single, single_lams = [env.reset(seed=5 + i)[0]], []
        for a in actions:
            obs, _, _, _, info = env.step(a[i])
            single.append(obs)
            single_lams.append(info["lambda_applied"])
        assert np.array_equal(np.array(single), np.array(history)[:, i])
        assert np.array_equal(single_lams, np.array(lams)[:, i])


def test_reset_options_that_change_the_packed_parameters_size():
    venv = AtmoTetherVectorEnv(num_envs=2)
    obs, _ = venv.reset(seed=0, options={"plant_overrides": {"H": 10e3}})  # 16 fewer quadrature nodes
    single, _ = gym.make("AtmoTether-v0").reset(seed=0, options={"plant_overrides": {"H": 10e3}})
    assert np.array_equal(obs[0], single)


def test_vector_infos_equal_the_single_env_s():
    venv = AtmoTetherVectorEnv(num_envs=2)
    env = gym.make("AtmoTether-v0")
    _, infos = venv.reset(seed=3)
    _, info = env.reset(seed=3)
    for _ in range(3):
        _, _, _, _, infos = venv.step(np.full((2, 1), 0.6, np.float32))
        _, _, _, _, info = env.step(np.array([0.6], np.float32))
    assert {k for k in infos if not k.startswith("_")} == set(info)
    for key, value in info.items():
        assert infos[key][0] == value, key


def test_vector_env_step_before_reset_raises():
    venv = gym.make_vec("AtmoTether-v0", num_envs=2)
    with pytest.raises(ResetNeeded, match=r"call reset\(\) before step\(\)"):
        venv.step(np.zeros((2, 1), np.float32))


def test_sb3_step_before_reset_raises():
    venv = AtmoTetherSB3VecEnv(2)
    with pytest.raises(ResetNeeded, match=r"call reset\(\) before step\(\)"):
        venv.step_async(np.zeros((2, 1), np.float32))
    with pytest.raises(ResetNeeded, match=r"call reset\(\) before step\(\)"):
        venv.step_wait()
    venv.reset()
    with pytest.raises(RuntimeError, match=r"step_wait\(\) without step_async"):
        venv.step_wait()
    venv.step(np.zeros((2, 1), np.float32))
    with pytest.raises(RuntimeError, match=r"step_wait\(\) without step_async"):
        venv.step_wait()  # the actions of the last step are not used twice


@pytest.mark.parametrize("seed", ["3", "34", True, -1, 3.0, ["1", 2], [1, True], [1, -2], {"a": 1}])
def test_vector_env_seeds_must_be_non_negative_integers(seed):
    venv = AtmoTetherVectorEnv(num_envs=2)
    with pytest.raises(ValueError, match=r"seed(\[\d\])? = .* must be an integer in \[0, inf\)"):
        venv.reset(seed=seed)


def test_a_one_character_string_is_not_a_list_of_one_seed():
    with pytest.raises(ValueError, match=r"seed = '3' must be an integer in \[0, inf\)"):
        AtmoTetherVectorEnv(num_envs=1).reset(seed="3")


def test_vector_env_accepts_numpy_seeds_and_lists():
    venv = AtmoTetherVectorEnv(num_envs=2)
    a, _ = venv.reset(seed=np.int64(4))
    b, _ = venv.reset(seed=[4, np.int64(5)])
    assert np.array_equal(a, b)
    with pytest.raises(ValueError, match="a list of 2 seeds, got 3"):
        venv.reset(seed=[1, 2, 3])


@pytest.mark.parametrize(
    "actions", [np.array([["0.5"], ["0.5"]]), np.array([[True], [False]]), [{}, {}], "0.5", None, [[0.5], [0.1, 0.2]]]
)
def test_vector_actions_must_be_real_numbers(actions):
    venv = AtmoTetherVectorEnv(num_envs=2)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions = .* is not an array of shape \(2, 1\) of real numbers"):
        venv.step(actions)
    sb3_env = AtmoTetherSB3VecEnv(2)
    sb3_env.reset()
    with pytest.raises(ValueError, match=r"actions = .* is not an array of shape \(2, 1\) of real numbers"):
        sb3_env.step(actions)


def test_vector_and_sb3_reset_options_are_checked():
    with pytest.raises(ValueError, match=r"options = 'abc' \(str\) must be a dict of reset options or None"):
        AtmoTetherVectorEnv(num_envs=2).reset(seed=0, options="abc")
    with pytest.raises(ValueError, match=r"altitude_offset_km = '5' is not a number"):
        AtmoTetherVectorEnv(num_envs=2).reset(seed=0, options={"altitude_offset_km": "5"})
    sb3_env = AtmoTetherSB3VecEnv(2)
    sb3_env.set_options({"plant_overrides": {"bulge_amplitude": 0.1}})
    with pytest.raises(ValueError, match=r"would be ignored: each episode sets bulge_amplitude itself"):
        sb3_env.reset()
    with pytest.raises(ValueError, match=r"options = 0 \(int\) must be a dict"):
        sb3_env.env_method("reset", options=0, indices=[0])
