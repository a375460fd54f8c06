"""Optimality by a cost: where the composite agent ends, against the best shape of the goal set.

With `discretization.area_cost` naming a plant output (``c_d``) and a cap, each finer level sits
where the goal set is cheapest, so the hierarchy should end at the cheapest shape meeting the
goal. `evaluate` measures it (`evaluation.optimum=true`):

- **Where the agent ends.** The composite agent of each seed is flown greedily (no random
  actions, ties to the lowest action) from every valid level-1 start, with the composite
  test's rules (`learning.composite`: hand-offs up at pseudo-goals, down on leaving a finer
  region, failure on leaving the domain, the summed step cap). Each run that ends at a final-
  level pseudo-goal contributes the cost output there.
- **The best shape.** The minimum of the same output over the goal set ``|goal output - g| <=
  delta^M`` on a dense lattice of the whole state box (`evaluation.optimum_h` per axis,
  default the finest level's spacing h^M, on which every final-level vertex lies), by brute
  force on the same plant.

- **The refined optimum.** The lattice minimum is only as good as the lattice: where no
  lattice point near the true optimum lies in the band it can sit percents above it. From the
  cheapest end point (and from the lattice minimum) SLSQP minimises the cost on the goal set
  itself, ``goal output = g`` as an equality constraint, inside the box, with central-difference
  gradients (`refine_minimum`). That needs a smooth plant: a refinement that fails or leaves
  the goal set is reported as not `accepted`, and no excess is taken against it. (The band
  admits points off the goal set, so the lattice minimum may lie below the refined one.)

Reported per seed: runs ended at a goal, the cost at the end (mean, max), their relative
excess over the lattice minimum and over the refined optimum, and the distinct end points
(the `END_POINTS` most frequent, with their counts, cost, goal output and distances to both
minima); with where the minimum lies (on a face of the box or inside it).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np

from multires_q.discretization.grid import LEAVES_DOMAIN, LEAVES_REGION, GridLevel
from multires_q.plants.base import PlantTable
from multires_q.settings import schema

log = logging.getLogger("multires_q")
CHUNK = 200_000  # lattice points per plant call of the brute force
END_POINTS = 10  # distinct end points listed per seed, most frequent first
# Central differences of the refinement step this fraction of each axis's width: truncation
# (step^2) and rounding (1e-16 / step) errors both stay near 1e-12 of the plant's scale.
FD_STEP = 1e-6
# A refined point is on the goal set when |goal output - g| is within this fraction of the
# final band delta^M (the scale the goal is judged at).
FEASIBLE = 1e-3
REFINE_ITERATIONS = 100


def greedy_ends(levels: Sequence, tables: Sequence, q: Sequence[np.ndarray],
                up: Sequence[np.ndarray], down: Sequence[np.ndarray], cap: int
                ) -> tuple[np.ndarray, np.ndarray]:
    """(final-level state index or -1, ended at a final goal) for every valid level-1 start.

    `q[j]`: level j's table [S_j, A] (one seed). The composite rules of `learning.composite`
    without random actions; ties go to the lowest action index.
    """
    M = len(tables)
    start = np.flatnonzero(np.asarray(tables[0].start))
    state = start.copy()
    lev = np.zeros(len(start), np.int64)
    done = np.zeros(len(start), bool)
    ok = np.zeros(len(start), bool)
    goal = [np.asarray(t.goal) for t in tables]
    nbr = [np.asarray(t.neighbors) for t in tables]
    act = [np.argmax(np.asarray(qj), axis=-1) for qj in q]

    def promote():
        """Chain up while on a pseudo-goal; a final-level pseudo-goal is success."""
        while True:
            at_goal = ~done & np.array([goal[lj][s] for lj, s in zip(lev, state, strict=True)],
                                       dtype=bool)
            final = at_goal & (lev == M - 1)
            ok[final] = True
            done[final] = True
            move = at_goal & (lev < M - 1)
            if not move.any():
                return
            for i in np.flatnonzero(move):
                state[i] = up[lev[i]][state[i]]
                lev[i] += 1

    promote()
    for _ in range(int(cap)):
        live = np.flatnonzero(~done)
        if not len(live):
            break
        for i in live:
            nxt = nbr[lev[i]][state[i], act[lev[i]][state[i]]]
            if nxt == LEAVES_DOMAIN or (nxt == LEAVES_REGION and lev[i] == 0):
                done[i] = True  # failure
            elif nxt == LEAVES_REGION:
                state[i] = down[lev[i]][state[i]]
                lev[i] -= 1
            else:
                state[i] = nxt
        promote()
    end = np.where(ok, state, -1)
    return end, ok


def brute_force_minimum(cfg: schema.Config, table: PlantTable, cost: str, band: float,
                        spacing: Sequence[float], coarse: int = 5) -> dict:
    """The minimum of output `cost` over the goal set on the lattice `spacing` of the box.

    Every lattice point that can be in the goal set is evaluated: the goal output is first
    tabled on the lattice thinned `coarse` times per axis (where that divides it), and the
    dense lattice is evaluated in every coarse cell whose corners come within the band plus a
    margin, the largest corner spread of any cell (a cell is left out only if its goal output
    would have to vary inside it by more than it does across any whole cell). ``coarse=1``
    evaluates the whole lattice.
    """
    a = cfg.airfoil
    grid = GridLevel(tuple(a.lower), tuple(a.upper), tuple(float(h) for h in spacing))
    g = cfg.goal.value
    steps = np.asarray(grid.shape) - 1
    f = np.array([coarse if s % coarse == 0 and s >= coarse else 1 for s in steps])
    if np.all(f == 1):
        candidates = np.arange(grid.n_vertices)
    else:
        thin = GridLevel(grid.lower, grid.upper, tuple(np.asarray(grid.h) * f))
        c = table(thin.vertices(), (cfg.goal.output,))[:, 0].reshape(thin.shape)
        lo, hi = c, c
        for axis in range(c.ndim):  # min and max over each cell's 2^N corners
            take = [slice(None)] * c.ndim
            first, second = list(take), list(take)
            first[axis], second[axis] = slice(0, -1), slice(1, None)
            lo = np.minimum(lo[tuple(first)], lo[tuple(second)])
            hi = np.maximum(hi[tuple(first)], hi[tuple(second)])
        margin = float(np.max(hi - lo))
        cells = np.argwhere((hi + margin >= g - band) & (lo - margin <= g + band))
        offsets = np.stack(np.meshgrid(*[np.arange(k + 1) for k in f], indexing="ij"),
                           -1).reshape(-1, len(f))
        multi = (cells[:, None, :] * f + offsets[None]).reshape(-1, len(f))
        candidates = np.unique(grid.flat_index(multi))
    names = (cfg.goal.output, cost)
    best, where, members = np.inf, None, 0
    for s in range(0, len(candidates), CHUNK):
        pts = grid.coords(candidates[s:s + CHUNK])
        vals = table(pts, names)
        inside = np.abs(vals[:, 0] - g) <= band
        members += int(inside.sum())
        if inside.any():
            k = np.flatnonzero(inside)[np.argmin(vals[inside, 1])]
            if vals[k, 1] < best:
                best, where = float(vals[k, 1]), pts[k]
    out = {"spacing": [float(h) for h in spacing], "lattice_points": int(grid.n_vertices),
           "evaluated": int(len(candidates)), "goal_set_points": members}
    if where is None:
        return dict(out, minimum=None, at=None, on_faces=[])
    on_face = [a.axes[i] + ("=lower" if np.isclose(where[i], a.lower[i]) else "=upper")
               for i in range(len(a.axes))
               if np.isclose(where[i], a.lower[i]) or np.isclose(where[i], a.upper[i])]
    return dict(out, minimum=best, at=dict(zip(a.axes, map(float, where), strict=True)),
                on_faces=on_face)


def refine_minimum(cfg: schema.Config, table: PlantTable, cost: str, band: float,
                   starts: Sequence[np.ndarray]) -> dict:
    """The minimum of output `cost` on the goal set ``goal output = g`` in the box, by SLSQP.

    Each of `starts` (state points [N]) is refined; the lowest feasible result is kept. Every
    plant call is one batch: the point and its 2N central-difference neighbours (one-sided at
    a face of the box), so a step costs one call.

    Returns:
      {"minimum", "at", "goal_output", "accepted", "success", "message", "plant_calls"}, with
      `accepted` true when SLSQP converged on the goal set (within FEASIBLE delta^M). The band
      admits points off the goal set, so the lattice minimum may lie below it.
    """
    from scipy.optimize import minimize

    a = cfg.airfoil
    lo, hi = np.asarray(a.lower, np.float64), np.asarray(a.upper, np.float64)
    step = FD_STEP * (hi - lo)
    names, g = (cfg.goal.output, cost), cfg.goal.value
    memo: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def at(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(values [2], gradients [2, N]) of (goal output, cost) at x."""
        x = np.clip(np.asarray(x, np.float64), lo, hi)
        if x.tobytes() not in memo:
            plus = np.minimum(x + np.diag(step), hi)
            minus = np.maximum(x - np.diag(step), lo)
            v = table.evaluate(np.vstack([x[None], plus, minus]), names)
            n = len(x)
            grad = (v[1:n + 1] - v[n + 1:]).T / (plus - minus).diagonal()
            memo[x.tobytes()] = (v[0], grad)
        return memo[x.tobytes()]

    best = None
    for x0 in starts:
        res = minimize(lambda x: at(x)[0][1], np.asarray(x0, np.float64),
                       jac=lambda x: at(x)[1][1], method="SLSQP",
                       bounds=list(zip(lo, hi, strict=True)),
                       constraints=[{"type": "eq", "fun": lambda x: at(x)[0][0] - g,
                                     "jac": lambda x: at(x)[1][0]}],
                       options={"maxiter": REFINE_ITERATIONS, "ftol": 1e-14})
        x = np.clip(res.x, lo, hi)
        out, _ = at(x)
        row = {"minimum": float(out[1]), "at": dict(zip(a.axes, map(float, x), strict=True)),
               "goal_output": float(out[0]), "success": bool(res.success),
               "message": str(res.message)}
        feasible = abs(out[0] - g) <= FEASIBLE * band
        row["accepted"] = bool(res.success and feasible)
        if best is None or (row["accepted"], -row["minimum"]) > (best["accepted"],
                                                                  -best["minimum"]):
            best = row
    return dict(best, plant_calls=len(memo))


