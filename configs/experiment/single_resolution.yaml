# @package _global_
# The single-resolution baseline alone: finest spacing over the whole domain, same episode budget.
name: single_resolution
multiresolution: false
