# @package _global_
# Jobs of a sweep in parallel local processes.
defaults:
  - override /hydra/launcher: joblib
hydra:
  launcher:
    n_jobs: 2
