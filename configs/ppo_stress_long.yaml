# configs/ppo_stress_decay.yaml with a discount that sees the stress suite's late losses: gamma 0.9999 (a
# horizon of 10,000 steps, 5,000 s) and GAE lambda 0.995, where the other fine-tuning configs have 0.9995
# (1,000 s). In air 16-20% denser than the design model the LQR and the stress agents lose the tether
# 4,300-6,800 s into the orbit; in air 10-20% denser the plan search holds 7 of the LQR's 11 losses (docs/orbit.md).
#   atmotether train --config configs/ppo_stress_long.yaml --seed 0
# rl-baselines3-zoo reads only the AtmoTether-v0 entry (it ignores expert_init) and trains the same PPO from
# scratch, in its format:
#   python -m rl_zoo3.train --algo ppo --env AtmoTether-v0 --gym-packages tether_env --conf-file configs/ppo_stress_long.yaml
AtmoTether-v0:
  n_timesteps: !!float 5e6
  policy: MlpPolicy
  n_envs: 32
  normalize: {norm_obs: true, norm_reward: true, gamma: 0.9999}
  # The stress suite's plant and bulge (density 0.7-1.3, r_cp and I_p +/-15%, bulge 0-40%) with the default
  # (bulge-tracking) thrust, offsets to +/-15 km (the suite's go to 20 km, from where no controller we have
  # recovers a start below: docs/robustness.md), a quarter of the starts untrimmed. The LQR agent's slew limit
  # is the agent's too (agents/controllers/sb3.py).
  env_kwargs:
    altitude_offset_km: 15.0
    density_scale_range: [0.7, 1.3]
    bulge_amplitude_range: [0.0, 0.4]
    r_cp_scale_range: [0.85, 1.15]
    I_p_scale_range: [0.85, 1.15]
    untrimmed_start_probability: 0.25
    action_rate_limit_per_s: 0.1
  n_steps: 256
  batch_size: 2048
  n_epochs: 5
  gamma: 0.9999               # a 5,000 s horizon: the stress losses in denser air come 4,300-6,800 s in
  gae_lambda: 0.995
  learning_rate: lin_3e-5
  clip_range: 0.1
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=[128, 128], activation_fn=nn.Tanh, log_std_init=-4.0)"
expert_init:
  expert_steps: 262144       # 8,192 steps (4,096 s) in each of the 32 environments
  command_noise: 0.05
  bc_epochs: 20
  bc_batch_size: 512
  bc_learning_rate: !!float 1e-3
  dagger_rounds: 3
  dagger_steps: 131072
  log_std: -2.3               # exploration: sigma 0.1 in lambda, which the LQR survives as often as without noise
  log_std_final: -4.0         # ... falling to 0.018 at 4M steps, held there: not learned
  log_std_anneal_steps: 4000000
  freeze_normalization: true
  critic_warmup_steps: 983040  # 120 rollouts: the longer discount's values take longer to learn
  bc_weight: 1.0
  bc_anneal_steps: 3000000
  bc_steps_per_rollout: 10
