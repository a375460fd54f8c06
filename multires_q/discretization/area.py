"""The cost-chosen area of interest (`choose_area`): ranked pseudo-goals, then refinement.

In 3-D and 4-D the pseudo-goals lie on a surface whose bounding box is the whole domain, so the
next region must be chosen. The rule:
  1. Rank. A cost (lower is better; `make_cost`: ``"constant"``, ``"moment"`` = |c_m,c/4|,
     ``"shape_distance"`` = scaled Euclidean distance to a reference shape, or any callable
     ``points[K, N] -> float[K]``) is evaluated at the pseudo-goals only. They are ordered by
     (cost, flat C-order index): ties go to the lower lattice index (axis 0 slowest), so the
     order is deterministic.
  2. Seed. The seeds are the longest prefix of that ranking whose patch holds at most ``cap``
     states; the patch of a seed set is what `refine` makes of it with the same rule (box: the
     seeds' bounding box widened by one level-j step; band: the fine vertices within one
     level-j step of a seed). The prefix is found by bisection; the patch grows with the
     prefix (exactly so when 1/g_f is an integer), and the returned patch is always checked
     against the cap. The next seed in the ranking is the first one left out, so a far-away
     cheap pseudo-goal is never skipped in favour of a near expensive one.
  3. Cap. ``cap=None``: every pseudo-goal seeds, whatever the cost, and the result is exactly
     `refine`'s (in 2-D: today's regions and counts). A cap must hold one patch, the most
     states a single pseudo-goal's patch can have (`patch_states`: 2 level-j steps at
     h^(j+1) on every axis); a smaller cap is a ConfigError before any work.
The pseudo-goals of level j inside the chosen region (``AreaOfInterest.in_patch``) are the
ones that lead into level j+1; without a cap that is every pseudo-goal.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from multires_q.core.errors import ConfigError
from multires_q.discretization.grid import (
    GridLevel,
    check_point_values,
    float_tuple,
    states_bound,
)
from multires_q.discretization.refine import (
    RULES,
    band_codes,
    next_grid,
    pseudo_goal_keys,
    refine_states,
)
from multires_q.discretization.sparse import SparseLevel

COSTS = ("constant", "moment", "shape_distance")


class AreaOfInterest(NamedTuple):
    """The chosen patch: the next level, and which pseudo-goals of this level it serves.

    `seeds` and `in_patch` take the form the pseudo-goals were given in: a bool mask over the
    grid's vertices, or bool[K] over the given multi-indices.

    Attributes:
      states: the next level's vertices (`refine_states` of the seeds).
      seeds: the pseudo-goals that seeded the patch (a prefix of `order`).
      in_patch: the seeds and the pseudo-goals in the next level's box whose nearest fine
        vertex is one of its states (`hierarchy.Level.covers`' test): the goals that lead into
        the next level.
      order: int64[K] the pseudo-goals' flat C-order indices on the grid, best (lowest cost)
        first.
      cost: float64[K] their costs, in `order`.
    """

    states: SparseLevel
    seeds: np.ndarray
    in_patch: np.ndarray
    order: np.ndarray
    cost: np.ndarray


def make_cost(
    name: str,
    *,
    moment_fn: Callable[[np.ndarray], np.ndarray] | None = None,
    reference: npt.ArrayLike | None = None,
    scale: npt.ArrayLike | None = None,
    setting: str = "cost",
) -> Callable[[np.ndarray], np.ndarray]:
    """A named cost ``points[K, N] -> float64[K]`` (lower is better) for `choose_area`.

    Args:
      name: ``"constant"`` (no preference: 0 everywhere), ``"moment"`` (|c_m,c/4| from
        ``moment_fn``, e.g. the panel solver's ``PanelSolution.cm_c4``), or
        ``"shape_distance"`` (``|| (x - reference) / scale ||_2``).
      moment_fn: ``points[K, N] -> c_m,c/4[K]``, required for ``"moment"``.
      reference: the reference shape, one float per axis, required for ``"shape_distance"``.
      scale: per-axis divisor of the distance (None: 1 on every axis), each > 0.
      setting: the setting's name in error messages.
    """
    if name not in COSTS:
        raise ConfigError(f"{setting}={name!r} must be one of {COSTS}")
    if name == "constant":
        return lambda points: np.zeros(len(points))
    if name == "moment":
        if not callable(moment_fn):
            raise ConfigError(
                f"{setting}='moment' needs moment_fn, a callable points[K, N] -> c_m[K]; "
                f"got {moment_fn!r}"
            )
        return lambda points: np.abs(np.asarray(moment_fn(points), dtype=np.float64))
    if reference is None:
        raise ConfigError(f"{setting}='shape_distance' needs a reference shape, got None")
    ref = np.array(float_tuple("reference", reference))
    div = np.ones_like(ref) if scale is None else np.array(
        float_tuple("scale", scale, len(ref)))
    if not np.all(div > 0):
        raise ConfigError(f"scale={tuple(div.tolist())} must be > 0 on every axis")

    def shape_distance(points: npt.ArrayLike) -> np.ndarray:
        """Scaled Euclidean distance of each point to the reference shape."""
        pts = np.asarray(points, dtype=np.float64)
        if pts.shape[-1:] != ref.shape:
            raise ConfigError(
                f"points has shape {pts.shape}; reference has {len(ref)} axes"
            )
        return np.sqrt((((pts - ref) / div) ** 2).sum(-1))

    return shape_distance


def patch_states(h: npt.ArrayLike, h_fine: npt.ArrayLike) -> int:
    """Most states one pseudo-goal's patch can hold: 2 level-j steps at h^(j+1) per axis.

    `h` gives the axes (one float per axis; a scalar is one axis); `h_fine` broadcasts to it.

    A single seed widened by one step h^j on each side spans 2 h^j; at h^(j+1) that is
    ``ceil(2 h^j / h^(j+1)) + 1`` vertices per axis (Eqs. 2, 6), (2 / g_f + 1)^N for an
    integer 1/g_f.
    """
    h = float_tuple("h", h)
    h_f = float_tuple("h_fine", h_fine, len(h))
    return states_bound([0.0] * len(h), [2.0 * x for x in h], h_f)


def check_cap(cap: int | None, h: npt.ArrayLike, h_fine: npt.ArrayLike, name: str = "cap"
              ) -> int | None:
    """A cap on states per level: None, or an integer >= one patch (`patch_states`)."""
    if cap is None:
        return None
    if isinstance(cap, bool) or not isinstance(cap, numbers.Integral) or cap < 1:
        raise ConfigError(f"{name}={cap!r} must be None or an integer >= 1")
    h = float_tuple("h", h)
    h_fine = float_tuple("h_fine", h_fine, len(h))
    one = patch_states(h, h_fine)
    if cap < one:
        raise ConfigError(
            f"{name}={cap!r} is smaller than one patch: a pseudo-goal widened by one step "
            f"h={h} holds up to {one} states at h_fine={h_fine}"
        )
    return int(cap)


def check_cost(cost: Callable[[np.ndarray], np.ndarray] | None) -> None:
    """A cost of the area of interest: None (constant) or a callable points[K, N] -> float[K]."""
    if cost is not None and not callable(cost):
        raise ConfigError(f"cost={cost!r} must be None or a callable points[K, N] -> float[K]")


def _costs(cost, points: np.ndarray) -> np.ndarray:
    """The cost callable (None: constant) at the pseudo-goals, float64[K], checked."""
    check_cost(cost)
    if cost is None:
        return np.zeros(len(points))
    vals = np.asarray(cost(points), dtype=np.float64)
    return check_point_values(vals, points, f"cost={cost!r}", "is not finite")


def choose_area(
    grid: GridLevel,
    pseudo_goal_mask: npt.ArrayLike,
    h_fine: npt.ArrayLike,
    *,
    cost: Callable[[np.ndarray], np.ndarray] | None = None,
    cap: int | None = None,
    rule: str = "box",
    domain_lower: npt.ArrayLike | None = None,
    domain_upper: npt.ArrayLike | None = None,
) -> AreaOfInterest:
    """The next level around the best-ranked pseudo-goals, at most `cap` states.

    The ranking, seeding, cap and tie rules are in the module docstring. With ``cap=None``
    the next level is exactly `refine_states` (``refine``'s region) of every pseudo-goal. Patch
    sizes are counted (box: Eqs. 2-6 on the next box; band: `sparse_band`), never tabled.

    Args:
      grid: the current level's grid.
      pseudo_goal_mask: its pseudo-goals (at least one), as in `pseudo_goal_keys`: a bool
        mask over the grid's vertices or int[K, N] lattice multi-indices.
      h_fine: the next level's spacing (scalar or per axis).
      cost: ``cost(points[K, N]) -> float[K]``, lower is better (`make_cost`); None: constant.
        It is called once, on the pseudo-goals' coordinates only.
      cap: most states of the next level (None: no cap); at least `patch_states`.
      rule: ``"box"`` or ``"band"`` (the patch's shape, as in `refine`).
      domain_lower, domain_upper: the initial domain (as in `refine`).
    Returns:
      AreaOfInterest(states, seeds, in_patch, order, cost).
    """
    if rule not in RULES:
        raise ConfigError(f"rule={rule!r} must be one of {RULES}")
    as_mask = np.asarray(pseudo_goal_mask).dtype == bool
    keys = pseudo_goal_keys(grid, pseudo_goal_mask)
    h_f = float_tuple("h_fine", h_fine, grid.ndim)
    cap = check_cap(cap, grid.h, h_f)
    flat = keys @ grid.strides  # their C-order flat indices on the grid
    vals = _costs(cost, grid.coords_from_multi(keys))
    rank = np.lexsort((flat, vals))  # cost first, then the lattice index: deterministic ties
    order, ranked = flat[rank], vals[rank]
    where = dict(domain_lower=domain_lower, domain_upper=domain_upper)

    def size(k: int) -> int:  # the patch of the k best seeds, counted without tabling a box
        if rule == "box":
            return next_grid(grid, keys[rank[:k]], h_f, **where).n_vertices
        seeds = keys[rank[:k]]
        return len(band_codes(grid, seeds, next_grid(grid, seeds, h_f, **where), None))

    k = len(order)
    if cap is not None and size(k) > cap:
        lo, hi = 1, k - 1  # one seed always fits (check_cap): bisect for the longest prefix
        while lo < hi:
            mid = (lo + hi + 1) // 2
            if size(mid) <= cap:
                lo = mid
            else:
                hi = mid - 1
        k = lo
    best = refine_states(grid, keys[rank[:k]], h_f, rule=rule, **where)
    seeded = np.zeros(len(keys), dtype=bool)
    seeded[rank[:k]] = True
    # Pseudo-goals in the next box whose nearest fine vertex is a state there (Level.covers).
    x = grid.coords_from_multi(keys)
    inside = best.frame.contains(x)
    near = best.frame.multi_index(best.frame.index(x[inside], snap="nearest"))
    inside[inside] = best.lookup(near) >= 0
    inside |= seeded
    if as_mask:
        seeds = np.zeros(grid.n_vertices, dtype=bool)
        seeds[flat[seeded]] = True
        in_patch = np.zeros(grid.n_vertices, dtype=bool)
        in_patch[flat[inside]] = True
        return AreaOfInterest(best, seeds, in_patch, order, ranked)
    return AreaOfInterest(best, seeded, inside, order, ranked)
