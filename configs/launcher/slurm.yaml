# @package _global_
# One SLURM job per sweep point (hydra-submitit-launcher). Adjust partition/account for your site,
# e.g.  python experiments/run.py -m +sweep=gf_M launcher=slurm hydra.launcher.partition=gpu
defaults:
  - override /hydra/launcher: submitit_slurm
hydra:
  launcher:
    timeout_min: 120
    cpus_per_task: 4
    gpus_per_node: 0
    tasks_per_node: 1
    nodes: 1
    mem_gb: 16
    partition: null
    account: null
    array_parallelism: 32
    # A job that reaches timeout_min (or is preempted) is requeued up to this many times; it
    # reruns in the same job directory and continues from its last finished level.
    max_num_timeout: 3
    setup: []
