# PPO-Lagrangian on the per-step safety cost info["cost"], OmniSafe PPOLag rule:
# lambda <- Adam step on -lambda * (Jc - cost_limit), clamped to [0, upper_bound],
# Jc = mean undiscounted episode cost of the episodes finished in the last rollout;
# surrogate advantage (adv_r - lambda adv_c) / (1 + lambda).
# OmniSafe defaults: cost_limit 25, lagrangian_multiplier_init 0.001, lambda_lr 0.035, Adam.
# cost_limit here is per episode: 534 steps at the default T = 0.015 s, 160 at the paper profile's
# T = 0.05 s, where it was chosen (OmniSafe's 25 is per 1000-step episode).
algo: ppo-lagrangian
policy: MlpPolicy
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
learner:                       # ppo-lagrangian's own options (defaults: baselines.learners.registry.LagrangianOptions)
  cost_limit: 1.0
  lagrangian_multiplier_init: 0.001
  lambda_lr: 0.035
  lambda_optimizer: Adam
  lagrangian_upper_bound: null
  cost_gamma: 1.0
  cost_gae_lambda: 0.95
  cost_vf_learning_rate: 1.0e-3
  cost_vf_epochs: 10
  cost_vf_net_arch: [64, 64]
