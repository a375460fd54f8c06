"""Test-only helpers: the NumPy reference the JAX learner matches step for step (used by tests and
benchmarks).

Imported by module (`from multires_q.testing import reference`).
"""
