"""Multiresolution state-space discretization: schedule, pseudo-goals, refinement (paper Sec. IV).

Level j (1-based, the paper's j) has spacing h^j = h^1 g_f^(j-1) and goal band +-delta^j. Its
pseudo-goals are the region vertices whose c_l lies in the band; the next level re-discretizes the
area that surrounds and encompasses them at the finer spacing (see :func:`refine` for the two
region rules). Pure NumPy, run on the host at level boundaries (shapes change per level).

Python lists of levels are 0-based: ``levels[0]`` is the paper's level j = 1.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from multires_q.errors import ConfigError
from multires_q.grid import (
    LATTICE_RTOL,
    SNAP_TOL,
    GridLevel,
    StateCounts,
    _float_tuple,
    distinct_counts,
    multiresolution_counts_formula,
    single_resolution_counts,
)

RULES = ("box", "band")
CL_SCOPES = ("box", "region")
# Absolute slack on |c_l - goal| <= band, so that band edges such as 0.2 - 0.05 that are not exact
# in binary still hold the vertices a reader would count in.
BAND_ATOL = 1e-12
_CHUNK = 1 << 22  # distance-matrix entries per chunk in nearest-in-region searches


# ---- schedule -----------------------------------------------------------------------------------
class Schedule(NamedTuple):
    """Per-level spacings h^j (float or per-axis tuple) and goal bands delta^j, j = 1..M."""

    spacings: tuple
    bands: tuple[float, ...]


def check_g_f(g_f, name: str = "g_f") -> float:
    """g_f must be a real number in the open interval (0, 1); `name` is the setting's name."""
    if isinstance(g_f, bool) or not isinstance(g_f, numbers.Real) or not 0.0 < float(g_f) < 1.0:
        raise ConfigError(f"{name}={g_f!r} must be a number in the open interval (0, 1)")
    return float(g_f)


def check_M(M, name: str = "M") -> int:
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


def make_schedule(h1, g_f, M, bands=None, delta1: float = 0.05) -> Schedule:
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
    h1_arr = np.asarray(_float_tuple("h1", h1)) if np.ndim(h1) else None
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


# ---- pseudo-goals -----------------------------------------------------------------------------
def pseudo_goals(cl, goal: float, band: float, region=None) -> np.ndarray:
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


# ---- refinement ---------------------------------------------------------------------------------
class Refinement(NamedTuple):
    """The next level's grid and its region mask bool[S] (all True for the box rule)."""

    grid: GridLevel
    region: np.ndarray


def _integral(x: float) -> bool:
    """x is an integer to within LATTICE_RTOL (relative)."""
    return abs(x - round(x)) <= LATTICE_RTOL * max(1.0, abs(x))


def _fit_axis(
    lo: float, hi: float, h_f: float, boxes: Sequence[tuple[float, float]]
) -> tuple[float, float]:
    """Whole fine steps covering [lo, hi], placed inside the first of boxes that holds them."""
    ratio = (hi - lo) / h_f
    if _integral(ratio):
        return lo, hi
    m = math.ceil(ratio)
    length = m * h_f
    for blo, bhi in boxes:
        tol = SNAP_TOL * h_f
        if lo + length <= bhi + tol:
            return lo, lo + length  # extend upward
        if bhi - length >= blo - tol:
            return bhi - length, bhi  # shift back inside
    # Not even the domain holds m fine steps: take the most that fit, as near [lo, hi] as possible.
    dlo, dhi = boxes[-1]
    m = math.floor((dhi - dlo) / h_f + LATTICE_RTOL)
    length = m * h_f
    start = min(max(lo, dlo), dhi - length)
    return start, start + length


def _axis_candidates(u: np.ndarray, n: int) -> np.ndarray:
    """Coarse lattice indices k in [0, n] with |u - k| <= 1, int64[F, 3] padded with n + 1."""
    k0 = np.ceil(u - 1.0 - SNAP_TOL)
    cand = k0[:, None] + np.arange(3)
    ok = (cand <= u[:, None] + 1.0 + SNAP_TOL) & (cand >= 0) & (cand <= n)
    return np.where(ok, cand, n + 1).astype(np.int64)


