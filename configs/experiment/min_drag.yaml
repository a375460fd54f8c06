# @package _global_
# The minimum-drag section with the required lift: camber and angle of attack of a 12 % NACA
# x4xx section on the viscous plant (NeuralFoil, Re 1e6), goal c_l = 0.2, each finer level placed
# where the goal set has the least c_d. Along c_l = 0.2 the minimum of c_d lies inside the box
# (about alpha +0.5 deg, camber 1.2 %), so the finest patch sits away from the faces.
# evaluation.optimum compares c_d where the composite agent ends with the brute-force minimum
# over the goal set on the finest level's lattice of the whole box.
name: min_drag
plant:
  kind: neuralfoil
airfoil:
  axes: [camber, alpha_deg]
  lower: [0.0, -2.0]
  upper: [5.0, 4.0]
  thickness: 12.0
discretization:
  h: [0.5, 0.5]                  # level 1: 11 x 13 = 143 states; h^3 = (0.02, 0.02)
  g_f: 0.2
  M: 3
  area_cost: c_d                 # each finer level where the goal set has the least drag
  area_cap: 400                  # >= one patch, (2 / g_f + 1)^2 = 121 states
  area_final: true               # the finest goals too: the cheapest of the goal set
evaluation:
  optimum: true
operational:
  enabled: false
baseline:
  enabled: false
