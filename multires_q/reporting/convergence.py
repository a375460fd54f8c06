"""Whether a run's learning has converged: each level's final success against its Q* score.

Q-learning converges to Q* (Eq. 1; `learning.planning`), so the Monte Carlo score of Q*'s
policy under the same test (`drivers.ceiling`, summary.json's `optimal_policy`) is where each
level's success curve goes with more episodes. A level is **converged** when its final mean
success over seeds is within `MARGIN` of that score (or above it):

    converged_j = success_j >= optimal_policy_success_j - MARGIN

Without a Q* score (`evaluation.ceiling_runs=0`, or a level too large for value iteration on
the host) the verdict falls back on the curve: converged when it is no longer rising, i.e. the
mean success of the snapshots in the last quarter of the level's episodes is at most `MARGIN`
above that of the quarter before. A plateau is a weaker verdict (a curve can stall below Q*),
so `basis` says which rule gave it; with one snapshot and no Q* score there is no verdict
(None). The run is converged when every level is; the composite agent gets the same verdict
against the composite Q* score, reported beside the levels'.
"""

from __future__ import annotations

from collections.abc import Sequence

# Two standard errors of a final success near 0.5 at the default 5 seeds x 500 runs
# (sqrt(0.25 / 2500) = 0.01); Q*'s own score is known to +-0.005 (10,000 runs). A level closer
# to its Q* score than this cannot be told from it by the test.
MARGIN = 0.02
WINDOW = 0.25  # the plateau rule compares the last quarter of the episodes with the one before


def rise(curve: Sequence[Sequence[float]]) -> float | None:
    """Mean success of the last `WINDOW` of the episodes minus the `WINDOW` before, or None.

    Args:
      curve: [[episodes, mean, lower, upper], ...] (`run_summary.success_curve`).
    """
    if len(curve) < 2:
        return None
    end = curve[-1][0]
    last = [m for e, m, *_ in curve if e > (1 - WINDOW) * end]
    before = [m for e, m, *_ in curve if (1 - 2 * WINDOW) * end < e <= (1 - WINDOW) * end]
    if not before:  # fewer snapshots than windows: the last one against the one before it
        last, before = [curve[-1][1]], [curve[-2][1]]
    return sum(last) / len(last) - sum(before) / len(before)


def verdict(success: float, optimal: float | None, curve: Sequence[Sequence[float]] = ()
            ) -> dict:
    """One learner's verdict: {success, optimal_policy_success, gap, rise, basis, converged}."""
    up = rise(curve)
    if optimal is not None:
        basis, converged = "optimal_policy", success >= optimal - MARGIN
    elif up is not None:
        basis, converged = "plateau", up <= MARGIN
    else:
        basis, converged = None, None
    return {"success": success, "optimal_policy_success": optimal,
            "gap": None if optimal is None else optimal - success, "rise": up, "basis": basis,
            "converged": converged}


def advice(level: int, states: int, episodes: int) -> str:
    """The setting that helps an unconverged level: more episodes, or fewer states."""
    more = f"agent.episodes_per_level (now {episodes:,})"
    fewer = "discretization.h" if level == 1 else "discretization.area_cap or discretization.h"
    if episodes >= states:
        return f"raise {more}, or shrink the level ({states:,} states) with {fewer}"
    return f"shrink the level ({states:,} states, more than its episodes) with {fewer}, or " \
           f"raise {more}"


def assess(rows: Sequence[dict], composite: dict | None, optimal: dict | None,
           max_success: dict | None, episodes: int) -> dict:
    """summary.json's `convergence`: every level's verdict and the composite agent's.

    Args:
      rows: summary.json's `levels` (with `success_curve`, `optimal_policy_success`, `states`).
      composite: the composite agent's {mean, ...}; optimal: `optimal_policy`; max_success:
        the exact bounds (`drivers.ceiling.max_success_bounds`); episodes: per level.
    """
    bound = max_success if max_success and "levels" in max_success else None
    levels = []
    for j, row in enumerate(rows):
        curve = row["success_curve"]
        v = verdict(curve[-1][1], row["optimal_policy_success"], curve)
        v = {"level": row["level"], **v,
             "max_success": None if bound is None else bound["levels"][j]}
        if v["converged"] is False:
            v["advice"] = advice(row["level"], row["states"], episodes)
        levels.append(v)
    comp = None
    if composite is not None:
        q = ((optimal or {}).get("composite") or {}).get("mean")
        comp = dict(verdict(composite["mean"], q),
                    max_success=None if bound is None else bound["composite"])
    known = [v["converged"] for v in levels]  # the run's verdict is its levels'
    return {"margin": MARGIN, "converged": None if None in known else all(known),
            "levels": levels, "composite": comp}


def warning_lines(block: dict) -> list[str]:
    """One line per unconverged level: its success, its Q* score and the setting to raise."""
    lines = []
    for v in block["levels"]:
        if v["converged"] is not False:
            continue
        if v["basis"] == "optimal_policy":
            why = (f"success {v['success']:.3f}, more than {block['margin']:g} below its Q* "
                   f"policy's {v['optimal_policy_success']:.3f}")
        else:
            why = (f"success {v['success']:.3f} still rising ({v['rise']:+.3f} over the last "
                   f"quarter of its episodes; no Q* score)")
        lines.append(f"level {v['level']} has not converged: {why}; {v['advice']}")
    return lines
