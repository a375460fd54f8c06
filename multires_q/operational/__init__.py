"""The operational stage: the learned composite policy flown in time through actuator dynamics,
and what its flights measure.

Modules: dynamics, flight, summary. Imported by module (`from multires_q.operational import
flight`).
"""
