"""The experiment driver: the paper's pipeline, the single-resolution baseline, flights, goal
sequences, the function approximators (DQN, PPO), the command line.

Modules: api, cli, flights, function_approximation, optimum, pipeline, provenance, sequence,
single_resolution. Imported by module (`from multires_q.experiment import cli`).
"""
