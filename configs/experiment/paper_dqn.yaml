# @package _global_
# DQN (multires_q.agents.dqn) on the continuous-shape environment, the same goal band, Monte Carlo test
# and seeds as the multiresolution agent; summary.json holds its learning curve and final success.
name: paper_dqn
learner: dqn
