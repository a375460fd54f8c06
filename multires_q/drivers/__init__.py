"""Host drivers over the kernels: training with checkpoints, the optimal-policy ceiling.

Modules: ceiling, training. Imported by module (`from multires_q.drivers import
ceiling`).
"""
