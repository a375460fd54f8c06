# @package _global_
# The paper's numerical example (Tables I-IV, Figs. 6-7) plus the single-resolution baseline.
name: paper
