# @package _global_
# submitit's local executor: the SLURM code path, run as local processes (used by the tests).
defaults:
  - override /hydra/launcher: submitit_local
hydra:
  launcher:
    timeout_min: 60
    cpus_per_task: 1
    nodes: 1
    tasks_per_node: 1
    mem_gb: 4
