"""Ablation sweeps: job records, the paper's tables and their numbers, resuming a sweep (Hydra callbacks)."""
