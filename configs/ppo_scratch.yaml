# PPO on AtmoTether-v0 from scratch, the standard protocol (no expert), in the rl-baselines3-zoo format:
#   python -m rl_zoo3.train --algo ppo --env AtmoTether-v0 --gym-packages tether_env --conf-file configs/ppo_scratch.yaml
# and with this project's trainer (atmotether train --config configs/ppo_scratch.yaml --seed 0).
AtmoTether-v0:
  n_timesteps: !!float 1e7
  policy: MlpPolicy
  n_envs: 32
  normalize: {norm_obs: true, norm_reward: true, gamma: 0.9995}
  # The training distribution of configs/ppo.yaml (the LQR holds 94% of it, docs/training.md): whole-orbit
  # episodes of the default plant and bulge, offsets to +/-10 km, a quarter of the starts untrimmed and 30%
  # with the thrust held; the LQR agent's slew limit, which the agent keeps (agents/controllers/sb3.py).
  env_kwargs:
    untrimmed_start_probability: 0.25
    held_thrust_probability: 0.3
    action_rate_limit_per_s: 0.1
  vec_env_wrapper:
    - agents.workbench.shaping.PotentialShaping: {altitude: 100, gamma: 0.9995}  # training-only shaping
  n_steps: 512
  batch_size: 4096
  n_epochs: 10
  # The discount for a 0.5 s period: 1 / (1 - gamma) = 2,000 steps (1,000 s), the order of the tether's slow
  # swing; GAE's lambda keeps the advantage's horizon near it.
  gamma: 0.9995
  gae_lambda: 0.99
  learning_rate: lin_2e-4
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.Tanh, log_std_init=-2.5)"
