# @package _global_
# The goal sequence of experiment=paper_sequence (c_l = 0.2 -> 0.4 -> 0.1, no baseline, no
# ceiling) on the three-variable domain of experiment=three_dof: one hierarchy per goal, then
# 200 starts per seed fly the three segments. Level 1 moves thickness by 1 % chord a step at
# 1 % chord/s, so segments take longer than in 2-D: each dwell covers the largest settling time
# measured for its segment (docs/operational.md "Goal sequences in more dimensions"; measured
# 21.5 / 11.9 / 6.8 s).
defaults:
  - three_dof
  - paper_sequence
  - _self_
name: three_dof_sequence
operational:
  dwell_s: [25.0, 15.0, 10.0]
