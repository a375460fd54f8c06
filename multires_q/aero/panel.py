"""Lift and moment tables of NACA 4-digit sections from the doublet panel method (`aero.solver`).

`lift_table(points[K, 4])` solves each distinct shape (t, m, p) once for all its angles: the big
groups of one p through the verified lattice fit (`aero.fit`), rounds of at most HOST_MAX_SOLVES
direct solves on the host (`solver.coefficients_host`, uncompiled), bigger ones through compiled
batches (`aero.batches`) in this process or over worker processes (`aero.pool`), as
`plan_table` decides. The default lift method is Richardson extrapolation over two panel counts.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt

from multires_q.aero import pool
from multires_q.aero.airfoil import (
    GEOMETRY_CONVENTION,
    validate_panel_count,
)
from multires_q.aero.batches import (
    SOLVE_LOCK,
    coefficient_chunks,
    device_memory,
    plan_table,
    usable_cpus,
)
from multires_q.aero.fit import (
    FIT_METHOD,
    FIT_TOL,
    FitReport,
    fitted_coefficients,
    validate_fit,
)
from multires_q.aero.solver import (
    DEFAULT_ORDER,
    DEFAULT_PANELS,
    check_results,
    host_coefficients,
    normalize_panels,
    solve_airfoils,
    validate_order,
    validate_points,
)
from multires_q.core.errors import ConfigError
from multires_q.core.precision import uses_float64

DEFAULT_CHUNK = 512  # moment_table's batch; lift tables size theirs with `plan_table`
# A table's direct solves run on the host (`coefficients_host`: NumPy and SciPy's LAPACK) while
# a round asks for at most this many: a fitted table's Chebyshev nodes and checks, the p-groups
# too small to fit (under FIT_MIN_SHAPES shapes), and small tables without the fit
# (then the cache key says so, `method_description`). Below it the compiled solvers' fixed cost
# (lowering and compiling two programs) outweighs their lower cost per shape; the crossover is
# measured in docs/performance.md. The host's c_l differs from the compiled solver's only at
# the solver's own noise floor (XLA contracts and vectorises the entries and its sin/cos/atan
# differently; the LU and the triangular solves are bit for bit the same), tested below 1e-10.
HOST_MAX_SOLVES = 1024
# A table's progress bar appears once it has run this long (short tables stay silent).
PROGRESS_DELAY_S = 3.0
METHOD_VERSION = "doublet-dirichlet/midpoint-collocation/richardson/v1"


def lift_table(points: npt.ArrayLike, **settings: Any) -> np.ndarray:
    """c_l for many shapes: `lift_table_report`'s table without its report (same arguments)."""
    return lift_table_report(points, **settings)[0]


