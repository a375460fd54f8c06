# @package _global_
# The single-resolution baseline alone: finest spacing over the whole domain, same episode budget.
name: paper_single_resolution
learner: single_resolution
