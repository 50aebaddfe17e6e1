# SAC on AtmoTether-v0, rl-baselines3-zoo format (see agents/config.py for what is accepted).
# Train: python -m scripts.train --config configs/sac.yaml --seed 0
AtmoTether-v0:
  n_timesteps: !!float 1.5e6
  policy: MlpPolicy
  n_envs: 8
  normalize: {norm_obs: true, norm_reward: false}
  # The LQR agent's slew limit (the agent keeps it), and the task as it was when the shipped model was
  # trained: 1500 s episodes with the thrust held (the defaults are now whole orbits, bulge-tracking thrust).
  env_kwargs: {action_rate_limit_per_s: 0.1, episode_duration_s: 1500.0, thrust_law: held}
  altitude_potential: 100  # training-only potential-based shaping, agents/shaping.py
  learning_rate: lin_7.3e-4
  buffer_size: 300000
  batch_size: 256
  learning_starts: 10000
  gamma: 0.995
  tau: 0.01
  train_freq: 1
  gradient_steps: 2
  ent_coef: auto
  policy_kwargs: {net_arch: [128, 128]}
