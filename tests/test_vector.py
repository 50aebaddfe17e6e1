"""The native vector environment, the SB3 VecEnv, and the batched core they share."""

import re

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import tether_env  # noqa: F401
from agents.lqr import LQRAgent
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
    assert infos["termination"][0] == "slack_tether" and infos["_termination"].tolist() == [True, False]


def test_vector_env_rejects_bad_input():
    venv = AtmoTetherVectorEnv(num_envs=2)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="must be finite"):
        venv.step(np.array([[np.nan], [0.5]], np.float32))
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((3, 1), np.float32))
    with pytest.raises(ValueError, match="num_envs = 0"):
        AtmoTetherVectorEnv(num_envs=0)
    with pytest.raises(TypeError, match="unknown keyword"):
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
