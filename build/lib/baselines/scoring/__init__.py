"""Scoring: Monte Carlo and exact scores of policies, the reference policies, tables and plots."""