@uses_float64
def lift_table_report(
    points: npt.ArrayLike,
    *,
    n_panels: int | tuple[int, ...] | list[int] = DEFAULT_PANELS,
    order: float = DEFAULT_ORDER,
    closed_te: bool = True,
    chunk: int | None = None,
    workers: int | None = None,
    progress: bool = False,
    fit: bool = True,
    fit_tol: float = FIT_TOL,
) -> tuple[np.ndarray, FitReport | None]:
    """c_l for many shapes, in cache- or memory-sized batches, on every core for big tables.

    Each distinct shape (t, m, p) is solved once for all its angles (c_l = a_cos cos(alpha) +
    a_sin sin(alpha)). With `fit`, the shapes of each p that number at least
    `aero.fit.FIT_MIN_SHAPES` come from a verified Chebyshev interpolant in (t, m) of a few
    direct solves (`multires_q.aero.fit`: within `fit_tol` of direct solves at held-out shapes);
    the other shapes, and every shape without `fit`, are solved directly. A round of at most
    HOST_MAX_SOLVES direct solves runs on the host (`coefficients_host`, nothing compiled),
    bigger ones through the compiled solvers (this process, workers or a device).

    Args:
      points: [K, 4] array of (thickness %, camber %, camber_position, alpha_deg).
      n_panels: int (plain solve) or (N1, N2) pair (Richardson extrapolation, default).
      order: convergence order used by the extrapolation.
      closed_te: closed (default) or open trailing edge.
      chunk: optional cap on airfoils per compiled batch; None = `plan_table`'s batches
        (CPU: about CPU_BATCH_BYTES of matrices, 128 airfoils at 64 panels, 32 at 128;
        accelerator: a quarter of device memory). The numbers do not depend on it.
      workers: processes to use for the compiled solves; None = `plan_table`'s choice (in-process
        on an accelerator and under WORKER_MIN_POINTS solves; else one per usable core),
        1 = this process.
      progress: show a progress bar (airfoils/s and ETA, also while workers solve) on stderr
        once a batch of solves has taken more than PROGRESS_DELAY_S seconds.
      fit: fill big p-groups from a verified lattice fit (default) or solve every shape.
      fit_tol: the fit's verified bound on |c_l error| at any alpha.

    Returns:
      (np.ndarray [K] float64 of c_l, FitReport or None without `fit`). Raises
      ConfigError naming shapes with unusable results.
    """
    n_panels = normalize_panels(n_panels)
    order = validate_order(order)
    if chunk is not None and (isinstance(chunk, bool) or not isinstance(chunk, int | np.integer)
                              or chunk < 1):
        raise ConfigError(f"chunk must be None or a positive int, got {chunk!r}")
    pts = validate_points(points)
    if workers is not None and (isinstance(workers, bool)
                                or not isinstance(workers, int | np.integer) or workers < 1):
        raise ConfigError(f"workers must be a positive int, got {workers!r}")
    if not isinstance(fit, bool):
        raise ConfigError(f"panel.fit must be true or false, got {fit!r}")
    validate_fit(fit_tol)
    if len(pts) == 0:
        return np.empty(0), None
    shapes, inverse = distinct_shapes(pts)

    def solve(batch: np.ndarray) -> tuple[np.ndarray, ...]:
        if solved_on_host(len(batch)):
            return host_coefficients(batch, n_panels, order, bool(closed_te))
        return _direct_coefficients(batch, n_panels, order, bool(closed_te), chunk, workers,
                                    progress)

    report = None
    if fit:
        a_cos, a_sin, piv, berr, report = fitted_coefficients(shapes, solve,
                                                                        tol=fit_tol)
    else:
        a_cos, a_sin, piv, berr = solve(shapes)
    alpha = np.deg2rad(pts[:, 3])
    cl = a_cos[inverse] * np.cos(alpha) + a_sin[inverse] * np.sin(alpha)
    check_results(pts, cl, piv[inverse], berr[inverse])
    return cl, report


def solved_on_host(n_solves: int) -> bool:
    """Whether a round of n_solves direct solves runs on the host (HOST_MAX_SOLVES)."""
    return n_solves <= HOST_MAX_SOLVES


