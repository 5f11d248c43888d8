"""The learners: the SB3 algorithm classes of the baselines, their torch certificate and model estimates, and their registry."""
