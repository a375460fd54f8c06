"""The typed Hydra schema and its validation, the one adapter from it to the library, size limits,
and the configured plant and its tables.

Imported by module (`from multires_q.settings import adapter`); docs/architecture.md lists the
modules of every layer.
"""