def _band_mask(coarse: GridLevel, pg: np.ndarray, fine: GridLevel) -> np.ndarray:
    """bool[S_fine]: fine vertices within one coarse step (inf-norm) of some pseudo-goal.

    Separable: ``exists p: |x - p|_inf <= h`` is an OR over a product of per-axis candidate sets,
    so it is applied one axis at a time (at most 3 candidates per axis) instead of per stencil.
    """
    q = pg.reshape(coarse.shape)
    for i in range(coarse.ndim):
        u = (fine.axis_coords(i) - coarse.lower[i]) / coarse.h[i]
        cand = _axis_candidates(u, coarse.steps[i])
        pad_shape = list(q.shape)
        pad_shape[i] = 1
        padded = np.concatenate([q, np.zeros(pad_shape, dtype=bool)], axis=i)  # index n+1: False
        q = np.take(padded, cand, axis=i).any(axis=i + 1)
    return q.reshape(-1)


def refine(
    grid: GridLevel,
    pseudo_goal_mask,
    h_fine,
    *,
    rule: str = "box",
    domain_lower=None,
    domain_upper=None,
) -> Refinement:
    """The next level: a finer grid surrounding the pseudo-goals (paper Sec. IV, Fig. 4).

    Box rule (``rule="box"``, default). Take the bounding box of level j's pseudo-goals, widen it
    by one level-j step h^j_i on each side of every axis, and clip it to level j's box (which lies
    inside the initial domain, so the levels nest). Its corners are level-j vertices. Level j+1 is
    this box at spacing h^(j+1) = g_f h^j, and every one of its vertices is in the region. When
    1/g_f is an integer, h^(j+1) divides the box, so the finer grid contains every level-j vertex
    it overlaps (the duplicates Eq. 8 removes). When 1/g_f is not an integer, on each axis where
    h^(j+1) does not divide the box length [lo, hi], the interval is made m = ceil((hi-lo)/h^(j+1))
    fine steps long by the first placement that works, in this order:
      1. keep lo (a level-j vertex) and extend hi upward, if that stays inside level j's box;
      2. else end it on the upper face of level j's box, if it still fits in that box;
      3. else keep lo and extend upward beyond level j's box, if it stays inside the domain;
      4. else end it on the upper face of the domain, if it fits in the domain;
      5. else (the domain itself is shorter than m fine steps) keep the largest whole number of
         fine steps that fits in the domain, starting as close to lo as possible; pseudo-goals
         may then fall outside the next box, but by less than one fine step.
    With a non-integer 1/g_f the levels share only the vertices that happen to coincide, and the
    duplicate count must come from enumeration, not from Eq. 8.

    Band rule (``rule="band"``). The same grid as the box rule, but the region is a mask: the fine
    vertices within one level-j step of some pseudo-goal p on every axis, |x_i - p_i| <= h^j_i,
    i.e. inside the closed union of the boxes p +- h^j (the full 3^N neighbourhood of each
    pseudo-goal, the 2^N level-j cells that touch it). The band follows the c_l = goal curve or
    surface, so in 3-D and 4-D it grows like that surface's area instead of its bounding box's
    volume; it is always a subset of the box rule's region on the same grid. The mask is nested
    in the previous level's box but not necessarily in the previous level's mask.

    Args:
      grid: the current level's grid.
      pseudo_goal_mask: bool[S] pseudo-goals of the current level (at least one).
      h_fine: spacing of the next level (scalar or per axis), each < the current spacing.
      rule: ``"box"`` or ``"band"``.
      domain_lower, domain_upper: the initial domain (None: the current box), used only for the
        non-integer 1/g_f fallback placement.
    Returns:
      Refinement(grid, region) with region bool[S_next].
    """
    if rule not in RULES:
        raise ConfigError(f"rule={rule!r} must be one of {RULES}")
    pg = np.asarray(pseudo_goal_mask)
    if pg.shape != (grid.n_vertices,) or pg.dtype != bool:
        raise ConfigError(
            f"pseudo_goal_mask must be bool[{grid.n_vertices}], got {pg.dtype}{list(pg.shape)}"
        )
    if not pg.any():
        raise ConfigError(
            "pseudo_goal_mask holds no pseudo-goal; there is nothing to refine around"
        )
    h_f = _float_tuple("h_fine", h_fine, grid.ndim)
    for i, (hc, hf) in enumerate(zip(grid.h, h_f, strict=True)):
        if not 0 < hf < hc:
            raise ConfigError(f"h_fine[{i}]={hf!r} must be in (0, h[{i}]={hc!r})")
    dlo = (
        grid.lower
        if domain_lower is None
        else _float_tuple("domain_lower", domain_lower, grid.ndim)
    )
    dhi = (
        grid.upper
        if domain_upper is None
        else _float_tuple("domain_upper", domain_upper, grid.ndim)
    )

    multi = grid.multi_index(np.flatnonzero(pg))
    a = np.maximum(multi.min(axis=0) - 1, 0)  # one current-level step outward, clipped to the box
    b = np.minimum(multi.max(axis=0) + 1, np.array(grid.steps))
    corner_lo = grid._coords_from_multi(a)
    corner_hi = grid._coords_from_multi(b)
    lower, upper = [], []
    for i in range(grid.ndim):
        lo, hi = _fit_axis(
            float(corner_lo[i]),
            float(corner_hi[i]),
            h_f[i],
            [(grid.lower[i], grid.upper[i]), (dlo[i], dhi[i])],
        )
        lower.append(lo)
        upper.append(hi)
    fine = GridLevel(tuple(lower), tuple(upper), h_f)
    if rule == "box":
        region = np.ones(fine.n_vertices, dtype=bool)
    else:
        region = _band_mask(grid, pg, fine)
    return Refinement(fine, region)


