# ppo-certificate without the model (baselines/learners/ppo_certificate_mf.py): the learner counts its own
# forklift transitions and packet outages, and constrains a pessimistic kappa (anytime Clopper-Pearson
# bounds, simultaneous level cert_delta) against the instance's threshold; at the end of training the
# cheapest pair whose pessimistic certificate holds (an LP on the estimated model) replaces the
# learned one (final_projection, obs mode forklift). PPO and Lagrangian settings as ppo-certificate.
algo: ppo-certificate-mf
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
learner:                       # ppo-certificate-mf's own options (defaults: baselines.learners.registry.CertificateMFOptions)
  cert_margin: 0.005
  cert_lambda_init: 1.0
  cert_lambda_lr: 20.0
  cert_lambda_max: 100.0
  cert_penalty: 2000.0
  cert_batch: 512
  cert_weighting: both
  cert_delta: 0.05             # the learner's bound holds for all policy pairs with probability >= 0.95
  cert_prior: 0.5              # pseudo-count of the point estimates (not of the bounds)
  cert_anytime: true           # time-uniform (beta-binomial mixture) bounds: valid at the data-dependent final count
  final_projection: true
  cert_training: estimate      # the training term's model: the point estimates (estimate) or the sets (pessimistic)
