# @package _global_
# The paper's state (thickness, camber) driven to c_l = 0.2 within +-1e-4 (five levels, bands
# 0.05 / 0.01 / 0.002 / 0.0004 / 0.00008), with tables accurate enough for that to mean
# something: every c_l from the Richardson step of 200 and 400 panels, within 5e-5 of the
# converged inviscid reference (640 / 1,280 panels; checked by `benchmark.py precision`). Each
# refined level is one patch (121 states) around the goal section nearest the middle of the
# domain, so the whole hierarchy holds fewer than 3,000 state-action pairs.
name: paper_precision
panel:
  n_panels: [200, 400]
discretization:
  h: [0.5, 0.5]                  # level 1: 17 x 11 = 187 states; h^5 = 0.0008 % chord
  g_f: 0.2
  M: 5
  area_cost: shape_distance
  area_reference: [14.0, 2.5]
  area_cap: 121                  # one patch, (2 / g_f + 1)^2 states
operational:
  enabled: false
baseline:
  enabled: false
