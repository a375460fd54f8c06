# @package _global_
# The goal sequence of experiment=paper_sequence (c_l = 0.2 -> 0.4 -> 0.1, no baseline, no
# ceiling) on the four-variable domain of experiment=four_dof: one hierarchy per goal, then 200
# starts per seed fly the three segments. Level 1 moves thickness by 2 % chord a step at 1 %
# chord/s, so segments take longer than in 2-D: each dwell covers the largest settling time
# measured for its segment (docs/operational.md "Goal sequences in more dimensions"): at most
# 39.7 / 16.1 / 21.7 s.
defaults:
  - four_dof
  - paper_sequence
  - _self_
name: four_dof_sequence
operational:
  dwell_s: [40.0, 20.0, 25.0]
