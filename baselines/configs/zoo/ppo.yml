# RL Baselines3 Zoo hyperparameters for PPO on the sddc-gym envs (keyed by env id, as the zoo wants).
#
#   python -m rl_zoo3.train --algo ppo --env SDDC-ArmForklift-v0 --gym-packages sddc_gym \
#       -conf baselines/configs/zoo/ppo.yml -n 4096
#
# Entries:
#   SDDC-ArmForklift-v0        proven profile (T = 0.005 s, 1600-step episodes), obs_mode full (the env's default).
#   SDDC-ArmForklift-Paper-v0  paper profile (T = 0.05 s, 160-step episodes), obs_mode forklift (one-hot forklift
#                              state, what train.py trains by default), via env_kwargs.
# The zoo reads one entry per env id, so the forklift observation mode of SDDC-ArmForklift-v0 is a command-line
# override rather than a second entry:  ... --env SDDC-ArmForklift-v0 ... --env-kwargs obs_mode:"'forklift'"
#
# Per-episode safety cost: the zoo (SB3 make_vec_env) wraps Monitor FIRST and env_wrapper OUTSIDE it, so
# `env_wrapper: sddc_gym.wrappers.EpisodeCostWrapper` leaves the Monitor without info["episode_cost"]
# (KeyError at the first episode end). baselines.config.zoo.episode_cost_monitor re-orders to
# Monitor(EpisodeCostWrapper(env)): <log folder>/ppo/<env>_<n>/0.monitor.csv gets an `episode_cost` column
# (the episode's summed cost: violating steps, can exceed 1).
# gamma = alpha = 0.8: the instance's discount (the return is -J / (1 - alpha), docs/model.md, section 5).

SDDC-ArmForklift-v0: &ppo
  policy: MlpPolicy
  n_envs: 2
  n_timesteps: !!float 2e5
  n_steps: 1024               # per env: 2 x 1024 = 2048 transitions per rollout
  batch_size: 256
  n_epochs: 10
  learning_rate: !!float 1e-3
  gamma: 0.8
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=[64, 64])"
  env_wrapper: baselines.config.zoo.episode_cost_monitor
  monitor_kwargs: "dict(info_keywords=('episode_cost',))"

SDDC-ArmForklift-Paper-v0:
  <<: *ppo
  n_envs: 8
  n_timesteps: !!float 6e4
  n_steps: 256                # per env: 8 x 256 = 2048 transitions per rollout
  env_kwargs:
    obs_mode: forklift
