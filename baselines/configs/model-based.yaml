# The model-based certified learner (baselines/learners/model_based.py): uniform exploration over forklift
# actions and power levels, counts of transitions and outages, per-entry anytime confidence bounds
# (level delta, union bound over all N L + 2 M N^2 tails), then the oracle on the pessimistic model after
# every rollout (n_envs x n_steps = 2048 env steps). No gradient steps: the PPO arguments other than n_steps
# are unused. Obs mode forklift, next_state norm only.
algo: model-based
policy: MlpPolicy             # a table on the one-hot forklift state (TablePolicy)
n_envs: 8
n_timesteps: 60000
checkpoint_freq: 10000
hyperparams:
  n_steps: 256                # env steps per sub-env between two pessimistic solves
learner:                      # model-based's own options (defaults: baselines.learners.registry.ModelBasedOptions)
  delta: 0.05                 # certified for the true instance with probability >= 0.95
  prior: 0.5                  # pseudo-count of the point estimates (not of the bounds)
  anytime: true               # time-uniform (beta-binomial mixture) bounds: valid at the data-dependent final count
  margin: 1.0e-6              # robust rows held at threshold - margin
  oracle_time_limit: 10.0     # seconds per oracle solve (docs/baselines.md: 10 s gave the 60 s design in every case measured)
