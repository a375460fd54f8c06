"""Refinement (paper Sec. IV, Fig. 4): the next level's grid around the pseudo-goals.

After level j converges, the area that surrounds and encompasses its pseudo-goals is
re-discretized at the finer spacing h^(j+1) = g_f h^j. Two region rules (see `refine`):
the box rule (the paper's: the bounding box of the pseudo-goals, one level-j step wider)
and the band rule (only the fine vertices within one level-j step of some pseudo-goal).
Pure NumPy, run on the host at level boundaries.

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
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from multires_q.errors import ConfigError
from multires_q.grid import LATTICE_RTOL, SNAP_TOL, GridLevel, float_tuple

RULES = ("box", "band")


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

    The two region rules and the placement of a box whose length h^(j+1) does not divide
    are described in the module docstring.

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
    h_f = float_tuple("h_fine", h_fine, grid.ndim)
    for i, (hc, hf) in enumerate(zip(grid.h, h_f, strict=True)):
        if not 0 < hf < hc:
            raise ConfigError(f"h_fine[{i}]={hf!r} must be in (0, h[{i}]={hc!r})")
    dlo = (
        grid.lower
        if domain_lower is None
        else float_tuple("domain_lower", domain_lower, grid.ndim)
    )
    dhi = (
        grid.upper
        if domain_upper is None
        else float_tuple("domain_upper", domain_upper, grid.ndim)
    )

    multi = grid.multi_index(np.flatnonzero(pg))
    a = np.maximum(multi.min(axis=0) - 1, 0)  # one current-level step outward, clipped to the box
    b = np.minimum(multi.max(axis=0) + 1, np.array(grid.steps))
    corner_lo = grid.coords_from_multi(a)
    corner_hi = grid.coords_from_multi(b)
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
