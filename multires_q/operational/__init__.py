"""The operational stage: the learned composite policy flown in time through actuator dynamics,
and what its flights measure.

Imported by module (`from multires_q.operational import flight`); docs/architecture.md lists
the modules of every layer.
"""
