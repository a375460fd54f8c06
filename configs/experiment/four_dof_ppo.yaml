# @package _global_
# PPO (multires_q.agents.ppo, PureJaxRL style) on the four-variable continuous task of
# experiment=four_dof: the same task, c_l table and Monte Carlo test as experiment=four_dof_dqn.
# The settings are the best of the sweep on the tuning seeds (benchmarks/function_approximation.json).
defaults:
  - four_dof
  - _self_
name: four_dof_ppo
learner: ppo
ppo:
  table_spacing: [0.8, 0.25, 0.02, 0.25]
  cl_interpolation: cubic
  total_steps: 2293760            # the hierarchy's budget: 2.29 M transitions per seed over its 3 levels
  chunks: 5                      # snapshots tested (each 1,000 runs x 5 seeds of up to 2,250 steps)
  num_envs: 64
  num_steps: 128
