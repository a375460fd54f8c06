"""The plant: NACA 4-digit geometry and the doublet panel method, its lift tables (fit, batches,
workers) and their cache.

Imported by module (`from multires_q.aero import panel`); docs/architecture.md lists the
modules of every layer.
"""
