# PPO on AtmoTether-v0, in the rl-baselines3-zoo format: it trains unchanged with
#   python -m rl_zoo3.train --algo ppo --env AtmoTether-v0 --gym-packages tether_env --conf-file configs/ppo.yaml
# and with this project's trainer (atmotether train --config configs/ppo.yaml --seed 0; agents/config.py).
AtmoTether-v0:
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  n_envs: 32
  normalize: {norm_obs: true, norm_reward: true, gamma: 0.999}
  # The training distribution: whole-orbit episodes (the default length) with the stress suite's plant
  # randomised, offsets to +/-20 km, a quarter of the starts untrimmed and half with the thrust held (the
  # paper's scenarios); the LQR agent's slew limit, which the agent keeps (agents/controllers/sb3.py).
  env_kwargs:
    altitude_offset_km: 20.0
    density_scale_range: [0.7, 1.3]
    bulge_amplitude_range: [0.0, 0.4]
    r_cp_scale_range: [0.85, 1.15]
    I_p_scale_range: [0.85, 1.15]
    untrimmed_start_probability: 0.25
    held_thrust_probability: 0.5
    action_rate_limit_per_s: 0.1
  vec_env_wrapper:
    - agents.workbench.shaping.PotentialShaping: {altitude: 100, gamma: 0.999}  # training-only shaping
  n_steps: 256
  batch_size: 2048
  n_epochs: 10
  gamma: 0.999
  gae_lambda: 0.98
  learning_rate: lin_2e-4
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.Tanh, log_std_init=-2.5)"