def end_points(cfg: schema.Config, table: PlantTable, pts: np.ndarray, values: np.ndarray,
               minima: dict[str, np.ndarray | None]) -> dict:
    """The distinct end points of one seed: how many, and the `END_POINTS` most frequent.

    Args:
      pts: [K, N] the runs' end points (repeats included); values: [K] the cost there;
      minima: {"lattice_minimum" / "refined_optimum": its point [N] or None}.
    """
    if not len(pts):
        return {"distinct_ends": 0, "ends": []}
    uniq, first, count = np.unique(pts, axis=0, return_index=True, return_counts=True)
    order = np.lexsort((values[first], -count))[:END_POINTS]
    goal = table(uniq[order], (cfg.goal.output,))[:, 0]
    ends = []
    for k, i in enumerate(order):
        row = {"at": dict(zip(cfg.airfoil.axes, map(float, uniq[i]), strict=True)),
               "count": int(count[i]), "cost": float(values[first[i]]),
               "goal_output": float(goal[k])}
        for name, m in minima.items():
            row[f"distance_to_{name}"] = None if m is None else float(
                np.linalg.norm(uniq[i] - m))
        ends.append(row)
    out = {"distinct_ends": int(len(uniq)), "ends": ends}
    for name, m in minima.items():
        d = None if m is None else np.linalg.norm(pts - m, axis=1)
        out[f"mean_distance_to_{name}"] = None if d is None else float(d.mean())
        out[f"max_distance_to_{name}"] = None if d is None else float(d.max())
    return out


