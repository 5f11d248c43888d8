# PPO on the reward only (RL-Zoo style: one file per baseline).
# gamma is not set here: it is forced to the instance's alpha (0.8) so that the
# return is -J / (1 - alpha) (docs/model.md, section 5).
algo: ppo
policy: MlpPolicy
n_envs: 8
n_timesteps: 60000
checkpoint_freq: 10000        # timesteps between checkpoints (learning curves)
hyperparams:
  n_steps: 256                # per env: 8 x 256 = 2048 transitions per rollout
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
