"""Three and four morphing dimensions: `experiment=three_dof` and `four_dof` cold.

End to end, cold: a fresh panel cache each and no XLA cache (`compile_cache_dir=null`); wall
time, peak memory (the run's whole process tree, and its largest process), composite success
with its ceiling, states per level against the single-resolution count by formula. Copies
each run's Fig. 6, value/policy slice and patches figures to docs/img/<experiment>_*.png.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from bench.helpers import common

TARGETS = {"three_dof": {"composite_min": 0.97, "wall_max_s": 300.0},
           "four_dof": {"composite_min": 0.95, "wall_max_s": 900.0, "states_max": 200_000,
                        "peak_rss_max_gib": 8.0}}
FIGURES = ("fig6_success.png", "fig7_value_policy_slice.png", "patches.png")
LEVEL_KEYS = ("level", "spacing", "lower", "upper", "states", "state_action_pairs",
              "pseudo_goals", "episodes", "episodes_to_98", "optimal_policy_success")


def targets_met(name: str, row: dict, peak_tree: float) -> tuple[dict, dict]:
    """(the experiment's targets, whether each holds)."""
    t = TARGETS.get(name, {})
    met = {}
    if "composite_min" in t:
        met["composite"] = row["composite_success"]["mean"] >= t["composite_min"]
    if "wall_max_s" in t:
        met["wall"] = row["wall_s"] < t["wall_max_s"]
    if "states_max" in t:
        met["states"] = row["states"] < t["states_max"]
    if "peak_rss_max_gib" in t:
        met["memory"] = peak_tree / 1024 < t["peak_rss_max_gib"]
    return t, met


def ndim_row(name: str, summary: dict, wall: float, peak_tree: float, peak_one: float) -> dict:
    """One experiment's measured numbers and whether its targets hold."""
    multi, single = summary["multiresolution"], summary["single_resolution"]
    optimal = summary["optimal_policy"] or {}
    row = {"experiment": name, "wall_s": wall, "peak_tree_rss_mib": peak_tree,
           "peak_process_rss_mib": peak_one, "load_average_1min_end": os.getloadavg()[0],
           "timings_s": summary["timings_s"], "composite_success": summary["composite_success"],
           "composite_ceiling": optimal.get("composite"),
           "final_goal_band": summary["final_goal_band"],
           "levels": [{k: lv[k] for k in LEVEL_KEYS}
                      | {"final_success": (lv["success_curve"] or [[None, None]])[-1][1]}
                      for lv in summary["levels"]],
           "states": multi["states"], "state_action_pairs": multi["state_action_pairs"],
           "single_resolution_states_eq10": single["states"],
           "single_resolution_state_action_pairs_eq11": single["state_action_pairs"],
           "single_resolution_trained": single["trained"],
           "state_action_pairs_fraction_of_single": multi[
               "state_action_pairs_fraction_of_single"],
           "config": {k: summary["config"][k] for k in ("airfoil", "discretization", "agent")}
           | {"num_envs": summary["config"]["num_envs"], "num_seeds": len(summary["seeds"])}}
    row["targets"], row["targets_met"] = targets_met(name, row, peak_tree)
    return row


def bench_ndim(num_seeds: int = 5, overrides=(), figures_dir: Path = common.ROOT / "docs" / "img"
               ) -> dict:
    """Every experiment of `TARGETS` (module docstring)."""
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name in TARGETS:
            run_dir = tmp / name
            cmd = [sys.executable, str(common.RUN_SCRIPT), f"experiment={name}",
                   "progress=false", f"num_seeds={num_seeds}", f"hydra.run.dir={run_dir}",
                   f"panel.cache_dir={tmp / (name + '_panel')}", "compile_cache_dir=null",
                   *overrides]
            wall, peak_tree, peak_one = common.measured_run(cmd)
            summary = json.loads((run_dir / "summary.json").read_text())
            rows[name] = row = ndim_row(name, summary, wall, peak_tree, peak_one)
            for fig in FIGURES:
                shutil.copyfile(run_dir / fig, Path(figures_dir) / f"{name}_{fig}")
            comp, ceil = row["composite_success"], row["composite_ceiling"] or {}
            print(f"{name}: {wall:.0f} s wall, peak {peak_tree / 1024:.2f} GiB (tree), "
                  f"composite {comp['mean']:.3f} [{comp['lower']:.3f}, {comp['upper']:.3f}] "
                  f"(Q* ceiling {ceil.get('mean', float('nan')):.3f}), states "
                  f"{[lv['states'] for lv in row['levels']]} = {row['states']:,} vs "
                  f"{row['single_resolution_states_eq10']:,} single resolution; targets "
                  f"{row['targets_met']}")
    return {"cold": "fresh panel cache per experiment, compile_cache_dir=null",
            "overrides": list(overrides), "num_seeds": num_seeds, "experiments": rows}


def main(args) -> dict:
    """`benchmark.py ndim [overrides] [--seeds N]`: writes benchmarks/ndim.json."""
    started = time.perf_counter()
    result = bench_ndim(num_seeds=args.seeds or 5, overrides=args.overrides)
    common.write_result("ndim", result, started)
    return result
