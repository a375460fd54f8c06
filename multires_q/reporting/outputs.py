"""The files of a run directory: c_l table, Figs. 6-7, c_l map, levels, Table IV, Q tables.

Every file is written atomically (`multires_q.core.io`), so a killed run never leaves a truncated
output; `summary.json` is written last by the pipeline. `reporting.plots` (matplotlib, about
0.3 s to import) is imported where a figure is drawn, not at start-up: the figures come while
the baseline still trains.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from multires_q.core.io import save_npz, write_text
from multires_q.discretization import crosslevel
from multires_q.learning import planning
from multires_q.reporting import run_summary
from multires_q.settings import schema

if TYPE_CHECKING:
    from collections.abc import Sequence
    from typing import Protocol

    import numpy.typing as npt

    from multires_q.discretization.crosslevel import LevelMaps
    from multires_q.discretization.hierarchy import Level
    from multires_q.drivers.training import LevelResult

    class FlightRecord(Protocol):
        """What `write_flight_outputs` reads of a report (`experiment.flights.FlightReport`,
        a layer above this one)."""

        @property
        def times(self) -> np.ndarray: ...  # float64[T]
        @property
        def x(self) -> np.ndarray: ...  # float64[K, T, N]
        @property
        def cmd(self) -> np.ndarray: ...  # float64[K, T, N]
        @property
        def cl(self) -> np.ndarray: ...  # float64[K, T]
        @property
        def goal(self) -> np.ndarray | float: ...  # scalar, or float[T] for a goal sequence
        @property
        def band(self) -> float: ...
        @property
        def segments(self) -> tuple[float, ...]: ...

AXIS_LABELS = {"thickness": "thickness (% chord)", "camber": "camber (% chord)",
               "camber_position": "max-camber position (x/c)", "alpha_deg": "alpha (deg)"}


def axis_labels(cfg: schema.Config) -> tuple[str, ...]:
    """Plot labels of the configured state variables."""
    return tuple(AXIS_LABELS.get(name, name) for name in cfg.airfoil.axes)


def action_names(cfg: schema.Config) -> list[str]:
    """Names of the 2N actions (Eq. 12: action 2i = +h_i, 2i+1 = -h_i)."""
    return [f"{sign}{name}" for name in cfg.airfoil.axes for sign in "+-"]


def display_grid(cfg: schema.Config,
                 levels: Sequence[Level]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A plotting grid over the whole domain at the finest spacing (capped at ~400 x 400).

    Returns:
      (x float64[nx], y float64[ny], c_l float64[nx, ny]), each point's c_l from its
      finest level.
    """
    a = cfg.airfoil
    axes = []
    for i in range(2):
        n = int(round((a.upper[i] - a.lower[i]) / levels[-1].grid.h[i])) + 1
        axes.append(np.linspace(a.lower[i], a.upper[i], min(n, 401)))
    x, y = axes
    pts = np.stack(np.meshgrid(x, y, indexing="ij"), axis=-1).reshape(-1, 2)
    level_idx, vertex_idx = crosslevel.locate(levels, pts)
    cl = np.empty(len(pts))
    for j, lv in enumerate(levels):
        sel = level_idx == j
        cl[sel] = lv.cl[vertex_idx[sel]]
    return x, y, cl.reshape(len(x), len(y))


