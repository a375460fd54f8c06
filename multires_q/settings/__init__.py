"""The typed Hydra schema with its validation, the one adapter from it to the library, size limits,
and the configured plant and its tables.

Modules: adapter, limits, plant_table, schema, validation. Imported by module (`from
multires_q.settings import adapter`).
"""
