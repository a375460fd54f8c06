"""Lift tables over a lattice: a verified tensor Chebyshev interpolant of the panel solution.

A level's vertices are a lattice of nearly identical shapes, and at a fixed location of max
camber p the panel method's lift coefficients a_cos(t, m), a_sin(t, m) (c_l = a_cos cos(alpha)
+ a_sin sin(alpha), `solver.lift_coefficients`) are analytic in the thickness t and camber m:
the nodes move analytically with (t, m) (thickness is linear, the camber line's slope enters
through atan). So a tensor Chebyshev interpolant through a few direct solves reproduces the
direct table far below the method's own discretization error (6.6e-4): measured over the
paper's whole (t, m) box at p = 0.4, 9 x 9 points miss a held-out direct solve by at most
2e-10 and 13 x 13 or more by 1e-10, the noise floor of the direct solves themselves (cond(A) ~
1e4); on the default run's level-3 box, 9 x 5 points miss by 7e-11.

In p the camber line switches formula where x = p, so a_cos(p) is only C^1 at every node x_i:
shapes are grouped by p (exact values) and fitted in (t, m) within each group. A group is
fitted only when it has at least `min_shapes` distinct (t, m) shapes. Every fit is verified:
`checks` of the group's own shapes (a fixed draw) are solved directly, and the fit is accepted
only if |a_cos error| + |a_sin error| (a bound on the c_l error at any alpha) is at most `tol`
at each of them; otherwise the next, larger point set is tried, and after the last one the
group is solved shape by shape. An axis with no more distinct values than the points per axis
uses those values as its nodes, so along it the table is exact.

Pure NumPy; the solves go through a `solve(shapes [K, 3]) -> LiftCoefficients` callable, so
the caller decides where they run (this process, workers, a device).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from multires_q.core import interrupt
from multires_q.core.errors import ConfigError

# In the cache key: changes the numbers. v2: rounds of few solves run on the host (see
# panel.HOST_MAX_SOLVES), whose c_l differs from the compiled solver's by up to ~1e-10.
FIT_METHOD = "chebyshev2-tensor(t,m)/per-p/verified/v2"
# Chebyshev points per axis, tried in order (nested sets: 9 c 17 c 33).
FIT_POINTS = (9, 17, 33)
# A fit must match every check solve within this bound on |c_l error| (any alpha).
FIT_TOL = 1e-9
# Direct solves per fitted group that verify it (drawn from the group's own shapes).
FIT_CHECKS = 32
# Groups with fewer distinct (t, m) shapes are solved shape by shape: a fit costs about
# 9 x 9 + 32 solves, so below this it saves little.
FIT_MIN_SHAPES = 1024
# Points evaluated per block (bounds the [block, points] basis matrices' memory).
_EVAL_BLOCK = 1 << 18


class FitReport(NamedTuple):
    """What a fitted table did: counts and the worst verified error."""

    shapes: int  # distinct (t, m, p) shapes in the table
    fitted_shapes: int  # of them, filled from a verified fit
    groups_fitted: int  # p-groups filled by a fit
    groups_direct: int  # p-groups solved shape by shape (small, or no fit passed)
    solves: int  # direct panel solves made (nodes, checks and direct shapes)
    max_check_error: float  # worst |a_cos err| + |a_sin err| over accepted fits' checks (0: none)
    points_per_axis: tuple[tuple[int, int], ...]  # (t, m) nodes of each accepted fit


def validate_fit(tol: float, min_shapes: int = FIT_MIN_SHAPES, checks: int = FIT_CHECKS,
                 points: Sequence[int] = FIT_POINTS) -> tuple[float, int, int, tuple[int, ...]]:
    """Eager checks of the fit settings; returns them normalized."""
    try:
        tol_f = float(tol)
    except (TypeError, ValueError):
        raise ConfigError(f"panel.fit_tol must be a positive number, got {tol!r}") from None
    if not np.isfinite(tol_f) or tol_f <= 0.0:
        raise ConfigError(f"panel.fit_tol must be a positive number, got {tol!r}")
    for name, value, low in (("fit_min_shapes", min_shapes, 1), ("fit_checks", checks, 1)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
            raise ConfigError(f"panel.{name} must be an int >= {low}, got {value!r}")
    pts = tuple(int(n) for n in points)
    if not pts or any(n < 2 for n in pts) or list(pts) != sorted(set(pts)):
        raise ConfigError(f"fit points per axis must be increasing ints >= 2, got {points!r}")
    return tol_f, int(min_shapes), int(checks), pts


def chebyshev_points(n: int, lo: float, hi: float) -> np.ndarray:
    """n Chebyshev points of the second kind on [lo, hi], ascending, endpoints included."""
    x = -np.cos(np.pi * np.arange(n) / (n - 1))
    return lo + (hi - lo) * 0.5 * (x + 1.0)


def _chebyshev_weights(n: int) -> np.ndarray:
    """Barycentric weights of the n Chebyshev points of the second kind (Berrut & Trefethen)."""
    w = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    w[0] *= 0.5
    w[-1] *= 0.5
    return w


def axis_nodes(distinct: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and barycentric weights on one axis for the sorted distinct values it must cover.

    At most n distinct values: the values themselves (exact along this axis); else n Chebyshev
    points of the second kind spanning them.
    """
    if len(distinct) <= n:
        x = distinct
        if len(x) == 1:
            return x, np.ones(1)
        s = (x - x[0]) / (x[-1] - x[0]) * 2.0 - 1.0  # scaled to [-1, 1]: no over/underflow
        diff = s[:, None] - s[None, :]
        np.fill_diagonal(diff, 1.0)
        return x, 1.0 / np.prod(diff, axis=1)
    return chebyshev_points(n, distinct[0], distinct[-1]), _chebyshev_weights(n)


