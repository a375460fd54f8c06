"""The paper's grids (Eqs. 2-12): uniform N-D levels, sparse levels, refinement, the hierarchy and
its cross-level maps, and the interpolation stencils on a level's lattice.

Modules: area, crosslevel, grid, hierarchy, refine, sparse, stencil. Imported by module
(`from multires_q.discretization import crosslevel`).
"""
