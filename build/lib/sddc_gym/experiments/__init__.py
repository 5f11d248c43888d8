"""Experiments: reproduction of the paper's Section VI (``python -m sddc_gym.experiments.paper``)."""
