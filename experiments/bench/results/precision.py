"""Precision on the converged physics: `experiment=paper_precision` run cold (`precision.json`).

The final band is +-1e-4 on c_l (five levels, delta^5 = 8e-5) and every table is the
Richardson step of 200 and 400 panels. The run is made in a fresh process with empty table and
compilation caches; then the final level's c_l is checked against the converged inviscid
reference (`aero.solver.reference_lift`, 640 / 1,280 panels) at `CHECKS` of its states spread
over the patch. Reported: composite success per seed with the Q* ceiling, states and
state-action pairs of the whole hierarchy, the cold wall time, and the table's worst error.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.helpers import common

CHECKS = 12  # final-level states solved at the reference panel counts (about 1 s each)


def main(args) -> dict:
    """`benchmark.py precision`: writes benchmarks/precision.json."""
    from multires_q.aero import solver
    from multires_q.core.precision import float64
    from multires_q.plants.naca import AXIS_NAMES
    from multires_q.settings.schema import AirfoilConfig

    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        t0 = time.perf_counter()
        subprocess.run([sys.executable, str(common.RUN_SCRIPT), "experiment=paper_precision",
                        "progress=false", f"hydra.run.dir={run_dir}",
                        f"panel.cache_dir={tmp}/tables", f"compile_cache_dir={tmp}/jax",
                        *args.overrides], check=True, cwd=common.ROOT, capture_output=True)
        wall = time.perf_counter() - t0
        doc = json.loads((run_dir / "summary.json").read_text())
        with np.load(run_dir / "q_tables.npz") as q:
            last = len(doc["levels"])
            keys = q[f"level{last}_keys"]
    cfg = doc["config"]
    final = doc["levels"][-1]
    coords = np.asarray(final["lower"]) + keys * np.asarray(final["spacing"])
    pick = np.linspace(0, len(coords) - 1, CHECKS).round().astype(int)
    a = cfg["airfoil"]
    fixed = AirfoilConfig(**a).fixed_values()
    full = np.array([[c[a["axes"].index(n)] if n in a["axes"] else fixed[n] for n in AXIS_NAMES]
                     for c in coords[pick]])
    from multires_q.aero import panel

    with float64():
        ref = np.array([solver.reference_lift(*p) for p in full])
        table = panel.lift_table(full, n_panels=tuple(cfg["panel"]["n_panels"]), fit=False)
    comp = doc["composite_success"]
    result = {
        "final_band": doc["final_goal_band"], "n_panels": cfg["panel"]["n_panels"],
        "states": doc["multiresolution"]["states"],
        "state_action_pairs": doc["multiresolution"]["state_action_pairs"],
        "composite": {k: comp[k] for k in ("mean", "lower", "upper", "per_seed")},
        "ceiling": (doc.get("optimal_policy") or {}).get("composite"),
        "wall_s_cold": wall, "timings_s": doc["timings_s"],
        "table_vs_reference": {"points": CHECKS, "max_abs": float(np.abs(table - ref).max()),
                               "reference_panels": list(solver.REFERENCE_PANELS)},
    }
    print(json.dumps(result, indent=2))
    common.write_result("precision", result, started)
    return result
