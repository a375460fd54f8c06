# @package _global_
# Jobs of a multirun in parallel local processes (hydra-joblib-launcher).
defaults:
  - override /hydra/launcher: joblib
hydra:
  launcher:
    n_jobs: 2
