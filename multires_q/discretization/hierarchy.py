"""Multiresolution state-space discretization: schedule, pseudo-goals, levels, counts (Sec. IV).

Level j (1-based, the paper's j) has spacing h^j = h^1 g_f^(j-1) and goal band +-delta^j. Its
pseudo-goals are the region vertices whose c_l lies in the band; the next level re-discretizes the
area that surrounds and encompasses them at the finer spacing (`refine`, two region
rules). Pure NumPy, run on the host at level boundaries (shapes change per level).

Python lists of levels are 0-based: ``levels[0]`` is the paper's level j = 1.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from multires_q.core.errors import ConfigError
from multires_q.discretization.area import check_cap, check_cost, choose_area
from multires_q.discretization.grid import (
    GridLevel,
    StateCounts,
    check_point_values,
    distinct_counts,
    float_tuple,
    multiresolution_counts_formula,
    states_bound,
)
from multires_q.discretization.refine import RULES, refine_states
from multires_q.discretization.sparse import SparseLevel, from_mask

# Distance-matrix entries per chunk of `Level.nearest`'s search over the states.
NEAREST_CHUNK = 1 << 22
# Absolute slack on |c_l - goal| <= band, so that band edges such as 0.2 - 0.05 that are not exact
# in binary still hold the vertices a reader would count in.
BAND_ATOL = 1e-12


# ---- schedule -----------------------------------------------------------------------------------
class Schedule(NamedTuple):
    """Per-level spacings h^j (float or per-axis tuple) and goal bands delta^j, j = 1..M."""

    spacings: tuple
    bands: tuple[float, ...]


def check_g_f(g_f: float, name: str = "g_f") -> float:
    """g_f must be a real number in the open interval (0, 1); `name` is the setting's name."""
    if isinstance(g_f, bool) or not isinstance(g_f, numbers.Real) or not 0.0 < float(g_f) < 1.0:
        raise ConfigError(f"{name}={g_f!r} must be a number in the open interval (0, 1)")
    return float(g_f)


def check_M(M: int, name: str = "M") -> int:
    """M must be an integer >= 1; `name` is the setting's name."""
    if isinstance(M, bool) or not isinstance(M, numbers.Integral) or M < 1:
        raise ConfigError(f"{name}={M!r} must be an integer >= 1")
    return int(M)


def _check_positive(name: str, value) -> float:
    """A finite number > 0."""
    if (
        isinstance(value, bool)
        or not isinstance(value, numbers.Real)
        or not (math.isfinite(value) and value > 0)
    ):
        raise ConfigError(f"{name}={value!r} must be a finite number > 0")
    return float(value)


def make_schedule(h1: npt.ArrayLike, g_f: float, M: int, bands: Sequence[float] | None = None,
                  delta1: float = 0.05) -> Schedule:
    """Spacings h^j = h^1 g_f^(j-1) (paper Sec. V) and bands delta^j for j = 1..M.

    Args:
      h1: coarsest spacing, a float or one float per axis.
      g_f: refinement factor, any number in (0, 1).
      M: number of levels, >= 1.
      bands: explicit goal half-widths [delta^1, ..., delta^M] (length M, each > 0), or None for
        the default delta^j = delta1 g_f^(j-1) (delta1 = 0.05, g_f = 0.2: 0.05, 0.01, 0.002).
      delta1: first band of the default schedule.
    Returns:
      Schedule(spacings, bands), each of length M.
    """
    g_f = check_g_f(g_f)
    M = check_M(M)
    h1_arr = np.asarray(float_tuple("h1", h1)) if np.ndim(h1) else None
    if h1_arr is None:
        h1_scalar = _check_positive("h1", h1)
        spacings = tuple(h1_scalar * g_f ** (j - 1) for j in range(1, M + 1))
    else:
        for i, v in enumerate(h1_arr):
            if not v > 0:
                raise ConfigError(f"h1[{i}]={float(v)!r} must be > 0")
        spacings = tuple(tuple(float(v) * g_f ** (j - 1) for v in h1_arr) for j in range(1, M + 1))
    if bands is None:
        delta1 = _check_positive("delta1", delta1)
        band_list = tuple(delta1 * g_f ** (j - 1) for j in range(1, M + 1))
    else:
        band_list = tuple(bands)
        if len(band_list) != M:
            raise ConfigError(
                f"bands={list(band_list)!r} has length {len(band_list)}; it must have M={M} entries"
            )
        band_list = tuple(_check_positive(f"bands[{j}]", b) for j, b in enumerate(band_list))
    return Schedule(spacings, band_list)