# ---- levels -------------------------------------------------------------------------------------
def _readonly(a: np.ndarray) -> np.ndarray:
    """A read-only copy, so a frozen Level cannot be changed through its arrays."""
    a = np.array(a)
    a.setflags(write=False)
    return a


@dataclasses.dataclass(frozen=True, eq=False)
class Level:
    """One resolution level of the hierarchy (arrays are read-only).

    Attributes:
      level: the paper's j, 1 = coarsest.
      grid: its GridLevel (the bounding box grid at spacing h^j).
      region: bool[S] vertices that belong to the level (all True for the box rule).
      cl: float64[S] c_l at each vertex (NaN outside the region if built with cl_scope="region").
      goal: target c_l, g.
      goal_band: delta^j.
      pseudo_goals: bool[S], region vertices with |c_l - goal| <= delta^j.
      domain_lower, domain_upper: the initial domain (level 1's box).
    """

    level: int
    grid: GridLevel
    region: np.ndarray
    cl: np.ndarray
    goal: float
    goal_band: float
    pseudo_goals: np.ndarray
    domain_lower: tuple[float, ...]
    domain_upper: tuple[float, ...]

    def __post_init__(self):
        for name in ("region", "cl", "pseudo_goals"):
            object.__setattr__(self, name, _readonly(getattr(self, name)))

    @property
    def n_states(self) -> int:
        """Number of region vertices (the level's states)."""
        return int(self.region.sum())

    def neighbors(self) -> np.ndarray:
        """int32[S, 2N] transitions: target index, -1 leaves the region, -2 leaves the domain."""
        return self.grid.neighbors(self.region, self.domain_lower, self.domain_upper)


