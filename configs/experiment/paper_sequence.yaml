# @package _global_
# The operational stage through a series of lift requirements (the paper's reference [6]):
# c_l = 0.2 -> 0.4 -> 0.1, each held for its dwell time. One hierarchy is learned per distinct
# goal (the paper's Tables I-III otherwise), then a batch of starts flies the whole sequence
# through the default actuator (operational.*). All three goals lie inside the c_l range
# of the default domain's level-1 vertices (about 0.00-0.71); a goal outside it fails before
# any learning, naming the goal and the range.
name: paper_sequence
operational:
  goals: [0.2, 0.4, 0.1]
  dwell_s: [15.0, 15.0, 15.0]
baseline:
  enabled: false               # the single-resolution baseline is not part of the sequence
evaluation:
  ceiling_runs: 0              # nor the optimal-policy ceiling
