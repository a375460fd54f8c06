# @package _global_
# Four morphing dimensions (thickness, camber, max-camber position, angle of attack),
# goal c_l = 0.2 (goal.value), 2N = 8 actions, bands +-0.05 / 0.01 / 0.002 as in the paper.
# The goal set is a 3-D surface that crosses the whole domain, so each refined level is a patch
# of it chosen by a cost and capped (area.choose_area; docs/method.md "More than two state
# variables"). Single resolution at the finest spacing: ~7.7e8 states, counted, not trained.
name: four_dof
airfoil:
  axes: [thickness, camber, camber_position, alpha_deg]
  lower: [10.0, 0.0, 0.2, -2.0]
  upper: [18.0, 5.0, 0.6, 4.0]
discretization:
  h: [2.0, 0.5, 0.1, 0.5]        # level 1: 5 x 11 x 5 x 13 = 3,575 states; h^3 = (0.08, 0.02, 0.004, 0.02)
  g_f: 0.2
  M: 3
  # The goal section nearest the middle of the domain (the shortest worst-case morph), so the
  # patches lie inside the domain: |c_m,c/4| (moment) puts them on the camber = 0 face, where
  # a random step leaves the domain (Q* composite ceiling 0.89 instead of 0.96, measured).
  area_cost: shape_distance
  area_reference: [14.0, 2.5, 0.4, 1.0]
  area_cap: 40000                # >= one patch, (2 / g_f + 1)^4 = 14,641 states
agent:
  episodes_per_level: 50000      # the patches hold ~31,000 states each
  record_every: 2500
num_envs: 16                     # parallel episodes per learner (docs/method.md "Parallel episodes")
operational:
  tabu: 8                        # no state cycle of 9 moves or fewer: no chattering (2M - 1 = 5)
  cl_interpolation: cubic        # coarse N-D cells: multilinear c_l misses by up to ~5e-4