def _evaluate_cl(cl_fn: Callable, grid: GridLevel, where: np.ndarray | None) -> np.ndarray:
    """c_l at the vertices picked by ``where`` (None: all), NaN elsewhere; float64[S], checked."""
    where = np.ones(grid.n_vertices, dtype=bool) if where is None else where
    pts = grid.vertices()[where]
    try:
        vals = np.asarray(cl_fn(pts), dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ConfigError(
            f"cl_fn={cl_fn!r} failed on points float64{list(pts.shape)}: {exc}"
        ) from exc
    if vals.shape != (len(pts),):
        raise ConfigError(
            f"cl_fn={cl_fn!r} returned shape {vals.shape} for points {pts.shape}; "
            f"expected ({len(pts)},)"
        )
    if not np.all(np.isfinite(vals)):
        bad = pts[~np.isfinite(vals)][0]
        raise ConfigError(f"cl_fn={cl_fn!r} returned a non-finite c_l at {tuple(bad.tolist())}")
    cl = np.full(grid.n_vertices, np.nan)
    cl[where] = vals
    return cl


def build_hierarchy(
    domain_lower,
    domain_upper,
    h1,
    g_f,
    M,
    goal: float,
    bands=None,
    cl_fn: Callable[[np.ndarray], np.ndarray] | None = None,
    *,
    delta1: float = 0.05,
    rule: str = "box",
    cl_scope: str = "box",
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
      cl_scope: where cl_fn is evaluated: ``"box"`` (default) every vertex of each level's grid,
        so ``Level.cl`` is finite everywhere (``env.make_tables`` requires that); ``"region"``
        only the region vertices, NaN elsewhere (fewer panel solves for the band rule in N-D).
    Returns:
      [Level j=1, ..., Level j=M].
    """
    schedule = make_schedule(h1, g_f, M, bands=bands, delta1=delta1)
    if rule not in RULES:
        raise ConfigError(f"rule={rule!r} must be one of {RULES}")
    if cl_scope not in CL_SCOPES:
        raise ConfigError(f"cl_scope={cl_scope!r} must be one of {CL_SCOPES}")
    if isinstance(goal, bool) or not isinstance(goal, numbers.Real) or not math.isfinite(goal):
        raise ConfigError(f"goal={goal!r} must be a finite number")
    if not callable(cl_fn):
        raise ConfigError(f"cl_fn={cl_fn!r} must be a callable points[K, N] -> cl[K]")
    grid = GridLevel(domain_lower, domain_upper, schedule.spacings[0])
    dlo, dhi = grid.lower, grid.upper
    region = np.ones(grid.n_vertices, dtype=bool)
    levels: list[Level] = []
    for j in range(1, M + 1):
        cl = _evaluate_cl(cl_fn, grid, region if cl_scope == "region" else None)
        if j == 1:
            lo, hi = float(np.nanmin(cl)), float(np.nanmax(cl))
            if not lo <= goal <= hi:
                raise ConfigError(
                    f"goal={goal!r} is outside the c_l range [{lo:.6g}, {hi:.6g}] found on the "
                    f"level-1 vertices of the domain [{dlo}, {dhi}]"
                )
        band = schedule.bands[j - 1]
        pg = pseudo_goals(cl, goal, band, region)
        if not pg.any():
            setting = (
                f"bands[{j - 1}]={band!r}"
                if bands is not None
                else f"delta1={delta1!r} (delta^{j}={band:.6g})"
            )
            dist = np.abs(cl - goal)
            k = int(np.nanargmin(dist))
            raise ConfigError(
                f"level j={j}: the goal band |c_l - {goal!r}| <= {band:.6g} ({setting}) holds no "
                f"vertex of the region; nearest c_l found is {cl[k]:.6g} (off by {dist[k]:.3g}) at "
                f"{tuple(np.round(grid.coords(k), 12).tolist())}; widen the band or refine h1"
            )
        levels.append(Level(j, grid, region, cl, float(goal), band, pg, dlo, dhi))
        if j < M:
            grid, region = refine(
                grid, pg, schedule.spacings[j], rule=rule, domain_lower=dlo, domain_upper=dhi
            )
    return levels


# ---- counts of a hierarchy ----------------------------------------------------------------------
def level_counts(levels: Sequence[Level]) -> list[StateCounts]:
    """Per-level states (region vertices) and state-action pairs (Eqs. 6-7 on the region)."""
    return [StateCounts(lv.n_states, lv.grid.n_actions * lv.n_states) for lv in levels]


def hierarchy_counts(levels: Sequence[Level]) -> StateCounts:
    """Distinct states of the whole hierarchy by enumeration (what Eqs. 8-9 count)."""
    return distinct_counts([lv.grid for lv in levels], [lv.region for lv in levels])


def hierarchy_counts_formula(levels: Sequence[Level]) -> StateCounts:
    """The paper's Eqs. 8-9 on the level boxes (box rule with integer 1/g_f; see grid module)."""
    if not all(lv.region.all() for lv in levels):
        raise ConfigError(
            "Eq. 8 does not apply to masked regions (rule='band'); use hierarchy_counts"
        )
    return multiresolution_counts_formula([lv.grid for lv in levels])


def single_resolution_counts_of(levels: Sequence[Level]) -> StateCounts:
    """The hypothetical single grid over the whole domain at the finest spacing h^M (Eqs. 10-11)."""
    return single_resolution_counts(
        levels[0].domain_lower, levels[0].domain_upper, levels[-1].grid.h
    )


# ---- cross-level maps -------------------------------------------------------------------------
class LevelMaps(NamedTuple):
    """Cross-level vertex maps, each a tuple of M arrays int32[S_j] (list index = level - 1).

    up[j]: for each pseudo-goal of levels[j], the index in levels[j+1] of its nearest vertex there
      (inside region j+1 by containment); -1 for other vertices; up[M-1] is all -1.
    down[j]: for each vertex of levels[j], the index in levels[j-1] of the nearest vertex inside
      region j-1; down[0] is all -1.
    """

    up: tuple[np.ndarray, ...]
    down: tuple[np.ndarray, ...]


def _nearest_in_region(grid: GridLevel, region: np.ndarray, points: np.ndarray) -> np.ndarray:
    """int64[K]: the region vertex nearest each point (Euclidean in lattice units of grid)."""
    idx = grid.index(points, snap="nearest")
    miss = ~region[idx]
    if np.any(miss):
        cand = np.flatnonzero(region)
        cand_u = grid.lattice_coords(grid.coords(cand))
        miss_pos = np.flatnonzero(miss)
        miss_u = grid.lattice_coords(points[miss_pos])
        step = max(1, _CHUNK // max(1, len(cand)))
        for s in range(0, len(miss_pos), step):
            d2 = ((miss_u[s : s + step, None, :] - cand_u[None, :, :]) ** 2).sum(-1)
            idx[miss_pos[s : s + step]] = cand[np.argmin(d2, axis=1)]
    return idx


def level_maps(levels: Sequence[Level]) -> LevelMaps:
    """Up (pseudo-goal -> finer level) and down (vertex -> coarser level) maps, composite agent."""
    M = len(levels)
    up, down = [], []
    for j, lv in enumerate(levels):
        u = np.full(lv.grid.n_vertices, -1, dtype=np.int32)
        if j + 1 < M:
            nxt = levels[j + 1]
            pg = np.flatnonzero(lv.pseudo_goals)
            u[pg] = _nearest_in_region(nxt.grid, nxt.region, lv.grid.coords(pg))
        up.append(_readonly(u))
        d = np.full(lv.grid.n_vertices, -1, dtype=np.int32)
        if j > 0:
            prv = levels[j - 1]
            d[:] = _nearest_in_region(prv.grid, prv.region, lv.grid.vertices())
        down.append(_readonly(d))
    return LevelMaps(tuple(up), tuple(down))


def covers(level: Level, points) -> np.ndarray:
    """bool[K]: the point lies in the level's box and its nearest vertex is in the region."""
    pts = np.asarray(points, dtype=np.float64)
    inside = level.grid.contains(pts)
    return inside & level.region[level.grid.index(pts, snap="nearest")]


def locate(levels: Sequence[Level], points) -> tuple[np.ndarray, np.ndarray]:
    """For each point, the finest level covering it and its nearest vertex there.

    "Covering" is :func:`covers`; level 1 covers everything (points outside the domain snap onto
    its nearest vertex). Used for value-function plots taken from the finest covering level.

    Args:
      levels: the hierarchy.
      points: float[K, N].
    Returns:
      (level_idx int32[K], 0-based list index; vertex_idx int32[K] in that level's grid).
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != levels[0].grid.ndim:
        raise ConfigError(f"points has shape {pts.shape}; expected [K, {levels[0].grid.ndim}]")
    level_idx = np.zeros(len(pts), dtype=np.int32)
    for j in range(1, len(levels)):
        level_idx[covers(levels[j], pts)] = j
    vertex_idx = np.empty(len(pts), dtype=np.int32)
    for j, lv in enumerate(levels):
        sel = level_idx == j
        if np.any(sel):
            vertex_idx[sel] = lv.grid.index(pts[sel], snap="nearest")
    return level_idx, vertex_idx
