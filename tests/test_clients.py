"""AtmoTether-v0 through other RL libraries, each by its documented Gymnasium path (docs/clients.md).

Each test skips unless its library is installed: ``pip install -c constraints.txt -e ".[dev,clients]"``, then
``python -m pytest -m clients``. The CleanRL-style loop needs only Gymnasium and torch, so it runs everywhere.
Episodes are 60 s (120 steps) so that the short collections below cross episode ends, where a library sees a
terminal step's ``info`` next to a running one's.
"""

import numpy as np
import pytest

import tether_env  # noqa: F401  (registers AtmoTether-v0)

pytestmark = pytest.mark.clients

SHORT = {"episode_duration_s": 60.0}


def test_tianshou_ppo_experiment_builder(tmp_path, monkeypatch):
    """tianshou's high-level API (``PPOExperimentBuilder`` on a registered id), one short PPO epoch. Its trainer raises
    ``MalformedBufferError`` ("Encountered NaNs in buffer") when an ``info`` key is on some steps only."""
    pytest.importorskip("tianshou")
    from tianshou.highlevel.config import OnPolicyTrainingConfig
    from tianshou.highlevel.env import EnvFactoryRegistered, VectorEnvType
    from tianshou.highlevel.experiment import ExperimentConfig, PPOExperimentBuilder

    monkeypatch.chdir(tmp_path)
    env_factory = EnvFactoryRegistered(task="AtmoTether-v0", venv_type=VectorEnvType.DUMMY, **SHORT)
    experiment = (
        PPOExperimentBuilder(
            env_factory,
            ExperimentConfig(
                seed=0,
                device="cpu",
                watch=False,
                persistence_enabled=False,
                log_file_enabled=False,
                persistence_base_dir=str(tmp_path),
            ),
            OnPolicyTrainingConfig(
                max_epochs=1,
                epoch_num_steps=256,
                num_training_envs=2,
                num_test_envs=1,
                buffer_size=256,
                collection_step_num_env_steps=256,
                batch_size=64,
                update_step_num_repetitions=1,
            ),
        )
        .with_actor_factory_default(hidden_sizes=(16,))
        .with_critic_factory_default(hidden_sizes=(16,))
        .build()
    )
    result = experiment.run()
    stats = result.trainer_result
    assert stats is not None and stats.train_step >= 256 and stats.update_step >= 1
    assert stats.train_episode > 0  # the collection crossed episode ends
    buffer = result.world.training_collector.buffer
    assert not buffer.hasnull()
    assert set(buffer.info.keys()) >= {"altitude_error_km", "tension_N", "termination"}


def test_torchrl_gym_env(tmp_path, monkeypatch):
    """torchrl's ``GymEnv`` by id: it first passes ``frameskip`` and drops it only when the environment raises
    Python's own "unexpected keyword argument 'frameskip'"; then its spec check and a rollout across resets."""
    pytest.importorskip("torchrl")
    import torch
    from torchrl.envs import GymEnv
    from torchrl.envs.utils import check_env_specs

    monkeypatch.chdir(tmp_path)
    env = GymEnv("AtmoTether-v0", **SHORT)
    env.set_seed(0)
    check_env_specs(env)
    rollout = env.rollout(300, break_when_any_done=False)
    assert rollout.batch_size == torch.Size([300])
    assert rollout["observation"].shape == (300, 10) and rollout["action"].shape == (300, 1)
    assert rollout["next", "done"].any()  # random actions slacken the tether within a few steps
    assert torch.isfinite(rollout["next", "reward"]).all()
    env.close()


