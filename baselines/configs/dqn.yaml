# SB3's DQN on the flattened action Discrete(M x L) (forklift action x power level: flat k = a L + l;
# sddc_gym.wrappers.FlattenActionWrapper, VecFlattenAction for the training VecEnv), reward only.
algo: dqn
policy: MlpPolicy
n_envs: 8
n_timesteps: 60000
checkpoint_freq: 10000
hyperparams:
  buffer_size: 50000
  learning_starts: 2048
  batch_size: 64
  learning_rate: 1.0e-3
  train_freq: 256             # vector steps per rollout (8 x 256 = 2048 env steps; one resume point each)
  gradient_steps: 64
  target_update_interval: 2048
  exploration_fraction: 0.3
  exploration_final_eps: 0.05
  policy_kwargs:
    net_arch: [64, 64]
