"""Optimality by a cost: the minimum-drag experiments, each run cold (`min_drag` of plants.json).

`experiment=min_drag` (camber, alpha at t 12 %) and `experiment=min_drag_3d` (thickness, camber,
alpha) on the viscous plant, 5 seeds each, each in a fresh process with an empty table cache
and compilation cache (cold: NeuralFoil's tables, the brute force and every compile included).
Per seed: the composite agent's Monte Carlo success, and the mean c_d at the shapes its greedy
flights end at against the brute-force minimum of c_d over the goal set (`experiment.optimum`);
with the optimal-policy (Q*) ceiling and where the minimum lies (a face of the box or inside).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.helpers import common

EXPERIMENTS = ("min_drag", "min_drag_3d")


def run_cold(name: str, overrides: list[str]) -> dict:
    """One experiment in a fresh process with empty caches: its summary's numbers, timed."""
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        t0 = time.perf_counter()
        subprocess.run([sys.executable, str(common.RUN_SCRIPT), f"experiment={name}",
                        "progress=false", f"hydra.run.dir={run_dir}",
                        f"panel.cache_dir={tmp}/tables", f"compile_cache_dir={tmp}/jax",
                        *overrides], check=True, cwd=common.ROOT, capture_output=True)
        wall = time.perf_counter() - t0
        doc = json.loads((run_dir / "summary.json").read_text())
    opt, comp = doc["optimum"], doc["composite_success"]
    ceiling = (doc.get("optimal_policy") or {}).get("composite")
    return {"axes": doc["config"]["airfoil"]["axes"], "wall_s_cold": wall,
            "states": doc["multiresolution"]["states"],
            "composite": {k: comp[k] for k in ("mean", "lower", "upper", "per_seed")},
            "ceiling": ceiling, "reference": opt["reference"], "output": opt["output"],
            "seeds": [dict(s, composite=float(c)) for s, c in
                      zip(opt["seeds"], comp["per_seed"], strict=True)],
            "worst_mean_excess": opt["worst_mean_excess"]}


def main(args) -> dict:
    """`benchmark.py min_drag`: writes `min_drag` of benchmarks/plants.json."""
    started = time.perf_counter()
    result = {name: run_cold(name, list(args.overrides)) for name in EXPERIMENTS}
    print(json.dumps(result, indent=2))
    common.update_result("plants", "min_drag", result, started)
    return result
