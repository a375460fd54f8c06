# @package _global_
# A run in seconds: coarse levels, few episodes, few seeds. For tests and a first look.
name: smoke
discretization:
  h: [1.0, 0.5]
  g_f: 0.5
  M: 2
agent:
  episodes_per_level: 200
  record_every: 100
evaluation:
  runs: 100
baseline:
  episodes: 200
num_seeds: 2
num_envs: 8
operational:
  starts: 32
  horizon_s: 20.0
  cl_check_points: 32