class LevelSize(NamedTuple):
    """A level's size before its c_l table exists: exact, or a bound over its parent's box.

    Attributes:
      level: the paper's j.
      spacing: h^j per axis.
      states: the level's vertices (exact) or at most that many (bound).
      exact: False while the level's region still depends on pseudo-goals not yet computed;
        then `states` is Eqs. 2-11 over the parent's box (`grid.states_bound`), or the
        cap of the cost-chosen area when that is smaller.
      lower, upper: the box the count is over (the level's own box, or its parent's).
    """

    level: int
    spacing: tuple[float, ...]
    states: int
    exact: bool
    lower: tuple[float, ...]
    upper: tuple[float, ...]


# ---- pseudo-goals -----------------------------------------------------------------------------
def pseudo_goals(cl: npt.ArrayLike, goal: float, band: float,
                 region: npt.ArrayLike | None = None) -> np.ndarray:
    """Pseudo-goals bool[S]: region vertices with |c_l - goal| <= band (paper Sec. IV, Fig. 3).

    The band is closed, with an absolute slack of ``BAND_ATOL`` for binary rounding.

    Args:
      cl: float[S] lift coefficient per vertex (NaN where not computed: never a pseudo-goal).
      goal: target c_l, g.
      band: goal half-width delta^j.
      region: optional bool[S] mask of the level's vertices.
    """
    cl = np.asarray(cl, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        pg = np.abs(cl - goal) <= band + BAND_ATOL
    if region is not None:
        region = np.asarray(region, dtype=bool)
        if region.shape != cl.shape:
            raise ConfigError(f"region has shape {region.shape}, cl has shape {cl.shape}")
        pg &= region
    return pg


# ---- levels -------------------------------------------------------------------------------------
def readonly(a: np.ndarray) -> np.ndarray:
    """A read-only copy, so a frozen Level cannot be changed through its arrays."""
    a = np.array(a)
    a.setflags(write=False)
    return a


@dataclasses.dataclass(frozen=True, eq=False)
class Level:
    """One resolution level of the hierarchy: the vertices that exist, per state (read-only).

    State s is the s-th vertex of `states` (C order on the level's lattice frame); for a level
    that is a whole box (the box rule, the paper's) that is the box's flat vertex s. Memory
    scales with the states, never with the frame's box.

    Attributes:
      level: the paper's j, 1 = coarsest.
      states: the level's vertices as a `sparse.SparseLevel` (frame, keys, domain).
      cl: float64[S] c_l at each state.
      goal: target c_l, g.
      goal_band: delta^j.
      pseudo_goals: bool[S], the level's goals: the states with |c_l - goal| <= delta^j (with
        a cost-chosen area, those leading into the next level's region).
    """

    level: int
    states: SparseLevel
    cl: np.ndarray
    goal: float
    goal_band: float
    pseudo_goals: np.ndarray

    def __post_init__(self):
        for name in ("cl", "pseudo_goals"):
            object.__setattr__(self, name, readonly(getattr(self, name)))
        s = self.states.n_states
        if self.cl.shape != (s,) or self.pseudo_goals.shape != (s,):
            raise ConfigError(
                f"level j={self.level}: cl {self.cl.shape} and pseudo_goals "
                f"{self.pseudo_goals.shape} must both have shape ({s},), one entry per state"
            )

    @property
    def grid(self) -> GridLevel:
        """The lattice frame: spacing h^j and the box the states lie in (only tuples)."""
        return self.states.frame

    @property
    def domain_lower(self) -> tuple[float, ...]:
        """Lower corner of the initial domain (level 1's box)."""
        return self.states.domain_lower

    @property
    def domain_upper(self) -> tuple[float, ...]:
        """Upper corner of the initial domain (level 1's box)."""
        return self.states.domain_upper

    @property
    def n_states(self) -> int:
        """Number of states (vertices that exist)."""
        return self.states.n_states

    @property
    def is_box(self) -> bool:
        """Every vertex of the frame's box is a state (box rule): Eq. 8 applies."""
        return self.n_states == self.grid.n_vertices

    def coords(self, idx: npt.ArrayLike | None = None) -> np.ndarray:
        """float64[S, N] coordinates of the level's states (``idx``: of those states only)."""
        return self.states.coords(idx)

    def neighbors(self) -> np.ndarray:
        """int32[S, 2N] transitions (Eq. 12): target state, -1 leaves the region, -2 the domain."""
        return self.states.neighbors()

    def snap(self, points: npt.ArrayLike) -> np.ndarray:
        """int64[K]: the state at the frame's lattice point nearest each point (the point
        clipped to the frame's box first), -1 where that lattice point is not a state."""
        pts = np.asarray(points, dtype=np.float64)
        return self.states.lookup(self.grid.multi_index(self.grid.index(pts, snap="nearest")))

    def nearest(self, points: npt.ArrayLike) -> np.ndarray:
        """int64[K]: the state nearest each point (Euclidean in the frame's lattice units).

        The snapped lattice point when it is a state; otherwise a search over the states,
        `NEAREST_CHUNK` distance entries at a time (ties: the lowest state index).
        """
        pts = np.asarray(points, dtype=np.float64)
        idx = self.snap(pts)
        miss = np.flatnonzero(idx < 0)
        if miss.size:
            cand_u = self.states.keys.astype(np.float64)
            miss_u = self.grid.lattice_coords(pts[miss])
            step = max(1, NEAREST_CHUNK // self.n_states)
            for s in range(0, len(miss), step):
                d2 = ((miss_u[s:s + step, None, :] - cand_u[None, :, :]) ** 2).sum(-1)
                idx[miss[s:s + step]] = np.argmin(d2, axis=1)
        return idx

    def covers(self, points: npt.ArrayLike) -> np.ndarray:
        """bool[K]: the point lies in the frame's box and its nearest lattice point is a state."""
        pts = np.asarray(points, dtype=np.float64)
        inside = self.grid.contains(pts)
        return inside & (self.snap(pts) >= 0)


def _evaluate_cl(cl_fn: Callable, states: SparseLevel) -> np.ndarray:
    """c_l at the level's states only (never at a vertex that does not exist), float64[S]."""
    pts = states.coords()
    try:
        vals = np.asarray(cl_fn(pts), dtype=np.float64)
    except ConfigError:  # a plant's own message (it names the plant, point and output)
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(
            f"cl_fn={cl_fn!r} failed on points float64{list(pts.shape)}: {exc}"
        ) from exc
    return check_point_values(vals, pts, f"cl_fn={cl_fn!r}", "returned a non-finite c_l")


def _empty_band_error(j: int, states: SparseLevel, cl, goal: float, band: float,
                      setting: str, output: str = "c_l") -> ConfigError:
    """The error of a level whose goal band holds no vertex: the nearest c_l, and where."""
    dist = np.abs(cl - goal)
    k = int(np.nanargmin(dist))
    return ConfigError(
        f"level j={j}: the goal band |{output} - {goal!r}| <= {band:.6g} ({setting}) holds no "
        f"vertex of the region; nearest {output} found is {cl[k]:.6g} (off by {dist[k]:.3g}) at "
        f"{tuple(np.round(states.coords(k), 12).tolist())}; widen the band or refine h1"
    )


def build_hierarchy(
    domain_lower: npt.ArrayLike,
    domain_upper: npt.ArrayLike,
    h1: npt.ArrayLike,
    g_f: float,
    M: int,
    goal: float,
    bands: Sequence[float] | None = None,
    cl_fn: Callable[[np.ndarray], np.ndarray] | None = None,
    *,
    delta1: float = 0.05,
    rule: str = "box",
    check_size: Callable[[LevelSize], None] | None = None,
    cost: Callable[[np.ndarray], np.ndarray] | None = None,
    cap: int | None = None,
    output: str = "c_l",
    final_area: bool = False,
) -> list[Level]:
    """Build all M levels up front: pseudo-goals and regions depend only on c_l, not on learning.

    Every setting is validated before cl_fn is first called, and every level's goal band is
    checked to hold a vertex, so a bad configuration fails before any learning starts.

    Args:
      domain_lower, domain_upper: the initial domain, one float per axis (Table III).
      h1: level-1 spacing (scalar or per axis); must divide the domain.
      g_f: refinement factor in (0, 1); h^j = h1 g_f^(j-1).
      M: number of levels, >= 1.
      goal: target c_l, g (Eq. 13).
      bands: explicit [delta^1..delta^M], or None for delta^j = delta1 g_f^(j-1).
      cl_fn: ``cl_fn(points: float64[K, N]) -> float64[K]`` from the caller (the panel table).
      delta1: first band of the default band schedule.
      rule: region rule, ``"box"`` or ``"band"`` (see :func:`refine`).
      check_size: called with each level's `LevelSize` before its c_l table exists: level j's
        exact count, then level j+1's bound over level j's box, before level j's c_l is
        computed; it raises to stop the build (the experiment's size limits).
      cost, cap: the cost-chosen area of interest (`area.choose_area`): a cost
        ``points[K, N] -> float[K]`` ranking each level's pseudo-goals and a cap on the states
        of every refined level (checked against one patch before any c_l is computed). With
        ``cap=None`` (default) the cost cannot change anything and `refine` is used, exactly
        as before. With a cap, level j < M keeps as its pseudo-goals only those in the chosen
        patch (`AreaOfInterest.in_patch`), the goals that lead into level j+1.
      output: the name of what cl_fn returns (the plant output the goal is on), for messages.
      final_area: with a cap, the finest level's goals are chosen the same way, as if for a
        level M+1 (its pseudo-goals in the patch around the cheapest ones): the hierarchy then
        ends at the cost's minimum over the goal set, not anywhere on it.
    Returns:
      [Level j=1, ..., Level j=M].
    """
    schedule = make_schedule(h1, g_f, M, bands=bands, delta1=delta1)
    if rule not in RULES:
        raise ConfigError(f"rule={rule!r} must be one of {RULES}")
    if isinstance(goal, bool) or not isinstance(goal, numbers.Real) or not math.isfinite(goal):
        raise ConfigError(f"goal={goal!r} must be a finite number")
    if not callable(cl_fn):
        raise ConfigError(f"cl_fn={cl_fn!r} must be a callable points[K, N] -> cl[K]")
    grid = GridLevel(domain_lower, domain_upper, schedule.spacings[0])
    check_cost(cost)
    for j in range(1, M):  # every level's cap against one patch, before any c_l
        check_cap(cap, float_tuple("h", schedule.spacings[j - 1], grid.ndim),
                  float_tuple("h", schedule.spacings[j], grid.ndim))
    final_area = bool(final_area) and cap is not None
    h_after = tuple(float(v) * g_f for v in float_tuple("h", schedule.spacings[-1], grid.ndim))
    if final_area:
        check_cap(cap, float_tuple("h", schedule.spacings[-1], grid.ndim), h_after)
    dlo, dhi = grid.lower, grid.upper
    states = from_mask(grid)  # level 1: the whole domain
    levels: list[Level] = []
    for j in range(1, M + 1):
        if check_size is not None:
            _check_sizes(check_size, j, M, states, schedule, cap)
        cl = _evaluate_cl(cl_fn, states)  # only where states exist
        if j == 1:
            lo, hi = float(np.min(cl)), float(np.max(cl))
            if not lo <= goal <= hi:
                raise ConfigError(
                    f"goal={goal!r} is outside the {output} range [{lo:.6g}, {hi:.6g}] found on "
                    f"the level-1 vertices of the domain [{dlo}, {dhi}]"
                )
        band = schedule.bands[j - 1]
        pg = pseudo_goals(cl, goal, band)
        if not pg.any():
            setting = f"bands[{j - 1}]={band!r}" if bands is not None else (
                f"delta1={delta1!r} (delta^{j}={band:.6g})")
            raise _empty_band_error(j, states, cl, goal, band, setting, output)
        goals = pg  # with a cap, level j's goals are the pseudo-goals leading into level j+1
        if j < M:
            keys = states.keys[pg]  # the pseudo-goals' lattice multi-indices on level j's frame
            if cap is not None:
                area = choose_area(states.frame, keys, schedule.spacings[j], cost=cost, cap=cap,
                                   rule=rule, domain_lower=dlo, domain_upper=dhi)
                goals = np.zeros_like(pg)
                goals[np.flatnonzero(pg)] = area.in_patch
                next_states = area.states
            else:
                next_states = refine_states(states.frame, keys, schedule.spacings[j], rule=rule,
                                            domain_lower=dlo, domain_upper=dhi)
        if j == M and final_area:  # the finest goals: those a level M+1 would be placed on
            area = choose_area(states.frame, states.keys[pg], h_after, cost=cost, cap=cap,
                               rule=rule, domain_lower=dlo, domain_upper=dhi)
            goals = np.zeros_like(pg)
            goals[np.flatnonzero(pg)] = area.in_patch
        levels.append(Level(j, states, cl, float(goal), band, goals))
        if j < M:
            states = next_states
    return levels


def _check_sizes(check_size, j: int, M: int, states: SparseLevel, schedule, cap) -> None:
    """`build_hierarchy`'s size hook for level j: its exact count, then level j+1's bound."""
    grid = states.frame
    check_size(LevelSize(j, grid.h, states.n_states, True, grid.lower, grid.upper))
    if j < M:  # its region needs level j's pseudo-goals: bound it over level j's box
        h_next = float_tuple("h", schedule.spacings[j], grid.ndim)
        bound = states_bound(grid.lower, grid.upper, h_next)
        bound = bound if cap is None else min(bound, cap)  # a capped level holds <= cap
        check_size(LevelSize(j + 1, h_next, bound, False, grid.lower, grid.upper))


# ---- counts of a hierarchy ----------------------------------------------------------------------
def level_counts(levels: Sequence[Level]) -> list[StateCounts]:
    """Per-level states (region vertices) and state-action pairs (Eqs. 6-7 on the region)."""
    return [StateCounts(lv.n_states, lv.grid.n_actions * lv.n_states) for lv in levels]


def hierarchy_counts(levels: Sequence[Level]) -> StateCounts:
    """Distinct states of the whole hierarchy by enumeration (what Eqs. 8-9 count)."""
    return distinct_counts([lv.grid for lv in levels], points=[lv.coords() for lv in levels])


def hierarchy_counts_formula(levels: Sequence[Level]) -> StateCounts:
    """The paper's Eqs. 8-9 on the level boxes (box rule with integer 1/g_f; see grid module)."""
    if not all(lv.is_box for lv in levels):
        raise ConfigError(
            "Eq. 8 does not apply to masked regions (rule='band'); use hierarchy_counts"
        )
    return multiresolution_counts_formula([lv.grid for lv in levels])
