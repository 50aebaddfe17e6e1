AtmoTether-v0:
  n_timesteps: 24000000.0
  policy: MlpPolicy
  n_envs: 32
  normalize:
    norm_obs: true
    norm_reward: true
    gamma: 0.999
  env_kwargs:
    action_rate_limit_per_s: 0.1
    episode_duration_s: 1500.0
    thrust_law: held
  vec_env_wrapper:
  - agents.shaping.PotentialShaping:
      altitude: 100
      gamma: 0.999
  n_steps: 256
  batch_size: 2048
  n_epochs: 10
  gamma: 0.999
  gae_lambda: 0.98
  learning_rate: lin_2e-4
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch:
    - 64
    - 64
    activation_fn: nn.Tanh
    log_std_init: -2.5
