# SAC on AtmoTether-v0, in the rl-baselines3-zoo format: it trains unchanged with
#   python -m rl_zoo3.train --algo sac --env AtmoTether-v0 --gym-packages tether_env --conf-file configs/sac.yaml
# and with this project's trainer (atmotether train --config configs/sac.yaml --seed 0; agents/config.py).
AtmoTether-v0:
  n_timesteps: !!float 6e4
  policy: MlpPolicy
  n_envs: 8
  normalize: {norm_obs: true, norm_reward: false}
  # The training distribution: as configs/ppo.yaml's.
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
    - agents.workbench.shaping.PotentialShaping: {altitude: 100, gamma: 0.995}  # training-only shaping
  learning_rate: lin_7.3e-4
  buffer_size: 300000
  batch_size: 256
  learning_starts: 10000
  gamma: 0.995
  tau: 0.01
  train_freq: 1
  gradient_steps: 2
  ent_coef: auto
  policy_kwargs: "dict(net_arch=[128, 128])"
