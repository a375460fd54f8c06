"""c_l as a traceable function of a continuous shape: a panel table interpolated, or the solver.

The continuous-shape environment needs c_l at points that need not be grid vertices, inside
jit. Two sources, both `cl_fn(x[N]) -> c_l[]`:
- `LiftGrid` + `interpolate`: the (cached) panel table on a regular lattice, multilinear between
  vertices and exact at them (the default, 2^N gathers per step), or `interpolate_cubic`:
  tensor-product cubic Lagrange on the 4^N lattice points around x (exact at vertices, error
  O(h^4) instead of O(h^2), so a lattice several times coarser than the step spacing serves);
- `solver_lift(config)`: the panel method itself (Richardson 64/128 by default) on every step,
  exact but about a millisecond per call on a CPU -- for checking, not for training.
"""

from __future__ import annotations

from functools import partial
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from multires_q.core.errors import ConfigError
from multires_q.core.precision import default_float
from multires_q.discretization import stencil
from multires_q.discretization.grid import GridLevel
from multires_q.plants.naca import AXIS_NAMES
from multires_q.settings import adapter, schema

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    import numpy.typing as npt


class LiftGrid(NamedTuple):
    """c_l on the vertices of a regular lattice (multilinear interpolation between them)."""

    lower: jax.Array  # float64[N]
    h: jax.Array  # float64[N] lattice spacing
    values: jax.Array  # float64[n_1, ..., n_N] c_l at lower + k h, C order


def lift_grid(grid: GridLevel, cl: npt.ArrayLike) -> LiftGrid:
    """`LiftGrid` of c_l float[S] given at `GridLevel.vertices()` (flat C order)."""
    cl = np.asarray(cl, np.float64)
    if cl.shape != (grid.n_vertices,):
        raise ConfigError(f"cl must have shape ({grid.n_vertices},) like the grid, got {cl.shape}")
    if not np.all(np.isfinite(cl)):
        raise ConfigError("cl has non-finite entries")
    if min(grid.shape) < 2:
        raise ConfigError(f"a lift grid needs >= 2 vertices per axis, got shape {grid.shape}")
    return LiftGrid(jnp.asarray(grid.lower, default_float()), jnp.asarray(grid.h, default_float()),
                    jnp.asarray(cl.reshape(grid.shape)))


def interpolate(table: LiftGrid, x: jax.Array) -> jax.Array:
    """Multilinear c_l at one point x[N] (clamped to the lattice box); exact at vertices."""
    u = (jnp.asarray(x, default_float()) - table.lower) / table.h
    cell = stencil.linear_cell(u, jnp.asarray(table.values.shape) - 1)
    total = jnp.zeros((), default_float())
    for corner, weight in stencil.linear_corners(*cell):  # 2^N corners
        total = total + weight * table.values[tuple(corner)]
    return total


def interpolate_cubic(table: LiftGrid, x: jax.Array) -> jax.Array:
    """Tensor-cubic c_l at one point x[N] (clamped to the lattice box); exact at vertices.

    Per axis the 4-point Lagrange stencil is the one centred on x's cell, shifted inwards at the
    lattice's faces (a one-sided stencil there), so every gathered point is a vertex. Needs
    >= 4 vertices per axis.
    """
    u = (jnp.asarray(x, default_float()) - table.lower) / table.h
    nodes, weight = stencil.cubic_stencil(u, jnp.asarray(table.values.shape) - 1)
    return jnp.sum(weight * table.values[tuple(nodes.T)])


INTERPOLATIONS = {"linear": interpolate, "cubic": interpolate_cubic}


def interpolation(name: str, table: LiftGrid) -> Callable[[jax.Array], jax.Array]:
    """`cl_fn(x[N]) -> c_l[]` of `table` by the named scheme ("linear" or "cubic")."""
    if name not in INTERPOLATIONS:
        raise ConfigError(f"cl_interpolation must be one of {list(INTERPOLATIONS)}, got {name!r}")
    if name == "cubic" and min(table.values.shape) < 4:
        raise ConfigError(f"cl_interpolation='cubic' needs >= 4 table vertices per axis, got "
                          f"shape {table.values.shape}")
    return partial(INTERPOLATIONS[name], table)


def table_lift(cfg: schema.Config, spacing: Sequence[float] | None = None,
               cl_fn: Callable[[np.ndarray], np.ndarray] | None = None) -> LiftGrid:
    """The panel table over the configured box at `spacing` (default: the finest level's h^M).

    `cl_fn(points[K, N]) -> c_l[K]` defaults to the configured plant's goal output
    (`settings.plant_table.goal_table`).
    """
    from multires_q.settings.plant_table import goal_table

    a = cfg.airfoil
    grid = GridLevel(tuple(a.lower), tuple(a.upper), finest_spacing(cfg) if spacing is None
                     else tuple(float(s) for s in spacing))
    cl_fn = cl_fn if cl_fn is not None else goal_table(cfg)
    return lift_grid(grid, cl_fn(grid.vertices()))


def finest_spacing(cfg: schema.Config) -> tuple[float, ...]:
    """h^M = h^1 g_f^(M-1): the spacing of the finest level and of the single-resolution grid."""
    return tuple(adapter.schedule(cfg).spacings[-1])


def solver_lift(cfg: schema.Config) -> Callable[[jax.Array], jax.Array]:
    """`cl_fn(x[N]) -> c_l[]` by the panel method on every call (traceable, float64)."""
    from multires_q.aero import solver

    a = cfg.airfoil
    fixed = a.fixed_values()
    from multires_q.plants.panel import panel_counts

    n_panels = panel_counts(cfg.panel.n_panels, "panel.n_panels")

    def cl_fn(x: jax.Array) -> jax.Array:
        """c_l of the NACA section at state x (the axes not in the state stay fixed)."""
        full = [x[a.axes.index(name)] if name in a.axes
                else jnp.asarray(fixed[name], default_float()) for name in AXIS_NAMES]
        t, m, p, alpha = full
        if isinstance(n_panels, tuple):
            co = solver.lift_coefficients_extrapolated(t, m, p, n_panels=n_panels)
        else:
            co = solver.lift_coefficients(t, m, p, n_panels=n_panels)
        rad = jnp.deg2rad(alpha)
        return co.a_cos * jnp.cos(rad) + co.a_sin * jnp.sin(rad)

    return cl_fn
