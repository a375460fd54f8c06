"""The machine-readable summary of a run: curves, episodes to target, Table IV, timings.

Everything `summary.json` holds is assembled here from the run's results, by pure functions:
a level and the single-resolution baseline get their learning fields from the same function
(`learning_fields`), and `build_summary` puts the whole document together.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from multires_q.core import stats
from multires_q.discretization import hierarchy
from multires_q.discretization.grid import StateCounts, single_resolution_counts
from multires_q.drivers.training import LevelResult
from multires_q.learning.level_env import EnvParams
from multires_q.reporting import convergence
from multires_q.settings import adapter, schema

if TYPE_CHECKING:
    from collections.abc import Iterable, Sequence

    import numpy.typing as npt

    from multires_q.learning.learner import LearnerConfig

SUCCESS_TARGET = 0.98
# The paper's Table IV (g_f = 0.2, M = 3).
PAPER_TABLE_IV = {"multiresolution": {"states": 8881, "state_action_pairs": 35524},
                  "single_resolution": {"states": 100651, "state_action_pairs": 402604}}


def success_curve(episodes: npt.ArrayLike, success: npt.ArrayLike) -> list[list[float]]:
    """[[episodes, mean, lower, upper], ...] over seeds (see stats.summarize_over_seeds).

    Args:
      episodes: [R] the x value of each snapshot (episodes, or transitions).
      success: [seeds, R] Monte Carlo success of each snapshot.
    """
    mean, lower, upper = stats.summarize_over_seeds(np.asarray(success))
    return [[int(e), float(m), float(lo), float(hi)]
            for e, m, lo, hi in zip(episodes, mean, lower, upper, strict=True)]


def episodes_to_target(curve: Iterable[Sequence[float]],
                       target: float = SUCCESS_TARGET) -> int | None:
    """First recorded episode count whose mean success reaches `target`, or None."""
    for e, m, _, _ in curve:
        if m >= target:
            return int(e)
    return None


def steps_curve(result: LevelResult) -> list[float]:
    """Mean (over seeds) cumulative environment transitions of one learner at each snapshot."""
    return [float(v) for v in np.cumsum(result.chunk_steps, axis=1).mean(axis=0)]


def steps_to_target(curve: Iterable[Sequence[float]], steps: Iterable[float],
                    target: float = SUCCESS_TARGET) -> float | None:
    """Mean environment transitions per learner when the mean success first reaches target."""
    for (_, m, _, _), n in zip(curve, steps, strict=True):
        if m >= target:
            return n
    return None


def learning_fields(result: LevelResult) -> dict:
    """The success and experience fields of one trained grid (a level or the baseline)."""
    curve = success_curve(result.episodes, result.success)
    steps = steps_curve(result)
    return {"success_curve": curve, "episodes_to_98": episodes_to_target(curve),
            "env_steps": result.env_steps, "env_steps_curve": steps,
            "env_steps_to_98": steps_to_target(curve, steps)}


def seed_interval(per_seed: npt.ArrayLike) -> dict:
    """Mean and 95 % t-interval of one number measured per seed (e.g. composite success).

    Args:
      per_seed: [seeds].
    """
    per_seed = np.asarray(per_seed, np.float64)
    mean, lower, upper = stats.summarize_over_seeds(per_seed[:, None])
    return {"mean": float(mean[0]), "lower": float(lower[0]), "upper": float(upper[0]),
            "per_seed": [float(c) for c in per_seed]}


def clean(values: Iterable[float]) -> list[float]:
    """Floats rounded to 12 significant digits (0.5 * 0.2**2 prints as 0.02, not 0.0200...04)."""
    return [float(f"{v:.12g}") for v in values]


def counts_fields(c: StateCounts) -> dict:
    """States and state-action pairs as JSON fields."""
    return {"states": int(c.states), "state_action_pairs": int(c.state_actions)}


def level_row(lv: hierarchy.Level, params: EnvParams, result: LevelResult | None,
              episodes: int, ceiling: float | None) -> dict:
    """One entry of `levels` in summary.json."""
    row = {"level": lv.level, "spacing": clean(lv.grid.h), "lower": clean(lv.grid.lower),
           "upper": clean(lv.grid.upper), "goal_band": clean([lv.goal_band])[0],
           "states": lv.n_states, "state_action_pairs": lv.n_states * lv.grid.n_actions,
           "pseudo_goals": int(lv.pseudo_goals.sum()), "step_cap": int(params.max_steps),
           "episodes": episodes if result is not None else 0,
           "success_curve": [], "episodes_to_98": None, "optimal_policy_success": ceiling}
    if result is not None:
        row.update(learning_fields(result))
    return row


def resolution_fields(levels: Sequence[hierarchy.Level], base: LevelResult | None,
                      base_learner: LearnerConfig,
                      skipped: dict | None = None) -> tuple[dict, dict]:
    """`multiresolution` and `single_resolution`: counts (Eqs. 8-11), the paper's, baseline.

    `base_learner` is the baseline's `qlearning.LearnerConfig` (its num_envs and epsilon
    schedule are reported beside its curve).
    """
    counts = hierarchy.hierarchy_counts(levels)
    single_counts = single_resolution_counts(levels[0].domain_lower, levels[0].domain_upper,
                                             levels[-1].grid.h)
    multi = counts_fields(counts)
    if all(lv.is_box for lv in levels):
        multi["states_eq8"] = int(hierarchy.hierarchy_counts_formula(levels).states)
    multi["paper"] = PAPER_TABLE_IV["multiresolution"]
    multi["fraction_of_single"] = counts.states / single_counts.states
    # The paper's "almost 90 %" reduction, as the fraction of state-action pairs kept.
    multi["state_action_pairs_fraction_of_single"] = (counts.state_actions
                                                      / single_counts.state_actions)
    single = counts_fields(single_counts)
    single["paper"] = PAPER_TABLE_IV["single_resolution"]
    single["trained"] = base is not None
    single["skipped"] = skipped if base is None else None  # {reason, states, limit}
    if base is not None:
        single["episodes"] = int(base.episodes[-1])
        single.update(learning_fields(base))
        single["num_envs"] = base_learner.num_envs
        single["eps_decay_episodes"] = base_learner.horizon
    return multi, single


def timings(panel_s: float, results: Sequence[LevelResult], base: LevelResult | None,
            other_eval_s: float) -> dict:
    """Seconds per part spent by this process (they overlap when the baseline trains beside
    the levels). A level or baseline loaded from its checkpoint was trained by an earlier
    process: its entries here are None and its seconds are in `resumed_timings`."""
    trained = [r for r in [*results, *([base] if base is not None else [])] if not r.resumed]
    out = {"panel": panel_s, "learning": sum(r.learn_s for r in trained),
           "evaluation": other_eval_s + sum(r.eval_s for r in trained),
           "levels_learning": [None if r.resumed else r.learn_s for r in results],
           "levels_evaluation": [None if r.resumed else r.eval_s for r in results]}
    if base is not None:
        out["single_resolution_learning"] = None if base.resumed else base.learn_s
    return out


def resumed_timings(results: Sequence[LevelResult], base: LevelResult | None) -> dict | None:
    """The seconds of what this process loaded from checkpoints, as the process that trained
    it measured them (summary.json's `timings_s_resumed`); None when nothing was loaded."""
    loaded = [r for r in [*results, *([base] if base is not None else [])] if r.resumed]
    if not loaded:
        return None
    out = {"from_checkpoint": [f"level_{j + 1}" for j, r in enumerate(results) if r.resumed],
           "learning": sum(r.learn_s for r in loaded),
           "evaluation": sum(r.eval_s for r in loaded),
           "levels_learning": [r.learn_s if r.resumed else None for r in results],
           "levels_evaluation": [r.eval_s if r.resumed else None for r in results]}
    if base is not None and base.resumed:
        out["from_checkpoint"].append("single_resolution")
        out["single_resolution_learning"] = base.learn_s
    return out


def build_summary(cfg: schema.Config, *, fingerprint: str, seeds: Sequence[int],
                  levels: Sequence[hierarchy.Level], level_params: Sequence[EnvParams],
                  results: Sequence[LevelResult], base: LevelResult | None,
                  base_learner: LearnerConfig, composite: dict | None, optimal: dict | None,
                  timings_s: dict, provenance: dict, resources: dict | None = None,
                  max_success: dict | None = None) -> dict:
    """The whole `summary.json` document (`complete` is set by the writer, last).

    `max_success`: the exact bounds on success (`drivers.ceiling.max_success_bounds`).
    """
    rows = [level_row(lv, p, results[j] if results else None, cfg.agent.episodes_per_level,
                      optimal["levels"][j] if optimal and "levels" in optimal else None)
            for j, (lv, p) in enumerate(zip(levels, level_params, strict=True))]
    verdicts = convergence.assess(rows, composite, optimal, max_success,
                                  cfg.agent.episodes_per_level) if results else None
    for row, v in zip(rows, verdicts["levels"] if verdicts else [], strict=False):
        row["converged"] = v["converged"]
    multi, single = resolution_fields(levels, base, base_learner,
                                      adapter.baseline_skip_reason(cfg, levels))
    trained = [*results, *([base] if base is not None else [])]
    env_steps = sum(r.env_steps for r in trained)
    steps_here = sum(r.env_steps for r in trained if not r.resumed)  # what `learning` timed
    return {
        "complete": False, "config_fingerprint": fingerprint, "name": cfg.name,
        "goal": cfg.goal.value, "final_goal_band": levels[-1].goal_band, "levels": rows,
        "composite_success": composite, "optimal_policy": optimal, "max_success": max_success,
        "convergence": verdicts,
        "multiresolution": multi, "single_resolution": single, "timings_s": timings_s,
        "timings_s_resumed": resumed_timings(results, base),
        # With the baseline beside the levels their timings overlap (total is the wall time).
        "baseline_concurrent": bool(base is not None and cfg.baseline.concurrent
                                    and cfg.learner == "hierarchy"),
        "throughput": {"env_steps": env_steps, "env_steps_per_s": (
            steps_here / timings_s["learning"] if timings_s["learning"] else None)},
        "seeds": list(seeds), "config": schema.to_dict(cfg), "provenance": provenance,
        # The size limits and the memory estimate they were checked against (settings.limits).
        "resources": resources,
    }


def table_iv(summary: dict) -> tuple[str, str]:
    """Table IV (states and state-action pairs) as Markdown and CSV, ours next to the paper's."""
    ndim = len(summary["levels"][0]["spacing"])
    rows = [("Multiresolution (this run)", summary["multiresolution"]),
            ("Multiresolution (paper)", PAPER_TABLE_IV["multiresolution"]),
            ("Single-resolution (this run)", summary["single_resolution"]),
            ("Single-resolution (paper)", PAPER_TABLE_IV["single_resolution"])]
    if ndim != 2:  # the paper's rows are its 2-D example: no comparison in N-D
        rows = [rows[0], (f"Single-resolution, by formula (Eqs. 10-11, {ndim}-D)", rows[2][1])]
    rows += [(f"  level {lv['level']} (h = {', '.join(f'{h:g}' for h in lv['spacing'])})",
              lv) for lv in summary["levels"]]
    md = ["| | States | State-Action Pairs |", "|---|---:|---:|"]
    md += [f"| {name} | {r['states']:,} | {r['state_action_pairs']:,} |" for name, r in rows]
    csv = ["row,states,state_action_pairs"]
    csv += [f"\"{name.strip()}\",{r['states']},{r['state_action_pairs']}" for name, r in rows]
    if ndim != 2:
        multi = summary["multiresolution"]
        frac = multi["state_action_pairs_fraction_of_single"]
        md += ["", f"State-action pairs kept: {frac:.3g} of single resolution "
                   f"({1 / frac:,.0f} times fewer)."]
        csv += [f"\"fraction of single resolution\",{multi['fraction_of_single']:.6g},{frac:.6g}"]
    return "\n".join(md) + "\n", "\n".join(csv) + "\n"
