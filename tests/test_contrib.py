"""sb3-contrib's TQC and RecurrentPPO train from their configs and act through the evaluation harness."""

import gymnasium as gym
import numpy as np
import pytest

from agents import make_agent
from agents.config import load_config, parse_config
from agents.workbench.evaluation import run_episode
from agents.workbench.settings import TrainSettings
from agents.workbench.suites import EpisodeSpec
from agents.workbench.training import start_run

SHORT = {"episode_duration_s": 20.0}
SMALL = {
    "tqc": {"n_envs": 2, "learning_starts": 16, "batch_size": 16, "buffer_size": 1000},
    "ppo_lstm": {"n_envs": 2, "n_steps": 16, "batch_size": 32, "n_epochs": 1},
}


@pytest.mark.parametrize("name", ["tqc", "ppo_lstm"])
def test_contrib_algorithms_train_and_evaluate(tmp_path, name):
    raw = load_config(f"configs/{name}.yaml").raw
    params = {**raw["AtmoTether-v0"], **SMALL[name]}
    params["env_kwargs"] = {**params["env_kwargs"], **SHORT}
    cfg = parse_config({"AtmoTether-v0": params}, name).with_timesteps(64)
    run = tmp_path / f"{name}_s0"
    start_run(cfg, run, seed=0, settings=TrainSettings(eval_freq=32, eval_episodes=1), progress=False)
    env = gym.make("AtmoTether-v0", **SHORT)
    agent = make_agent(f"mine={run}", env)
    assert agent.algorithm == name
    result = run_episode(env, agent, EpisodeSpec("nominal", 0, SHORT, seed=3))
    assert result.steps == 40 or result.terminated
    assert np.isfinite(result.episode_return)
    if name == "ppo_lstm":  # the LSTM's state comes back from predict, for the harness to carry
        obs, _ = env.reset(seed=0)
        _, state = agent.predict(obs, state=None, episode_start=np.array([True]))
        hidden, cell = state
        assert hidden.shape == cell.shape == (1, 1, 64)
