# @package _global_
# The minimum-drag section with the required lift in three dimensions: thickness, camber and
# angle of attack (NACA x4xx, viscous plant NeuralFoil at Re 1e6), goal c_l = 0.2, each finer
# level where the goal set has the least c_d. Along c_l = 0.2 c_d rises with thickness, so the
# minimum lies on the thickness = 10 % face of the box: the finest patch touches that face,
# where a random action of the Monte Carlo test can leave the domain (docs/plants.md).
name: min_drag_3d
plant:
  kind: neuralfoil
airfoil:
  axes: [thickness, camber, alpha_deg]
  lower: [10.0, 0.0, -2.0]
  upper: [18.0, 5.0, 4.0]
discretization:
  h: [1.0, 0.5, 0.5]             # level 1: 9 x 11 x 13 = 1,287 states; h^3 = (0.04, 0.02, 0.02)
  g_f: 0.2
  M: 3
  area_cost: c_d
  area_cap: 1331                 # one patch, (2 / g_f + 1)^3 = 1,331 states: around the single cheapest goal
  area_final: true               # the finest goals too: the cheapest of the goal set
agent:
  episodes_per_level: 20000
  record_every: 1000
num_envs: 16
evaluation:
  optimum: true
  optimum_h: [0.04, 0.02, 0.02]  # the finest level's lattice of the whole box (brute force)
operational:
  enabled: false
baseline:
  enabled: false
