# Ablation of configs/ppo_light.yaml's expert initialisation (docs/training.md, "What each piece adds"):
# the DAgger clone fine-tuned by PPO for 1M steps with VecNormalize's running statistics, no critic warm-up, no
# cloning term.
#   atmotether train --config configs/ablation/ppo_finetune_running.yaml --seed 0
AtmoTether-v0:
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  n_envs: 32
  normalize: {norm_obs: true, norm_reward: true, gamma: 0.999}
  # The training distribution: whole-orbit episodes of the default plant and bulge, offsets to +/-10 km, a
  # quarter of the starts untrimmed and 30% with the thrust held (the paper's law); the LQR holds 94% of it
  # (docs/training.md). The LQR agent's slew limit is the agent's too (agents/controllers/sb3.py).
  env_kwargs:
    untrimmed_start_probability: 0.25
    held_thrust_probability: 0.3
    action_rate_limit_per_s: 0.1
  n_steps: 256
  batch_size: 2048
  n_epochs: 5
  gamma: 0.999
  gae_lambda: 0.98
  learning_rate: lin_3e-5
  clip_range: 0.1
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=[128, 128], activation_fn=nn.Tanh, log_std_init=-4.0)"
expert_init:
  expert_steps: 65536        # 2,048 steps (1,024 s) in each of the 32 environments
  command_noise: 0.05
  bc_epochs: 10
  bc_batch_size: 512
  bc_learning_rate: !!float 1e-3
  dagger_rounds: 1
  dagger_steps: 65536
  log_std: -4.0
  freeze_normalization: false
  critic_warmup_steps: 0
  bc_weight: 0.0
  bc_anneal_steps: 1000000
  bc_steps_per_rollout: 10
