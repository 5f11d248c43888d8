"""Configuration: the baselines' config files, the instances and training envs they describe, the RL Zoo hook."""