def distinct_shapes(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct (t, m, p) rows of validated points [K, 4] and each point's row in them.

    A table at one angle keeps its rows as they are (no sort: the order of the solves, and so
    their batches, stays the table's).
    """
    if np.all(pts[:, 3] == pts[0, 3]):
        return pts[:, :3], np.arange(len(pts))
    shapes, inverse = np.unique(pts[:, :3], axis=0, return_inverse=True)
    return shapes, inverse.reshape(-1)


def _direct_coefficients(shapes, n_panels, order, closed_te, chunk, workers, progress):
    """Direct solves of shapes [J, 3]: `coefficient_chunks` here, or over worker processes."""
    backend = jax.default_backend()
    plan = plan_table(backend, device_memory() if backend != "cpu" else None, len(shapes),
                      usable_cpus(), n_panels, chunk)
    if workers is None:
        workers = 1 if plan.in_process else plan.workers
    from tqdm import tqdm

    with tqdm(total=len(shapes), desc="c_l table", unit="airfoil", disable=not progress,
              delay=PROGRESS_DELAY_S, leave=False, dynamic_ncols=True) as bar:
        if workers == 1:
            return coefficient_chunks(shapes, n_panels, order, closed_te, plan.batches,
                                       bar.update)
        return pool.coefficient_pool(shapes, n_panels, order, closed_te, plan.batches,
                                           int(workers), bar.update)


@uses_float64
def moment_table(points: npt.ArrayLike, *, n_panels: int = DEFAULT_PANELS[-1],
                 closed_te: bool = True, chunk: int = DEFAULT_CHUNK) -> np.ndarray:
    """c_m about c/4 (nose-up positive) for many shapes: `PanelSolution.cm_c4`, in-process.

    One panel count (no Richardson step: the moment only ranks pseudo-goals by the area cost),
    chunked like `lift_table`, padded to a power of two so a few compiled shapes serve every size.

    Args:
      points: [K, 4] array of (thickness %, camber %, camber_position, alpha_deg).
      n_panels: panel count of the solve (int).
      closed_te: closed (default) or open trailing edge.
      chunk: airfoils per compiled batch.
    Returns:
      np.ndarray [K] float64 of c_m,c/4. Raises ConfigError naming shapes with unusable results.
    """
    n = validate_panel_count(n_panels, "n_panels")
    if isinstance(chunk, bool) or not isinstance(chunk, int | np.integer) or chunk < 1:
        raise ConfigError(f"chunk must be a positive int, got {chunk!r}")
    pts = validate_points(points)
    k = len(pts)
    cm, piv, berr = np.empty(k), np.empty(k), np.empty(k)
    size = min(int(chunk), 1 << max(k - 1, 0).bit_length())
    for start in range(0, k, size):
        block = pts[start : start + size]
        m = len(block)
        if m < size:
            block = np.concatenate([block, np.repeat(block[-1:], size - m, axis=0)])
        with SOLVE_LOCK:  # one batched LU at a time in this process (see SOLVE_LOCK)
            sol = solve_airfoils(*(jnp.asarray(block[:, j]) for j in range(4)), n_panels=n,
                                 closed_te=bool(closed_te))
            cm[start : start + m] = np.asarray(sol.cm_c4)[:m]
            piv[start : start + m] = np.asarray(sol.pivot_ratio)[:m]
            berr[start : start + m] = np.asarray(sol.backward_error)[:m]
    check_results(pts, cm, piv, berr)
    return cm


@uses_float64
def lift_coefficient(
    thickness: npt.ArrayLike,
    camber: npt.ArrayLike,
    camber_position: npt.ArrayLike = 0.4,
    alpha_deg: npt.ArrayLike = 0.0,
    *,
    n_panels: int | tuple[int, ...] | list[int] = DEFAULT_PANELS,
    order: float = DEFAULT_ORDER,
    closed_te: bool = True,
) -> np.ndarray:
    """c_l of NACA 4-digit sections, broadcasting over array arguments.

    Args:
      thickness: t in % chord (array-like).
      camber: m in % chord.
      camber_position: p, fraction of chord.
      alpha_deg: angle of attack in degrees.
      n_panels: int (plain solve) or (N1, N2) pair (Richardson extrapolation, default).

    Returns:
      np.ndarray of the broadcast shape (0-d for scalar inputs), float64.
    """
    arrays = np.broadcast_arrays(
        *(np.asarray(v, dtype=np.float64) for v in (thickness, camber, camber_position, alpha_deg))
    )
    shape = arrays[0].shape
    pts = np.stack([a.reshape(-1) for a in arrays], axis=-1)
    return lift_table(pts, n_panels=n_panels, order=order, closed_te=closed_te).reshape(shape)


def method_description(n_panels: int | tuple[int, ...] | list[int] = DEFAULT_PANELS,
                       order: float = DEFAULT_ORDER, closed_te: bool = True, fit: bool = True,
                       fit_tol: float = FIT_TOL, shapes: int | None = None
                       ) -> dict[str, Any]:
    """Everything (besides the points) that changes a lift table's numbers, as a dict.

    Without `fit` the dict is what it was before the lattice fit existed, so direct tables
    cached then stay valid, unless the table's `shapes` (its distinct (t, m, p) count) are
    solved on the host (`solved_on_host`): then it says so.
    """
    description = {
        "method": METHOD_VERSION,
        "geometry": GEOMETRY_CONVENTION,
        "closed_te": bool(closed_te),
        "n_panels": list(normalize_panels(n_panels)),
        "order": validate_order(order),
        "dtype": "float64",
    }
    if not fit and shapes is not None and solved_on_host(int(shapes)):
        description["solver"] = "host/v1"
    if fit:
        tol, min_shapes, checks, points = validate_fit(fit_tol)
        description["fit"] = {"method": FIT_METHOD, "tol": tol, "points": list(points),
                              "checks": checks, "min_shapes": min_shapes}
    return description
