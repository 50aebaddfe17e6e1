# PPO on AtmoTether-v0 from scratch, the standard protocol (no expert), in the rl-baselines3-zoo format:
#   python -m rl_zoo3.train --algo ppo --env AtmoTether-v0 --gym-packages tether_env --conf-file configs/ppo_scratch.yaml
# and with this project's trainer (atmotether train --config configs/ppo_scratch.yaml --seed 0), which adds the
# curriculum below (agents/workbench/curriculum.py; the zoo ignores it and trains on env_kwargs from the start).
AtmoTether-v0:
  n_timesteps: !!float 3e7
  policy: MlpPolicy
  n_envs: 32
  normalize: {norm_obs: true, norm_reward: true, gamma: 0.9995}
  # The training distribution of configs/ppo.yaml (the LQR holds 94% of it, docs/training.md): whole-orbit
  # episodes of the default plant and bulge, offsets to +/-10 km, a quarter of the starts untrimmed and 30%
  # with the thrust held; the LQR agent's slew limit, which the agent keeps (agents/controllers/sb3.py).
  env_kwargs:
    untrimmed_start_probability: 0.25
    held_thrust_probability: 0.3
    action_rate_limit_per_s: 0.1
  vec_env_wrapper:
    - agents.workbench.shaping.PotentialShaping: {altitude: 100, gamma: 0.9995}  # training-only shaping
  n_steps: 512
  batch_size: 4096
  n_epochs: 10
  # The discount for a 0.5 s period: 1 / (1 - gamma) = 2,000 steps (1,000 s), the order of the tether's slow
  # swing; GAE's lambda keeps the advantage's horizon near it.
  gamma: 0.9995
  gae_lambda: 0.99
  learning_rate: lin_2e-4
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.Tanh, log_std_init=-2.5)"
# The curriculum: the task rewards being within a few km of the target, so from a start 10 km off an untrained
# policy earns nothing before it loses the tether and losing it costs nothing; from the equilibrium every step
# held earns nearly 1. Each stage widens the offsets and lengthens the episodes; the agent moves on when 80% of
# its stage's last 64 episodes held to the time limit and ended within settled_km of the target (surviving
# alone, a policy drifting off the target passed the short stages and then spent 14.8M steps or more in the
# 1,000 s one: docs/training.md), and after the last stage trains on env_kwargs above.
curriculum:
  promote_at: 0.8
  window: 64
  settled_km: 1.0
  stages:
    - {altitude_offset_km: 0.0, episode_duration_s: 250.0, untrimmed_start_probability: 0.0, held_thrust_probability: 0.0}
    - {altitude_offset_km: 1.0, episode_duration_s: 500.0, untrimmed_start_probability: 0.0, held_thrust_probability: 0.0}
    - {altitude_offset_km: 3.0, episode_duration_s: 1000.0, untrimmed_start_probability: 0.0, held_thrust_probability: 0.0}
    - {altitude_offset_km: 6.0, episode_duration_s: 2000.0, untrimmed_start_probability: 0.1, held_thrust_probability: 0.15}
    - {altitude_offset_km: 10.0, episode_duration_s: 4000.0}