def basis(x: np.ndarray, nodes: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """[K, n] barycentric (second form) interpolation weights of the points x; exact at nodes."""
    d = x[:, None] - nodes[None, :]
    hit = d == 0.0
    c = weights[None, :] / np.where(hit, 1.0, d)
    c /= np.sum(c, axis=1, keepdims=True)
    rows, cols = np.nonzero(hit)
    c[rows] = 0.0
    c[rows, cols] = 1.0
    return c


class Distinct(NamedTuple):
    """Points [K, 2] as their sorted distinct values per axis and each point's index in them."""

    t_values: np.ndarray
    t_of: np.ndarray
    m_values: np.ndarray
    m_of: np.ndarray


def distinct(tm: np.ndarray) -> Distinct:
    """`Distinct` of points tm [K, 2] (t, m)."""
    t_values, t_of = np.unique(tm[:, 0], return_inverse=True)
    m_values, m_of = np.unique(tm[:, 1], return_inverse=True)
    return Distinct(t_values, t_of.reshape(-1), m_values, m_of.reshape(-1))


def evaluate(values: np.ndarray,
             axes: tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
             points: Distinct) -> np.ndarray:
    """Tensor interpolant of `values` [n_t, n_m, ...] on `axes` ((t_nodes, t_w), (m_nodes, m_w))
    at `points`; returns [K, ...].

    A level's points repeat a few values per axis, so the bases are built once per distinct
    value and gathered: [K, n_m] work per point instead of two divisions per node.
    """
    (tn, tw), (mn, mw) = axes
    along_t = np.tensordot(basis(points.t_values, tn, tw), values, axes=1)  # [T, n_m, ...]
    b_m = basis(points.m_values, mn, mw)  # [M, n_m]
    k = len(points.t_of)
    out = np.empty((k,) + values.shape[2:])
    for start in range(0, k, _EVAL_BLOCK):
        rows = slice(start, start + _EVAL_BLOCK)
        out[rows] = np.einsum("kn...,kn->k...", along_t[points.t_of[rows]],
                              b_m[points.m_of[rows]])
    return out


def _group_nodes(points: Distinct, n: int):
    """The (t, m) axes and the [n_t * n_m, 2] node shapes of one group at n points per axis."""
    axes = (axis_nodes(points.t_values, n), axis_nodes(points.m_values, n))
    tt, mm = np.meshgrid(axes[0][0], axes[1][0], indexing="ij")
    return axes, np.column_stack([tt.ravel(), mm.ravel()])


def _check_rows(k: int, checks: int) -> np.ndarray:
    """A fixed draw of `checks` distinct rows out of k (all of them when k <= checks)."""
    if k <= checks:
        return np.arange(k)
    return np.sort(np.random.default_rng(0).choice(k, size=checks, replace=False))


def fitted_coefficients(shapes: npt.ArrayLike, solve: Callable[[np.ndarray], Sequence[np.ndarray]],
                        *, tol: float = FIT_TOL, min_shapes: int = FIT_MIN_SHAPES,
                        checks: int = FIT_CHECKS, points: Sequence[int] = FIT_POINTS
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, FitReport]:
    """Lift coefficients of distinct shapes [K, 3] (t, m, p), fitted where a fit verifies.

    Args:
      shapes: [K, 3] float64 distinct (thickness %, camber %, camber_position) rows, valid.
      solve: callable shapes [J, 3] -> (a_cos, a_sin, pivot_ratio, backward_error) NumPy [J]
        arrays (direct panel solves). Called once per round with every pending solve.
      tol, min_shapes, checks, points: see the module constants.

    Returns:
      (a_cos, a_sin, pivot_ratio, backward_error, FitReport); each array [K]. A fitted shape's
      pivot ratio and backward error are the worst of its group's node and check solves.
    """
    tol, min_shapes, checks, points = validate_fit(tol, min_shapes, checks, points)
    shapes = np.asarray(shapes, dtype=np.float64)
    k = len(shapes)
    out = [np.empty(k) for _ in range(4)]
    if k and np.all(shapes[:, 2] == shapes[0, 2]):  # one p (the usual level): no sort
        p_values, groups = shapes[:1, 2], [np.arange(k)]
    else:
        p_values, group_of = np.unique(shapes[:, 2], return_inverse=True)
        groups = [np.flatnonzero(group_of.reshape(-1) == g) for g in range(len(p_values))]
    points_of = {}  # group -> Distinct of its (t, m), computed once
    # Per group: index into `points` being tried, or None = solve shape by shape.
    stage = [0 if len(rows) >= min_shapes else None for rows in groups]
    solves, worst, fitted, accepted = 0, 0.0, 0, []
    pending = list(range(len(groups)))
    while pending:
        interrupt.check()
        requests, plans = [], []
        for g in pending:
            rows, p = groups[g], p_values[g]
            if stage[g] is not None:
                if g not in points_of:
                    points_of[g] = distinct(shapes[rows, :2])
                axes, node_tm = _group_nodes(points_of[g], points[stage[g]])
                if len(node_tm) + checks >= len(rows):  # a fit would not save solves
                    stage[g] = None
            if stage[g] is None:
                plans.append((g, None, None, len(requests)))
                requests.append(shapes[rows])
                continue
            check = rows[_check_rows(len(rows), checks)]
            nodes = np.column_stack([node_tm, np.full(len(node_tm), p)])
            plans.append((g, axes, check, len(requests)))
            requests.append(nodes)
            requests.append(shapes[check])
        sizes = [len(r) for r in requests]
        solved = solve(np.concatenate(requests))
        solves += sum(sizes)
        bounds = np.concatenate([[0], np.cumsum(sizes)])
        part = [[v[bounds[i] : bounds[i + 1]] for v in solved] for i in range(len(requests))]
        pending = []
        for g, axes, check, i in plans:
            rows = groups[g]
            if axes is None:
                for j in range(4):
                    out[j][rows] = part[i][j]
                continue
            node_sol, check_sol = part[i], part[i + 1]
            shape_nodes = (len(axes[0][0]), len(axes[1][0]))
            values = np.stack([node_sol[0], node_sol[1]], axis=-1).reshape(shape_nodes + (2,))
            fits = evaluate(values, axes, distinct(shapes[check, :2]))
            error = float(np.max(np.abs(fits[:, 0] - check_sol[0])
                                 + np.abs(fits[:, 1] - check_sol[1])))
            if not error <= tol:  # also catches NaN
                stage[g] = stage[g] + 1 if stage[g] + 1 < len(points) else None
                pending.append(g)
                continue
            table = evaluate(values, axes, points_of.pop(g))
            out[0][rows], out[1][rows] = table[:, 0], table[:, 1]
            for j in (2, 3):
                out[j][rows] = max(float(np.max(node_sol[j])), float(np.max(check_sol[j])))
            worst = max(worst, error)
            fitted += len(rows)
            accepted.append(shape_nodes)
    report = FitReport(shapes=k, fitted_shapes=fitted, groups_fitted=len(accepted),
                       groups_direct=len(groups) - len(accepted), solves=solves,
                       max_check_error=worst, points_per_axis=tuple(accepted))
    return (*out, report)
