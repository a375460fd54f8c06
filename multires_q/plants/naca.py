"""The NACA 4-digit section's axes, shared by the airfoil plants (`panel`, `neuralfoil`)."""

from __future__ import annotations

from multires_q.plants.base import Axis

# Declared bounds: where the NACA 4-digit geometry and the aerodynamic models are defined
# (`aero.airfoil.validate_naca4` checks the sections themselves).
AXES = (Axis("thickness", 0.5, 40.0, "% chord"), Axis("camber", -10.0, 10.0, "% chord"),
        Axis("camber_position", 0.05, 0.95, "x/c"), Axis("alpha_deg", -30.0, 30.0, "deg"))
AXIS_NAMES = tuple(a.name for a in AXES)
