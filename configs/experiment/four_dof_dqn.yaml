# @package _global_
# DQN (multires_q.agents.dqn) on the four-variable continuous task of experiment=four_dof: the same
# box, goal c_l = 0.2, final band +-0.002, step h^3 = (0.08, 0.02, 0.004, 0.02), step cap, goal
# reward and Monte Carlo test. A c_l table at h^3 would hold 7.7e8 vertices, so c_l is read from a
# coarse lattice (121,275 vertices) by tensor-cubic interpolation: within 4.3e-6 of the panel
# plant at 400 random shapes (docs/results.md "Function approximation in four dimensions").
# The settings are the best of the sweep on the tuning seeds (benchmarks/function_approximation.json).
defaults:
  - four_dof
  - _self_
name: four_dof_dqn
learner: dqn
dqn:
  table_spacing: [0.8, 0.25, 0.02, 0.25]
  cl_interpolation: cubic
  total_steps: 2304000            # the hierarchy's budget: 2.29 M transitions per seed over its 3 levels
  chunks: 5                      # snapshots tested (each 1,000 runs x 5 seeds of up to 2,250 steps)
  buffer_size: 200000
  target_every: 500
  eps_decay_fraction: 0.3
