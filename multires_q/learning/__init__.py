"""The learning kernels: one level's environment, TD targets, the batched Q-learner, the Monte
Carlo test, the composite agent, planning, exact bounds and the exact failure map.

Imported by module (`from multires_q.learning import qlearning`); docs/architecture.md lists the
modules of every layer.
"""
