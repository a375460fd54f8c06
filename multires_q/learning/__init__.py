"""The learning kernels: one level's environment, TD targets, the batched Q-learner, the Monte
Carlo test, the composite agent, planning, exact bounds and the exact failure map.

Modules: bounds, composite, evaluate, failures, learner, level_env, planning, qlearning,
step, streaming, td. Imported by module (`from multires_q.learning import bounds`).
"""
