"""The inviscid plant: c_l and c_m,c/4 of NACA 4-digit sections by the doublet panel method.

c_l comes from the (cached, Richardson-extrapolated, lattice-fitted) lift table exactly as the
paper reproduction has always used it (`aero.cache`, `aero.panel.lift_table_report`); c_m,c/4
from `aero.panel.moment_table` (one panel count; it ranks pseudo-goals). The panel method has
no drag.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np

from multires_q.plants import naca
from multires_q.plants.base import Output, Plant

log = logging.getLogger("multires_q")


def panel_counts(value, name: str = "n_panels") -> int | tuple[int, int]:
    """The panel counts of a table: None -> the Richardson step of 64 and 128 panels; an even
    int -> a plain solve; a pair [N1, N2] (N1 < N2) -> the Richardson step of those counts."""
    from multires_q.aero import solver
    from multires_q.aero.airfoil import validate_panel_count
    from multires_q.core.errors import ConfigError

    if value is None:
        return tuple(solver.DEFAULT_PANELS)
    if isinstance(value, list | tuple) or hasattr(value, "__len__"):
        pair = list(value)
        if len(pair) != 2:
            raise ConfigError(f"{name} must be null, an even int or a pair [N1, N2] for the "
                              f"Richardson step, got {pair}")
        n1, n2 = (validate_panel_count(v, name) for v in pair)
        if not n1 < n2:
            raise ConfigError(f"{name}: the Richardson pair needs N1 < N2, got {pair}")
        return (n1, n2)
    return validate_panel_count(value, name)


class PanelPlant(Plant):
    """c_l and c_m of NACA 4-digit sections (t %, m %, p, alpha deg) by the panel method.

    Args:
      n_panels: an even panel count, a pair (N1, N2) for the Richardson step of those counts,
        or None for the Richardson step of 64 and 128 panels (`panel_counts`).
      cache_dir: the lift-table cache (None: solve every table).
      fit, fit_tol: the verified lattice fit of big tables (`aero.fit`).
      progress: a progress bar for long tables.
    """

    name = "panel"
    axes = naca.AXES
    outputs = (Output("c_l"), Output("c_m"))
    logs_tables = True  # its own log line per table (with the lattice fit's report)
    has_direct = True  # `direct=True`: every c_l solved, never the lattice fit

    def __init__(self, n_panels: int | Sequence[int] | None = None,
                 cache_dir: str | None = None,
                 fit: bool = True, fit_tol: float = 1e-9, progress: bool = False):
        self._n_panels = panel_counts(n_panels)
        self._cache_dir = cache_dir
        self._fit = {"fit": bool(fit), "fit_tol": float(fit_tol)}
        self._progress = bool(progress)

    def evaluate(self, points: np.ndarray) -> np.ndarray:
        return self.evaluate_outputs(points, self.output_names)

    def evaluate_outputs(self, points: np.ndarray, names: Sequence[str],
                         direct: bool = False) -> np.ndarray:
        """The named outputs at points [K, 4]; `direct`: every c_l solved (no lattice fit)."""
        from multires_q.aero import panel

        cols = []
        for name in names:
            if name == "c_l":
                cols.append(self.lift(points, direct=direct))
            elif name == "c_m":
                cols.append(panel.moment_table(points))
            else:
                self.output_index(name)
        return np.stack(cols, axis=1) if cols else np.empty((len(points), 0))

    def lift(self, full: np.ndarray, *, direct: bool = False) -> np.ndarray:
        """c_l float64[K] at (t, m, p, alpha) [K, 4], cached like every table."""
        import time

        from multires_q.aero import cache, panel

        settings = dict(self._fit, fit=False) if direct else self._fit
        t0 = time.perf_counter()
        hit = False
        if self._cache_dir is not None:
            table = cache.cached_lift_table_info(full, cache_dir=self._cache_dir,
                                                 n_panels=self._n_panels, progress=self._progress,
                                                 **settings)
            cl, hit, fit = table.cl, table.hit, table.fit
        else:
            cl, report = panel.lift_table_report(full, n_panels=self._n_panels,
                                                 progress=self._progress, **settings)
            fit = report._asdict() if report is not None else None
        seconds = time.perf_counter() - t0
        how = ""
        if fit is not None and fit["fitted_shapes"]:
            how = (f" ({fit['fitted_shapes']:,} of {fit['shapes']:,} shapes from a verified fit, "
                   f"{fit['solves']:,} direct solves, worst check error "
                   f"{fit['max_check_error']:.1e})")
        if hit:
            log.info("c_l table: %s vertices from the cache (%.2f s)%s", f"{len(full):,}",
                     seconds, how)
        else:
            log.info("c_l table: %s vertices, %s vertices/s, %.1f s%s", f"{len(full):,}",
                     f"{len(full) / seconds:,.0f}" if seconds > 0 else "-", seconds, how)
        return np.asarray(cl, dtype=np.float64)

    def identity(self) -> str | None:
        return None  # cached by `aero.cache`, keyed by the points and every panel setting

    def describe(self) -> dict:
        return dict(super().describe(), identity=f"panel(n_panels={self._n_panels}, "
                    f"fit={self._fit['fit']}, fit_tol={self._fit['fit_tol']})")
