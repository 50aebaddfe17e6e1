AtmoTether-v0:
  n_timesteps: 1000000
  policy: MlpPolicy
  n_envs: 32
  normalize:
    norm_obs: true
    norm_reward: true
    gamma: 0.999
  env_kwargs:
    altitude_offset_km: 20.0
    density_scale_range:
    - 0.7
    - 1.3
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
    action_rate_limit_per_s: 0.1
  vec_env_wrapper:
  - agents.workbench.shaping.PotentialShaping:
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
  policy_kwargs: dict(net_arch=[64, 64], activation_fn=nn.Tanh, log_std_init=-2.5)
