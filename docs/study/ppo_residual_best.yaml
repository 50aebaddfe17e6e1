# The best trial of the Optuna study 'ppo_residual' (atmotether tune, agents/workbench/tuning.py): trial 5 of 6 finished,
# objective 3579.2 (the mean evaluation return on the training distribution after 147456 steps), git
# eebe4992bbc747a1c3ee996c686c584766669709+dirty. It is configs/ppo_residual.yaml with learning_rate, n_steps,
# batch_size, gamma, gae_lambda, ent_coef, clip_range, policy_kwargs.log_std_init, policy_kwargs.net_arch,
# normalize.gamma, agents.controllers.residual.ResidualLQR: scale, agents.workbench.shaping.PotentialShaping: gamma replaced.
# Algorithm ppo:
#   atmotether train --config tune/ppo_residual_best.yaml --algo ppo --seed 0
AtmoTether-v0:
  n_timesteps: 1500000.0
  policy: MlpPolicy
  n_envs: 32
  normalize: {norm_obs: true, norm_reward: true, gamma: 0.98}
  env_kwargs:
    altitude_offset_km: 20.0
    density_scale_range: [0.7, 1.3]
    bulge_amplitude_range: [0.0, 0.4]
    r_cp_scale_range: [0.85, 1.15]
    I_p_scale_range: [0.85, 1.15]
    untrimmed_start_probability: 0.25
    held_thrust_probability: 0.5
  vec_env_wrapper:
  - agents.controllers.residual.ResidualLQR: {scale: 0.126}
  - agents.workbench.shaping.PotentialShaping: {altitude: 100, gamma: 0.98}
  n_steps: 256
  batch_size: 1024
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 1.0
  learning_rate: lin_0.000186
  clip_range: 0.3
  ent_coef: 7.15e-06
  max_grad_norm: 0.5
  policy_kwargs: dict(net_arch=[32, 32], activation_fn=nn.Tanh, log_std_init=-0.903)
