AtmoTether-v0:
  n_timesteps: 5000000.0
  policy: MlpPolicy
  n_envs: 32
  normalize:
    norm_obs: true
    norm_reward: true
    gamma: 0.9995
  env_kwargs:
    thrust_law: held
    untrimmed_start_probability: 0.25
    action_rate_limit_per_s: 0.1
  n_steps: 256
  batch_size: 2048
  n_epochs: 5
  gamma: 0.9995
  gae_lambda: 0.99
  learning_rate: lin_3e-5
  clip_range: 0.1
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: dict(net_arch=[128, 128], activation_fn=nn.Tanh, log_std_init=-4.0)
expert_init:
  expert_steps: 262144
  command_noise: 0.05
  bc_epochs: 20
  bc_batch_size: 512
  bc_learning_rate: 0.001
  dagger_rounds: 3
  dagger_steps: 131072
  log_std: -2.3
  log_std_final: -4.0
  log_std_anneal_steps: 4000000
  freeze_normalization: true
  critic_warmup_steps: 983040
  bc_weight: 1.0
  bc_anneal_steps: 3000000
  bc_steps_per_rollout: 10
  env_kwargs:
    thrust_law: bulge_tracking
    held_thrust_probability: 0.3
