"""Residual agents: a bounded learned correction on the LQR agent's command (agents/controllers/residual.py)."""

import gymnasium as gym
import numpy as np
import pytest

from agents import make_agent
from agents.config import load_config
from agents.controllers.lqr import LQRAgent
from agents.controllers.residual import ResidualAgent, ResidualLQR, residual_command
from agents.controllers.sb3 import SB3Agent, load_policy_agent
from agents.workbench.training import build_model, make_env, start_run
from tether_env.envs.observation import PREVIOUS_LAMBDA
from tether_env.envs.sb3 import AtmoTetherSB3VecEnv

SHORT = {"episode_duration_s": 150.0}


class _Untrained:
    """An SB3Agent's ``predict_raw`` over an untrained model and its (fresh) normalisation."""

    def __init__(self, model, venv):
        self.model, self.venv = model, venv

    def predict_raw(self, observation, state=None, episode_start=None, deterministic=True):
        action, state = self.model.predict(
            self.venv.normalize_obs(observation), state=state, episode_start=episode_start, deterministic=True
        )
        return np.asarray(action, dtype=np.float32), state


@pytest.mark.parametrize("name", ["ppo_residual", "sac_residual"])
def test_untrained_residual_agent_is_exactly_the_lqr(name):
    cfg = load_config(f"configs/{name}.yaml")
    venv = make_env(cfg, 2, seed=0, training=True)
    model = build_model(cfg, venv, seed=0)
    env = gym.make("AtmoTether-v0", scenario="paper-fig11")
    residual = ResidualAgent(_Untrained(model, venv), env, cfg.residual_scale)
    lqr = LQRAgent(env)
    obs, _ = env.reset(seed=0)
    for _ in range(400):
        action, _ = residual.predict(obs)
        np.testing.assert_array_equal(action, lqr.predict(obs)[0])
        obs, _, terminated, truncated, _ = env.step(action)
        assert not (terminated or truncated)
    # A model built without the zero start (the policy's default initialisation) does not act so.
    cfg_pure = load_config(f"configs/{name.removesuffix('_residual')}.yaml")
    pure = build_model(cfg_pure, make_env(cfg_pure, 2, seed=0, training=True), seed=0)
    assert np.any(pure.predict(np.ones((4, 10), np.float32), deterministic=True)[0] != 0.0)


def test_training_wrapper_with_zero_corrections_follows_the_lqr():
    venv = ResidualLQR(AtmoTetherSB3VecEnv(3, **SHORT), scale=0.2)
    reference = AtmoTetherSB3VecEnv(3, **SHORT)
    lqr = LQRAgent(reference)
    venv.seed(5)
    reference.seed(5)
    obs, ref = venv.reset(), reference.reset()
    for _ in range(200):
        obs, rewards, _, _ = venv.step(np.zeros((3, 1), np.float32))
        ref, ref_rewards, _, _ = reference.step(lqr.predict(ref)[0])
        np.testing.assert_array_equal(obs, ref)
        np.testing.assert_array_equal(rewards, ref_rewards)


def test_correction_is_bounded_and_slew_limited():
    env = gym.make("AtmoTether-v0")
    lqr = LQRAgent(env)
    obs, _ = env.reset(seed=2)
    batch = np.repeat(obs[None], 5, axis=0)
    corrections = np.array([[-5.0], [-1.0], [0.0], [0.5], [1.0]])
    commands = residual_command(lqr, corrections, batch, scale=0.2)
    base = lqr.command(batch)
    # Before the slew limit the command moves by scale * clip(a) at most; after it, by max_step from the last.
    assert np.all(np.abs(commands - batch[:, [PREVIOUS_LAMBDA]]) <= lqr.max_step + 1e-7)
    assert commands[0] == commands[1]  # a correction beyond +/-1 is clipped
    np.testing.assert_array_equal(commands[2], lqr.predict(obs)[0])
    assert np.all(np.abs(commands - base) <= 0.2 + lqr.max_step + 1e-6)
    with pytest.raises(ValueError, match=r"scale = 0.0 is outside the allowed range \(0, 2\]"):
        ResidualLQR(AtmoTetherSB3VecEnv(1, **SHORT), scale=0.0)
    with pytest.raises(ValueError, match=r"scale = 3\.0"):
        ResidualAgent(object(), env, scale=3.0)


def test_a_trained_residual_run_loads_as_a_residual_agent(tmp_path):
    from agents.workbench.settings import TrainSettings

    cfg = load_config("configs/ppo_residual.yaml")
    raw = cfg.raw
    raw.pop("expert_init", None)  # its expert rollouts and warm-up are tests/test_expert.py's
    raw["AtmoTether-v0"] = {**raw["AtmoTether-v0"], "n_envs": 2, "n_steps": 32, "batch_size": 64, "n_epochs": 1}
    raw["AtmoTether-v0"]["env_kwargs"] = {**raw["AtmoTether-v0"]["env_kwargs"], **SHORT}
    from agents.config import parse_config

    small = parse_config(raw, "ppo").with_timesteps(64)
    run = tmp_path / "ppo_residual_s0"
    start_run(small, run, seed=0, settings=TrainSettings(eval_freq=64, eval_episodes=1), progress=False)
    env = gym.make("AtmoTether-v0")
    agent = make_agent(f"mine={run}", env)
    assert isinstance(agent, ResidualAgent) and agent.scale == pytest.approx(0.2)
    assert isinstance(load_policy_agent(run, env), ResidualAgent)
    assert isinstance(agent.policy, SB3Agent)
    obs, _ = env.reset(seed=0)
    action, _ = agent.predict(obs)
    assert env.action_space.contains(action)
    batch, _ = agent.predict(np.repeat(obs[None], 3, axis=0))
    assert batch.shape == (3, 1)
