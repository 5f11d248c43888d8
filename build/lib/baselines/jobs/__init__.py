"""Run management: training runs and their folders, exact resume, the process and Ray backends, the evaluation pipeline."""
