# Residual PPO on AtmoTether-v0: a bounded correction on the LQR agent's command
# (agents/controllers/residual.py), fine-tuned cautiously from the LQR: observation statistics fitted on the
# LQR's states and frozen, a critic warm-up with the actor frozen, small steps (agents/workbench/expert.py).
# This project's trainer runs all of it:
#   atmotether train --config configs/ppo_residual.yaml --seed 0
# rl-baselines3-zoo reads only the AtmoTether-v0 entry (it ignores expert_init: running statistics, no warm-up):
#   python -m rl_zoo3.train --algo ppo --env AtmoTether-v0 --gym-packages tether_env --conf-file configs/ppo_residual.yaml
AtmoTether-v0:
  n_timesteps: !!float 3e6
  policy: MlpPolicy
  n_envs: 32
  normalize: {norm_obs: true, norm_reward: true, gamma: 0.999}
  # The training distribution: whole-orbit episodes with offsets to +/-10 km, half of them with the thrust
  # held (the paper's law, where the LQR loses some orbits), the bulge 0-40%, the density -15%/+5% (the held thrust has no trim above +7.6%) and r_cp
  # and I_p +/-15%: where a correction can win, without the starts that no controller we have recovers
  # (docs/training.md). The LQR's slew limit is part of the residual action.
  env_kwargs:
    density_scale_range: [0.85, 1.05]
    bulge_amplitude_range: [0.0, 0.4]
    r_cp_scale_range: [0.85, 1.15]
    I_p_scale_range: [0.85, 1.15]
    untrimmed_start_probability: 0.25
    held_thrust_probability: 0.5
  vec_env_wrapper:
    - agents.controllers.residual.ResidualLQR: {scale: 0.2}
  n_steps: 256
  batch_size: 2048
  n_epochs: 5
  gamma: 0.999
  gae_lambda: 0.98
  learning_rate: lin_3e-5
  clip_range: 0.1
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.Tanh, log_std_init=-3.0)"
expert_init:
  expert_steps: 262144
  command_noise: 0.05
  behaviour_cloning: false
  freeze_normalization: true
  critic_warmup_steps: 491520
