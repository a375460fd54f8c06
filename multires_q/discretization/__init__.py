"""The paper's grids (Eqs. 2-12): uniform N-D levels, sparse levels, refinement, the hierarchy and
its cross-level maps.

Imported by module (`from multires_q.discretization import crosslevel`); docs/architecture.md
lists the modules of every layer.
"""
