AtmoTether-v0:
  n_timesteps: 1500000.0
  policy: MlpPolicy
  n_envs: 8
  normalize:
    norm_obs: true
    norm_reward: false
  env_kwargs:
    action_rate_limit_per_s: 0.1
    episode_duration_s: 1500.0
    thrust_law: held
  vec_env_wrapper:
  - agents.shaping.PotentialShaping:
      altitude: 100
      gamma: 0.995
  learning_rate: lin_7.3e-4
  buffer_size: 300000
  batch_size: 256
  learning_starts: 10000
  gamma: 0.995
  tau: 0.01
  train_freq: 1
  gradient_steps: 2
  ent_coef: auto
  policy_kwargs:
    net_arch:
    - 128
    - 128
