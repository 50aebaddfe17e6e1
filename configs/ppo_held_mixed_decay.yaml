# configs/ppo_held_mixed_explore.yaml with a decaying exploration noise instead of a learned one: the policy's
# standard deviation is 0.1 in lambda (log_std -2.3) at the start and falls linearly to 0.018 (-4, the
# configs/ppo_held_mixed.yaml level) at 4M steps, then stays; it is not trained. Of the exploring config's five
# seeds one reached 95% on orbit_held and three collapsed at 4M steps before recovering to lower levels
# (docs/training.md); this explores early as it does and fine-tunes the last million steps as the stable
# recipe does.
#   atmotether train --config configs/ppo_held_mixed_decay.yaml --seed 0
# rl-baselines3-zoo reads only the AtmoTether-v0 entry (it ignores expert_init) and trains the same PPO from
# scratch, in its format:
#   python -m rl_zoo3.train --algo ppo --env AtmoTether-v0 --gym-packages tether_env --conf-file configs/ppo_held_mixed_decay.yaml
AtmoTether-v0:
  n_timesteps: !!float 5e6
  policy: MlpPolicy
  n_envs: 32
  normalize: {norm_obs: true, norm_reward: true, gamma: 0.9995}
  # Every episode with the thrust held (the orbit_held suite's law), offsets to +/-10 km, a quarter of the
  # starts untrimmed. The LQR agent's slew limit is the agent's too (agents/controllers/sb3.py).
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
  # The cloning distribution: configs/ppo.yaml's environments (its thrust law and held share) over the ones above.
  env_kwargs: {thrust_law: bulge_tracking, held_thrust_probability: 0.3}
