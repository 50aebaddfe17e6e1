AtmoTether-v0:
  n_timesteps: 3000000.0
  policy: MlpPolicy
  n_envs: 32
  normalize:
    norm_obs: true
    norm_reward: true
    gamma: 0.999
  env_kwargs:
    density_scale_range:
    - 0.85
    - 1.05
    bulge_amplitude_range:
    - 0.0
    - 0.4
    r_cp_scale_range:
    - 0.85
    - 1.15
    I_p_scale_range:
    - 0.85
    - 1.15
    untrimmed_start_probability: 0.25
    held_thrust_probability: 0.5
  vec_env_wrapper:
  - agents.controllers.residual.ResidualLQR:
      scale: 0.2
  n_steps: 256
  batch_size: 2048
  n_epochs: 5
  gamma: 0.999
  gae_lambda: 0.98
  learning_rate: lin_3e-5
  clip_range: 0.1
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: dict(net_arch=[64, 64], activation_fn=nn.Tanh, log_std_init=-3.0)
expert_init:
  expert_steps: 262144
  command_noise: 0.05
  behaviour_cloning: false
  freeze_normalization: true
  critic_warmup_steps: 491520
