AtmoTether-v0:
  n_timesteps: 60000
  policy: MlpPolicy
  n_envs: 8
  normalize:
    norm_obs: true
    norm_reward: false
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
  vec_env_wrapper:
  - agents.controllers.residual.ResidualLQR:
      scale: 0.2
  - agents.workbench.shaping.PotentialShaping:
      altitude: 100
      gamma: 0.995
  learning_rate: lin_7.3e-4
  buffer_size: 300000
  batch_size: 256
  learning_starts: 0
  gamma: 0.995
  tau: 0.01
  train_freq: 1
  gradient_steps: 2
  ent_coef: auto
  policy_kwargs: dict(net_arch=[128, 128])
