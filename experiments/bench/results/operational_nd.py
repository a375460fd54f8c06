"""The operational stage in 3-D and 4-D: four_dof's flights, and the two goal sequences.

`experiment=four_dof` flown as learned (tabu 0, multilinear c_l) and with the N-D settings
(tabu 8, cubic c_l); `experiment=four_dof_sequence` with those settings and, beside it, as
learned with the 2-D dwell of 15 s per goal; `experiment=three_dof_sequence`. One panel
cache for all runs (the first fills it).
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from bench.helpers import common

TARGETS = {"four_dof_sequence_success": 0.97}
AS_LEARNED = ("operational.tabu=0", "operational.cl_interpolation=linear")
RUNS = {
    "four_dof": ("experiment=four_dof", "baseline.enabled=false", *AS_LEARNED),
    "four_dof_nd_settings": ("experiment=four_dof", "baseline.enabled=false",
                             "operational.tabu=8", "operational.cl_interpolation=cubic"),
    "four_dof_sequence_as_learned": ("experiment=four_dof_sequence", *AS_LEARNED,
                                     "operational.dwell_s=[15.0,15.0,15.0]"),
    "four_dof_sequence": ("experiment=four_dof_sequence",),
    "three_dof_sequence": ("experiment=three_dof_sequence",),
}


def _flights(s: dict) -> dict:
    """One batch of flights' headline figures (`operational.summary.summarize_flights`)."""
    t, cl = s["settling_time_s"], s.get("cl_table_vs_panel")
    return {"settled": s["success_pooled"], "settled_per_seed": s["success"]["per_seed"],
            "agent_success": s["agent_success"]["mean"],
            "settling_median_s": t["median"], "settling_p90_s": t["p90"],
            "settling_max_s": t["max"], "decisions_mean": s["decisions"]["mean"],
            "cl_table_vs_panel_max_abs": None if cl is None else cl["max_abs"]}


def run_fields(summary: dict, wall: float) -> dict:
    """A run's figures: its flights, or its sequence and each segment."""
    op = summary["config"]["operational"]
    out = {"wall_s": wall, "tabu": op["tabu"], "cl_interpolation": op["cl_interpolation"]}
    if "sequence" not in summary:
        return {**out, **_flights(summary["operational"]),
                "stage_s": summary["operational"]["seconds"]}
    seq = summary["sequence"]
    return {**out, "goals": summary["goals"], "dwell_s": summary["dwell_s"],
            "success": seq["success_pooled"], "success_per_seed": seq["success"]["per_seed"],
            "agent_success": seq["agent_success"]["mean"],
            "agent_success_per_seed": seq["agent_success"]["per_seed"],
            "flights_s": summary["timings_s"]["flights"],
            "segments": [_flights(g) for g in seq["segments"]]}


def bench_operational_nd(overrides=()) -> dict:
    """Every run of the module docstring (`overrides`: to every run, to exercise it small)."""
    out = {"targets": TARGETS}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name, args in RUNS.items():
            wall = common.run_script(*args, f"hydra.run.dir={tmp / name}",
                                     f"panel.cache_dir={tmp / 'panel'}", *overrides)
            out[name] = run_fields(json.loads((tmp / name / "summary.json").read_text()), wall)
            r = out[name]
            print(f"{name}: {'sequence' if 'segments' in r else 'settled'} "
                  f"{r.get('success', r.get('settled')):.3f}, agent {r['agent_success']:.3f} "
                  f"({wall:.0f} s)")
    return out


def main(args) -> dict:
    """`benchmark.py operational_nd`: writes benchmarks/operational_nd.json."""
    started = time.perf_counter()
    result = bench_operational_nd(tuple(getattr(args, "overrides", ()) or ()))
    common.write_result("operational_nd", result, started)
    return result
