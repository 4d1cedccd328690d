"""Optuna search over the backoff threshold, the reward weights and the learning hyperparameters."""
