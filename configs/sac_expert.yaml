# SAC on AtmoTether-v0 initialised on the reference LQR: the actor cloned with one DAgger round (its log
# standard deviation cloned towards exp(-4)), the observation statistics frozen, the replay buffer pre-filled
# with the expert's transitions, a critic warm-up before the actor moves, then a cloning term towards the expert
# that fades over the run (agents/workbench/expert.py).
#   atmotether train --config configs/sac_expert.yaml --seed 0
# rl-baselines3-zoo reads only the AtmoTether-v0 entry and trains the same SAC from scratch:
#   python -m rl_zoo3.train --algo sac --env AtmoTether-v0 --gym-packages tether_env --conf-file configs/sac_expert.yaml
AtmoTether-v0:
  n_timesteps: !!float 1e5
  policy: MlpPolicy
  n_envs: 8
  normalize: {norm_obs: true, norm_reward: false}
  # The training distribution of configs/ppo.yaml (the LQR holds 94% of its evaluation episodes).
  env_kwargs:
    untrimmed_start_probability: 0.25
    held_thrust_probability: 0.3
    action_rate_limit_per_s: 0.1
  learning_rate: lin_3e-5
  buffer_size: 300000
  batch_size: 256
  learning_starts: 1000
  gamma: 0.999
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  ent_coef: !!float 1e-4
  policy_kwargs: "dict(net_arch=[128, 128])"
expert_init:
  expert_steps: 65536
  command_noise: 0.05
  bc_epochs: 10
  bc_batch_size: 512
  bc_learning_rate: !!float 1e-3
  dagger_rounds: 1
  dagger_steps: 65536
  log_std: -4.0
  freeze_normalization: true
  prefill_buffer: true
  critic_warmup_steps: 20000
  # Without the term, the first 20,000 steps of SAC's actor updates lose the clone (docs/training.md).
  bc_weight: 1.0
  bc_anneal_steps: 100000
  bc_steps_per_rollout: 1    # a rollout is train_freq = 1 step of each environment: one step per SAC update
