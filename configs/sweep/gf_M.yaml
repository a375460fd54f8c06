# @package _global_
# The method's two knobs: python experiments/run.py +sweep=gf_M
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      discretization.g_f: 0.1,0.2,0.25,0.5
      discretization.M: 2,3,4
