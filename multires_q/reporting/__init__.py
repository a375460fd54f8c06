"""What a run leaves behind: summary.json, figures, tables, and sweep aggregation.

Imported by module (`from multires_q.reporting import outputs`); docs/architecture.md lists the
modules of every layer.
"""
