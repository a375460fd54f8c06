# @package _global_
# Three morphing dimensions (thickness, camber, max-camber position) at alpha = 0,
# goal c_l = 0.2 (goal.value), 2N = 6 actions, bands +-0.05 / 0.01 / 0.002 as in the paper.
# The goal set is a surface across the domain: each refined level is a cost-chosen, capped patch
# of it (area.choose_area; docs/method.md "More than two state variables"). Single resolution
# at the finest spacing: ~1.0e7 states, counted, not trained.
name: three_dof
airfoil:
  axes: [thickness, camber, camber_position]
  lower: [10.0, 0.0, 0.2]
  upper: [18.0, 5.0, 0.6]
discretization:
  h: [1.0, 0.5, 0.05]            # level 1: 9 x 11 x 9 = 891 states; h^3 = (0.04, 0.02, 0.002)
  g_f: 0.2
  M: 3
  area_cost: shape_distance      # the goal section nearest the middle of the domain
  area_reference: [14.0, 2.5, 0.4]
  area_cap: 8000                 # >= one patch, (2 / g_f + 1)^3 = 1,331 states
agent:
  episodes_per_level: 20000
  record_every: 1000
num_envs: 16
operational:
  tabu: 8                        # no state cycle of 9 moves or fewer: no chattering (2M - 1 = 5)
  cl_interpolation: cubic        # coarse N-D cells: multilinear c_l misses by up to ~5e-4
