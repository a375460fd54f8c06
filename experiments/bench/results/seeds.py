"""Episodes to 98 % over many seeds (--seeds 40): how far a few seeds' figure is from luck.

The target "within 2,500 episodes" is checked on the mean of a few seeds' 500-run success
rates. This runs the default config (baseline off) with seeds 0..num_seeds-1 in one vmapped batch,
then reports, per level, the mean curve over all seeds (with its 95 % t-interval) and
`episodes_to_98` of every consecutive group of `group` seeds: the spread a 5-seed run can
show by chance alone.
"""

from __future__ import annotations

import json
import re
import tempfile
import time
from pathlib import Path

from bench.helpers import common

WITHIN = 2500  # episodes to 98 %: the target a group of seeds is held to


def level_rows(summary: dict, per_level, num_seeds: int, group: int) -> list[dict]:
    """Per level: all seeds' episodes to 98 %, and each group of `group` seeds'."""
    from multires_q.reporting import run_summary

    levels = []
    for lv, (episodes, success) in zip(summary["levels"], per_level, strict=True):
        # The run's own rule (summary.episodes_to_target on the mean over seeds), per group.
        groups = [run_summary.episodes_to_target(
                      run_summary.success_curve(episodes, success[i:i + group]))
                  for i in range(0, num_seeds - group + 1, group)]
        reached = [g for g in groups if g is not None]
        levels.append({
            "level": lv["level"], "states": lv["states"],
            "episodes_to_98_all_seeds": lv["episodes_to_98"],
            "success_curve_all_seeds": lv["success_curve"],
            f"episodes_to_98_per_{group}_seeds": groups,
            f"groups_within_{WITHIN}": sum(1 for g in reached if g <= WITHIN),
            "groups": len(groups),
        })
        print(f"level {lv['level']}: all {num_seeds} seeds reach 98 % at "
              f"{lv['episodes_to_98']} episodes; groups of {group}: {groups}")
        near = [c for c in lv["success_curve"] if WITHIN - 500 <= c[0] <= WITHIN + 500]
        print("   mean [95 % CI] over all seeds: " + ", ".join(
            f"{int(e)}: {m:.4f} [{lo:.4f}, {hi:.4f}]" for e, m, lo, hi in near))
    return levels


def bench_seeds(num_seeds: int = 40, group: int = 5, overrides=()) -> dict:
    """The default levels with `num_seeds` seeds (module docstring)."""
    import numpy as np

    if num_seeds < 2 * group:
        raise SystemExit(f"benchmark seeds: --seeds must be >= {2 * group}, got {num_seeds}")
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "seeds"
        wall = common.run_script(f"num_seeds={num_seeds}", "baseline.enabled=false",
                                 f"hydra.run.dir={run_dir}", *overrides)
        summary = json.loads((run_dir / "summary.json").read_text())
        with np.load(run_dir / "q_tables.npz") as z:
            per_level = [(z[f"level{lv['level']}_episodes"], z[f"level{lv['level']}_success"])
                         for lv in summary["levels"]]
    return {"num_seeds": num_seeds, "group": group, "overrides": list(overrides), "wall_s": wall,
            "composite_success": summary["composite_success"],
            "levels": level_rows(summary, per_level, num_seeds, group)}


def result_name(overrides) -> str:
    """benchmarks/<name>.json: `seeds`, or `seeds_<overrides>` made file-name safe."""
    if not overrides:
        return "seeds"
    return "seeds_" + "_".join(re.sub(r"[^A-Za-z0-9.=-]", "", o).replace("=", "-")
                               for o in overrides)


def main(args) -> dict:
    """`benchmark.py seeds [overrides] [--seeds N]`: writes benchmarks/seeds[_<overrides>].json."""
    started = time.perf_counter()
    result = bench_seeds(num_seeds=args.seeds or 40, overrides=args.overrides)
    common.write_result(result_name(args.overrides), result, started)
    return result
