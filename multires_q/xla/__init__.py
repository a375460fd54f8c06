"""What the XLA:CPU backend needs from us: compiled programs kept on disk (aot) and loop kernels.

Imported by module (`from multires_q.xla import aot`); docs/architecture.md lists the modules of
every layer.
"""
