# sb3-contrib's RecurrentPPO (LSTM actor and critic) on the reward only; PPO settings as ppo.yaml.
algo: recurrent-ppo
policy: MlpPolicy             # here: sb3-contrib's MlpLstmPolicy (LSTM actor and critic)
n_envs: 8
n_timesteps: 60000
checkpoint_freq: 10000
hyperparams:
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  learning_rate: 1.0e-3
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch: [64, 64]
    lstm_hidden_size: 64
