"""Host drivers over the kernels: training with checkpoints, the optimal-policy ceiling.

Imported by module (`from multires_q.drivers import training`); docs/architecture.md lists the
modules of every layer.
"""