def against_refined(cfg: schema.Config, table: PlantTable, cost: str, band: float, ref: dict,
                    seeds: list[dict], ends: list[tuple[np.ndarray, np.ndarray]]) -> dict | None:
    """Refine the optimum from the cheapest end and the lattice minimum (`refine_minimum`), and
    add each seed's end points and its excess over the refined optimum to its row of `seeds`.

    Args:
      ref: `brute_force_minimum`'s answer; ends: per seed (end points [K, N], cost there [K]).
    Returns:
      the refinement, or None when no run ended at a goal and the goal set is empty.
    """
    lattice_at = None if ref["at"] is None else np.array(list(ref["at"].values()))
    cheapest = [(values.min(), pts[np.argmin(values)]) for pts, values in ends if len(values)]
    starts = [min(cheapest, key=lambda c: c[0])[1]] if cheapest else []
    starts += [lattice_at] if lattice_at is not None else []
    refined = refine_minimum(cfg, table, cost, band, starts) if starts else None
    refined_at = np.array(list(refined["at"].values())) if refined and refined["accepted"] \
        else None
    for row, (pts, values) in zip(seeds, ends, strict=True):
        row.update(end_points(cfg, table, pts, values, {"lattice_minimum": lattice_at,
                                                        "refined_optimum": refined_at}))
        if len(values) and refined_at is not None and refined["minimum"]:
            row.update(mean_excess_refined=float(values.mean() / refined["minimum"] - 1),
                       max_excess_refined=float(values.max() / refined["minimum"] - 1))
    return refined


