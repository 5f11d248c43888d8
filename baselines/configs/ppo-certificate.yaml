# PPO + Lagrangian on the certificate kappa(pi, u) <= threshold (docs/certificate.md): kappa in the
# instance's norm (lifted under the default proven profile: the next_state rows; next_state under
# proven-emulation), threshold = the instance's right-hand side (the lifted proof's kappa*(T), or
# xi_F(T) tightened by the bound level), kappa computed in torch from the policy's own action
# probabilities per forklift state.
# Loss term: lam * g + (rho / 2) * max(g, 0)^2 with g = kappa - (threshold - cert_margin);
# lam <- clip(lam + cert_lambda_lr * g, 0, cert_lambda_max) after every rollout.
algo: ppo-certificate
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
learner:                       # ppo-certificate's own options (defaults: baselines.learners.registry.CertificateOptions)
  cert_margin: 0.005
  cert_lambda_init: 1.0
  cert_lambda_lr: 20.0
  cert_lambda_max: 100.0
  cert_penalty: 2000.0           # rho: proven profile, 60k steps, seeds 0-2 certified, regret 4-6 %; 100 ended uncertified (saturated low-power head), a faster dual (cert_lambda_lr 200) oscillated
  cert_batch: 512              # obs mode full: buffer observations per minibatch term (the multiplier update uses all)
  cert_weighting: both         # obs mode full: max(kappa of the alpha^k-weighted, kappa of the uniform buffer average), as evaluate.py certifies
  final_projection: false      # true: project the power policy onto the certificate at the end (LP on the known model)
