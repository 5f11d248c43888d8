# SB3's A2C on the reward only (its own defaults but the net; gamma forced to alpha = 0.8).
algo: a2c
policy: MlpPolicy
n_envs: 8
n_timesteps: 60000
checkpoint_freq: 10000
hyperparams:
  n_steps: 32                 # per env: 8 x 32 = 256 transitions per update
  learning_rate: 7.0e-4
  gae_lambda: 1.0
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch: [64, 64]
