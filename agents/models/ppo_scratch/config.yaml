AtmoTether-v0:
  n_timesteps: 30000000.0
  policy: MlpPolicy
  n_envs: 32
  normalize:
    norm_obs: true
    norm_reward: true
    gamma: 0.9995
  env_kwargs:
    untrimmed_start_probability: 0.25
    held_thrust_probability: 0.3
    action_rate_limit_per_s: 0.1
  vec_env_wrapper:
  - agents.workbench.shaping.PotentialShaping:
      altitude: 100
      gamma: 0.9995
  n_steps: 512
  batch_size: 4096
  n_epochs: 10
  gamma: 0.9995
  gae_lambda: 0.99
  learning_rate: lin_2e-4
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: dict(net_arch=[64, 64], activation_fn=nn.Tanh, log_std_init=-2.5)
curriculum:
  promote_at: 0.8
  window: 64
  settled_km: 1.0
  stages:
  - altitude_offset_km: 0.0
    episode_duration_s: 250.0
    untrimmed_start_probability: 0.0
    held_thrust_probability: 0.0
  - altitude_offset_km: 1.0
    episode_duration_s: 500.0
    untrimmed_start_probability: 0.0
    held_thrust_probability: 0.0
  - altitude_offset_km: 3.0
    episode_duration_s: 1000.0
    untrimmed_start_probability: 0.0
    held_thrust_probability: 0.0
  - altitude_offset_km: 6.0
    episode_duration_s: 2000.0
    untrimmed_start_probability: 0.1
    held_thrust_probability: 0.15
  - altitude_offset_km: 10.0
    episode_duration_s: 4000.0
