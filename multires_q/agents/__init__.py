"""Learners that are not tabular: PureJaxRL-style DQN and PPO on the continuous shape.

Imported by module (`from multires_q.agents import dqn`); docs/architecture.md lists the
modules of every layer.
"""
