"""The experiment driver: the paper's pipeline, the single-resolution baseline, flights, goal
sequences, the function approximators (DQN, PPO), the command line.

Imported by module (`from multires_q.experiment import cli`); docs/architecture.md lists the
modules of every layer.
"""