def evaluate(cfg: schema.Config, table: PlantTable, levels: Sequence, tables: Sequence,
             results: Sequence, maps, env_params: Sequence) -> dict:
    """summary.json's ``optimum``: the cost at the composite agent's ends vs the brute force."""
    import time

    t0 = time.perf_counter()
    cost = cfg.discretization.area_cost
    cost = {"moment": "c_m"}.get(cost, cost)  # moment ranks by |c_m|: report c_m itself
    if cost not in table.plant.output_names:
        return {"skipped": f"discretization.area_cost={cfg.discretization.area_cost!r} is not "
                           f"an output of plant {table.plant.name!r}"}
    band = levels[-1].goal_band
    spacing = cfg.evaluation.optimum_h or list(levels[-1].grid.h)
    ref = brute_force_minimum(cfg, table, cost, band, spacing)
    cap = int(sum(int(p.max_steps) for p in env_params))
    seeds, ends = [], []
    final = levels[-1]
    for k in range(np.asarray(results[0].q_final).shape[0]):
        q = [np.asarray(r.q_final)[k] for r in results]
        end, ok = greedy_ends(levels, tables, q, maps.up, maps.down, cap)
        pts = final.coords()[end[ok]] if ok.any() else np.empty((0, len(cfg.airfoil.axes)))
        values = table(pts, (cost,))[:, 0] if len(pts) else np.empty(0)
        row = {"runs": int(len(end)), "ended_at_goal": float(ok.mean()) if len(end) else 0.0}
        if len(values):
            row.update(mean=float(values.mean()), max=float(values.max()),
                       min=float(values.min()))
            if ref["minimum"]:
                row.update(mean_excess=float(values.mean() / ref["minimum"] - 1),
                           max_excess=float(values.max() / ref["minimum"] - 1))
        seeds.append(row)
        ends.append((pts, values))
    worst = max((r.get("mean_excess", np.inf) for r in seeds), default=None)
    refined = against_refined(cfg, table, cost, band, ref, seeds, ends)
    out = {"output": cost, "goal_output": cfg.goal.output, "goal_band": band,
           "reference": ref, "refined": refined, "seeds": seeds,
           "worst_mean_excess": None if worst is None or not np.isfinite(worst) else worst,
           "seconds": time.perf_counter() - t0}
    log.info("optimum: %s at the composite agent's ends %s; minimum over the goal set %s at %s "
             "(%s lattice points evaluated), refined %s", cost,
             ", ".join(f"{r['mean']:.5g}" for r in seeds if "mean" in r) or "-",
             None if ref["minimum"] is None else f"{ref['minimum']:.5g}", ref["at"],
             f"{ref['evaluated']:,} of {ref['lattice_points']:,}",
             "-" if refined is None else f"{refined['minimum']:.5g} at {refined['at']}"
             + ("" if refined["accepted"] else " (not accepted)"))
    return out