def value_policy_grid(levels: Sequence[Level], q_final: Sequence[np.ndarray],
                      q_initial: Sequence[np.ndarray], x: np.ndarray,
                      y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """V (Eq. 14) and greedy policy (Eq. 15) on a plotting grid, each point from its finest level.

    Args:
      levels: the hierarchy; q_final, q_initial: per level [S_j, A] (one seed), the learned
        table and the table it started from.
      x, y: the plotting grid's axes, [nx] and [ny].

    Returns:
      (V float64[len(x), len(y)], policy int[len(x), len(y)]): the greedy action, or
      plots.POLICY_GOAL at the level's pseudo-goals (episodes end there, so their rows are
      never updated) and plots.POLICY_UNVISITED where the row still equals its initial values.
    """
    from multires_q.reporting import plots

    pts = np.stack(np.meshgrid(x, y, indexing="ij"), axis=-1).reshape(-1, 2)
    level_idx, vertex_idx = crosslevel.locate(levels, pts)
    value, policy = planning.assemble_value_policy(q_final, level_idx, vertex_idx)
    policy = policy.astype(np.int64)
    for j, lv in enumerate(levels):
        sel = np.flatnonzero(level_idx == j)
        v = vertex_idx[sel]
        untouched = np.all(np.asarray(q_final[j])[v] == np.asarray(q_initial[j])[v], axis=-1)
        policy[sel[untouched]] = plots.POLICY_UNVISITED
        policy[sel[lv.pseudo_goals[v]]] = plots.POLICY_GOAL
    shape = (len(x), len(y))
    return value.astype(np.float64).reshape(shape), policy.reshape(shape)


def write_level_outputs(run_dir: Path, cfg: schema.Config, levels: Sequence[Level],
                        results: Sequence[LevelResult],
                        q_initial: Sequence[npt.ArrayLike | None]) -> None:
    """The outputs that need only the levels (written while the baseline may still train).

    `q_initial[j]` is level j's initial table, [S_j, A] or [seeds, S_j, A] (None: zeros).
    """
    from multires_q.reporting import plots

    lv1 = levels[0]
    pts = lv1.coords()
    header = ",".join(cfg.airfoil.axes) + ("," + cfg.goal.output if cfg.goal.output != "c_l"
                                           else ",cl")
    rows = [",".join(f"{v:.6g}" for v in p) + f",{c:.8f}" for p, c in zip(pts, lv1.cl, strict=True)]
    write_text(run_dir / "cl_level1.csv", header + "\n" + "\n".join(rows) + "\n")
    if not cfg.figures:
        return
    if levels[0].grid.ndim != 2:
        return write_ndim_outputs(run_dir, cfg, levels, results, q_initial)
    labels = axis_labels(cfg)
    plots.plot_levels(levels, run_dir / "levels.png", labels=labels)
    x, y, cl = display_grid(cfg, levels)
    plots.plot_cl_map(x, y, cl, cfg.goal.value, run_dir / "cl_map.png", labels=labels)
    if results:
        first = [np.broadcast_to(0.0 if q is None else np.asarray(q), r.q_final.shape)[0]
                 for r, q in zip(results, q_initial, strict=True)]
        value, policy = value_policy_grid(levels, [r.q_final[0] for r in results], first, x, y)
        plots.plot_value_policy(x, y, value, policy, cl, cfg.goal.value,
                                run_dir / "fig7_value_policy.png", labels=labels,
                                action_names=action_names(cfg))


def q_table_arrays(levels: Sequence[Level], results: Sequence[LevelResult],
                   base: LevelResult | None, level_maps: LevelMaps) -> dict:
    """Final Q, snapshots, success, state keys, pseudo-goals and maps per level; the baseline's.

    ``level<j>_keys`` int64[S_j, N]: state s sits at lower + keys[s] h of that level's box
    (summary.json ``levels``), so state s is box vertex s where the level is a whole box."""
    arrays = {}
    for lv, res in zip(levels, results, strict=False):
        arrays[f"level{lv.level}_q"] = res.q_final
        if res.snapshots is not None:
            arrays[f"level{lv.level}_snapshots"] = res.snapshots
        arrays[f"level{lv.level}_episodes"] = res.episodes
        arrays[f"level{lv.level}_success"] = res.success
        arrays[f"level{lv.level}_keys"] = lv.states.keys  # lattice multi-index of each state
        arrays[f"level{lv.level}_pseudo_goals"] = lv.pseudo_goals
        arrays[f"level{lv.level}_up"] = level_maps.up[lv.level - 1]
        arrays[f"level{lv.level}_down"] = level_maps.down[lv.level - 1]
    if base is not None:
        arrays["single_q"] = base.q_final
        arrays["single_success"] = base.success
        arrays["single_episodes"] = base.episodes
        if base.snapshots is not None:
            arrays["single_snapshots"] = base.snapshots
    return arrays


def write_outputs(run_dir: Path, doc: dict, levels: Sequence[Level],
                  results: Sequence[LevelResult], base: LevelResult | None,
                  level_maps: LevelMaps, figures: bool = True) -> None:
    """Table IV, Fig. 6 (`figures`) and the Q tables."""
    from multires_q.reporting import plots

    md, csv = run_summary.table_iv(doc)
    write_text(run_dir / "table4.md", md)
    write_text(run_dir / "table4.csv", csv)
    if figures:
        plots.plot_success(doc, run_dir / "fig6_success.png")
    arrays = q_table_arrays(levels, results, base, level_maps)
    if arrays:
        save_npz(run_dir / "q_tables.npz", config_json=np.str_(json.dumps(doc["config"])),
                 seeds=np.asarray(doc["seeds"]), **arrays)


def write_flight_outputs(run_dir: Path, cfg: schema.Config, levels: Sequence[Level],
                         report: FlightRecord, name: str = "operational") -> None:
    """The operational figure (`<name>.png`) and the plotted flights' histories (`<name>.npz`)."""
    from multires_q.reporting import plots

    cl_map = None
    if cfg.figures and len(cfg.airfoil.axes) == 2:
        lv = levels[0]
        cl_map = (lv.grid.axis_coords(0), lv.grid.axis_coords(1), lv.cl.reshape(lv.grid.shape))
    if cfg.figures:
        plots.plot_flights(report.times, report.x, report.cmd, report.cl, report.goal,
                           report.band, run_dir / f"{name}.png", labels=axis_labels(cfg),
                           cl_map=cl_map, segments=report.segments)
    save_npz(run_dir / f"{name}.npz", times=report.times, x=report.x, cmd=report.cmd,
             cl=report.cl, goal=np.broadcast_to(np.asarray(report.goal), report.times.shape))


# ---- three and more state variables --------------------------------------------------
class ValueSlice(NamedTuple):
    """V and pi of one level on the 2-D slice of its states through one pseudo-goal.

    Attributes:
      axes: the two state axes spanned (i, j); fixed: {axis: value} of every other axis.
      x, y: the slice's lattice coordinates along axes i and j.
      value, policy, cl: float64/int64/float64 [len(x), len(y)]; NaN (policy
        plots.POLICY_UNVISITED) where the level has no state.
    """

    axes: tuple[int, int]
    fixed: dict
    x: np.ndarray
    y: np.ndarray
    value: np.ndarray
    policy: np.ndarray
    cl: np.ndarray


def value_policy_slice(level: Level, q_final: npt.ArrayLike, q_initial: npt.ArrayLike,
                       axes: tuple[int, int] = (0, 1)) -> ValueSlice:
    """Fig. 7 for N >= 3: V (Eq. 14) and pi (Eq. 15) of `level` on a 2-D slice of its states.

    The slice spans `axes` and fixes every other axis at the coordinates of the level's
    pseudo-goal nearest the centre of its box (distance scaled by the box's extent per axis;
    ties: the lowest state index), so it passes through the chosen patch and holds a goal.

    Args:
      level: a `hierarchy.Level`; q_final, q_initial: its learned and initial tables [S, A].
      axes: the two state axes of the slice.
    """
    from multires_q.reporting import plots

    pts = level.coords()
    lo, hi = np.asarray(level.grid.lower), np.asarray(level.grid.upper)
    h = np.asarray(level.grid.h)
    goals = np.flatnonzero(level.pseudo_goals)
    scaled = (pts[goals] - (lo + hi) / 2) / np.where(hi > lo, hi - lo, 1.0)
    anchor = pts[goals[int(np.argmin((scaled ** 2).sum(-1)))]]
    others = [k for k in range(level.grid.ndim) if k not in axes]
    on = np.all(np.abs(pts[:, others] - anchor[others]) <= 1e-6 * h[others], axis=1)
    sel = np.flatnonzero(on)
    a, b = axes
    ij = np.rint((pts[sel][:, [a, b]] - lo[[a, b]]) / h[[a, b]]).astype(np.int64)
    base = ij.min(axis=0)
    ij -= base
    shape = tuple(int(n) + 1 for n in ij.max(axis=0))
    x = lo[a] + h[a] * (base[0] + np.arange(shape[0]))
    y = lo[b] + h[b] * (base[1] + np.arange(shape[1]))
    q, q0 = np.asarray(q_final)[sel], np.asarray(q_initial)[sel]
    pol = q.argmax(axis=-1).astype(np.int64)
    pol[np.all(q == q0, axis=-1)] = plots.POLICY_UNVISITED
    pol[np.asarray(level.pseudo_goals)[sel]] = plots.POLICY_GOAL
    value, cl = np.full(shape, np.nan), np.full(shape, np.nan)
    policy = np.full(shape, plots.POLICY_UNVISITED)
    value[ij[:, 0], ij[:, 1]] = q.max(axis=-1)
    policy[ij[:, 0], ij[:, 1]] = pol
    cl[ij[:, 0], ij[:, 1]] = np.asarray(level.cl)[sel]
    fixed = {k: float(anchor[k]) for k in others}
    return ValueSlice((a, b), fixed, x, y, value, policy, cl)


def write_ndim_outputs(run_dir: Path, cfg: schema.Config, levels: Sequence[Level],
                       results: Sequence[LevelResult],
                       q_initial: Sequence[npt.ArrayLike | None]) -> None:
    """The N-D figures (N >= 3): `patches.png` (where every level sits, pairwise projections)
    and `fig7_value_policy_slice.png` (V and pi of the final level on a slice through its
    patch, `value_policy_slice` of seed 0). Nothing for N = 1."""
    from multires_q.reporting import plots

    if levels[0].grid.ndim < 3:
        return
    labels = axis_labels(cfg)
    plots.plot_patches(levels, run_dir / "patches.png", labels=labels,
                       domain_lower=cfg.airfoil.lower, domain_upper=cfg.airfoil.upper,
                       goal=cfg.goal.value)
    if not results:
        return
    res, q0 = results[-1], q_initial[len(results) - 1]
    first = np.broadcast_to(0.0 if q0 is None else np.asarray(q0), res.q_final.shape)[0]
    sl = value_policy_slice(levels[len(results) - 1], res.q_final[0], first)
    fixed = ", ".join(f"{cfg.airfoil.axes[k]} = {v:.6g}" for k, v in sl.fixed.items())
    plots.plot_value_policy(
        sl.x, sl.y, sl.value, sl.policy, sl.cl, cfg.goal.value,
        run_dir / "fig7_value_policy_slice.png", labels=[labels[k] for k in sl.axes],
        action_names=action_names(cfg),
        title=f"level {len(results)} (seed 0), slice through its goal nearest the box "
              f"centre: {fixed}")