@pytest.mark.parametrize("vectorized", [False, True], ids=["make", "make_vec"])
def test_skrl_ppo(vectorized, tmp_path, monkeypatch):
    """skrl's ``wrap_env`` on ``gym.make`` (and on ``gym.make_vec``, the project's vector environment), then a
    few rollouts and updates of its PPO, as its Gymnasium examples do."""
    pytest.importorskip("skrl")
    import gymnasium as gym
    import torch
    from skrl.agents.torch.ppo import PPO, PPO_CFG
    from skrl.envs.wrappers.torch import wrap_env
    from skrl.memories.torch import RandomMemory
    from skrl.models.torch import DeterministicMixin, GaussianMixin, Model
    from skrl.trainers.torch import SequentialTrainer

    class Policy(GaussianMixin, Model):
        def __init__(self, observation_space, action_space, device):
            Model.__init__(self, observation_space=observation_space, action_space=action_space, device=device)
            GaussianMixin.__init__(self, clip_actions=True)
            self.net = torch.nn.Sequential(
                torch.nn.Linear(self.num_observations, 16), torch.nn.Tanh(), torch.nn.Linear(16, self.num_actions)
            )
            self.log_std = torch.nn.Parameter(torch.zeros(self.num_actions))

        def compute(self, inputs, role=""):
            return self.net(inputs["observations"]), {"log_std": self.log_std}

    class Value(DeterministicMixin, Model):
        def __init__(self, observation_space, action_space, device):
            Model.__init__(self, observation_space=observation_space, action_space=action_space, device=device)
            DeterministicMixin.__init__(self)
            self.net = torch.nn.Sequential(
                torch.nn.Linear(self.num_observations, 16), torch.nn.Tanh(), torch.nn.Linear(16, 1)
            )

        def compute(self, inputs, role=""):
            return self.net(inputs["observations"]), {}

    monkeypatch.chdir(tmp_path)
    raw = gym.make_vec("AtmoTether-v0", num_envs=2, **SHORT) if vectorized else gym.make("AtmoTether-v0", **SHORT)
    env = wrap_env(raw, wrapper="gymnasium")
    assert env.num_envs == (2 if vectorized else 1)
    assert env.observation_space.shape == (10,) and env.action_space.shape == (1,)
    models = {
        "policy": Policy(env.observation_space, env.action_space, env.device),
        "value": Value(env.observation_space, env.action_space, env.device),
    }
    cfg = PPO_CFG(rollouts=64, learning_epochs=1, mini_batches=2)
    cfg.experiment.directory = str(tmp_path / "runs")
    cfg.experiment.write_interval = 0
    cfg.experiment.checkpoint_interval = 0
    agent = PPO(
        models=models,
        memory=RandomMemory(memory_size=64, num_envs=env.num_envs, device=env.device),
        cfg=cfg,
        observation_space=env.observation_space,
        action_space=env.action_space,
        device=env.device,
    )
    before = [p.detach().clone() for p in models["policy"].parameters()]
    trainer_cfg = {"timesteps": 192, "headless": True, "disable_progressbar": True, "close_environment_at_exit": False}
    trainer = SequentialTrainer(env=env, agents=agent, cfg=trainer_cfg)
    trainer.train()
    after = list(models["policy"].parameters())
    assert any(not torch.equal(b, a) for b, a in zip(before, after, strict=True))  # PPO updated the policy
    env.close()


def test_cleanrl_style_loop_with_gymnasium_wrappers():
    """CleanRL's ``ppo_continuous_action.py`` environment stack (``RecordEpisodeStatistics``, ``ClipAction``,
    ``NormalizeObservation``, clipped ``TransformObservation``, ``NormalizeReward``) in a ``SyncVectorEnv``, a
    rollout from a small Gaussian policy, one clipped-surrogate update, and ``check_env``."""
    torch = pytest.importorskip("torch")
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    check_env(gym.make("AtmoTether-v0", **SHORT).unwrapped)

    def make_env():
        env = gym.make("AtmoTether-v0", **SHORT)
        env = gym.wrappers.RecordEpisodeStatistics(env)
        env = gym.wrappers.ClipAction(env)
        env = gym.wrappers.NormalizeObservation(env)
        env = gym.wrappers.TransformObservation(env, lambda obs: np.clip(obs, -10, 10), env.observation_space)
        env = gym.wrappers.NormalizeReward(env, gamma=0.99)
        return gym.wrappers.TransformReward(env, lambda reward: np.clip(reward, -10, 10))

    envs = gym.vector.SyncVectorEnv([make_env for _ in range(2)])
    assert isinstance(envs.single_action_space, gym.spaces.Box)
    torch.manual_seed(0)
    n_obs, n_act = envs.single_observation_space.shape[0], envs.single_action_space.shape[0]
    actor = torch.nn.Sequential(torch.nn.Linear(n_obs, 16), torch.nn.Tanh(), torch.nn.Linear(16, n_act))
    log_std = torch.nn.Parameter(torch.full((n_act,), -0.5))
    optimizer = torch.optim.Adam([*actor.parameters(), log_std], lr=3e-4)

    steps = 150  # more than one 120-step episode per environment
    obs, _ = envs.reset(seed=0)
    observations, actions, log_probs, rewards, returns = [], [], [], [], []
    for _ in range(steps):
        with torch.no_grad():
            dist = torch.distributions.Normal(actor(torch.as_tensor(obs)), log_std.exp())
            action = dist.sample()
        observations.append(torch.as_tensor(obs))
        actions.append(action)
        log_probs.append(dist.log_prob(action).sum(-1))
        obs, reward, terminated, truncated, infos = envs.step(action.numpy())
        assert np.isfinite(obs).all() and np.isfinite(reward).all()
        rewards.append(torch.as_tensor(reward, dtype=torch.float32))
        ended = terminated | truncated
        if ended.any():  # Gymnasium 1.x: the episode statistics of the environments that ended, on that step
            np.testing.assert_array_equal(infos["_episode"], ended)
            returns.extend(infos["episode"]["r"][ended].tolist())
    assert returns, "no episode ended"

    b_obs, b_act, b_logp = torch.stack(observations), torch.stack(actions), torch.stack(log_probs)
    advantages = torch.stack(rewards) - torch.stack(rewards).mean()
    new_logp = torch.distributions.Normal(actor(b_obs), log_std.exp()).log_prob(b_act).sum(-1)
    ratio = (new_logp - b_logp).exp()
    loss = -torch.min(ratio * advantages, ratio.clamp(0.8, 1.2) * advantages).mean()
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    assert torch.isfinite(loss)
    envs.close()
