"""The operational stage: the time its 1,000 flights add to a warm run; goal sequence cold.

The same warm default run with operational.enabled=false and true, and the three-goal
sequence experiment end to end cold (fresh panel and XLA caches).
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from bench.helpers import common

TARGETS = {"added_s": 10.0, "sequence_s": 180.0}


def stage_fields(off: dict, on: dict, stage: dict) -> dict:
    """The warm run's figures with and without the stage, and the stage's own."""
    return {"operational_off_wall_s": off["wall_s"], "operational_on_wall_s": on["wall_s"],
            "added_wall_s": on["wall_s"] - off["wall_s"], "stage_seconds": stage["seconds"],
            "flights": stage["seeds"] * stage["runs_per_seed"], "target_s": TARGETS["added_s"],
            "success_pooled": stage["success_pooled"],
            "settling_time_median_s": stage["settling_time_s"]["median"],
            "cl_table_vs_panel_max_abs": stage["cl_table_vs_panel"]["max_abs"]}


def sequence_fields(seq: dict, wall: float, cpu: float) -> dict:
    """The goal sequence's end-to-end figures and each segment's."""
    segments = seq["sequence"]["segments"]
    return {"wall_s": wall, "cpu_s": cpu, "target_s": TARGETS["sequence_s"],
            "load_average_1min": common.load_average(),
            "timings_s": seq["timings_s"], "goals": seq["goals"],
            "success_pooled": seq["sequence"]["success_pooled"],
            "segment_settled": [g["success_pooled"] for g in segments],
            "segment_settling_median_s": [g["settling_time_s"]["median"] for g in segments]}


def bench_operational(overrides=()) -> dict:
    """Both targets of the module docstring (`overrides`: to every run, to exercise it small)."""
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        panel, jax_cache = tmp / "panel", tmp / "jax"
        common.default_run(tmp / "warmup", panel, jax_cache, *overrides)  # fills both caches
        off = common.default_run(tmp / "off", panel, jax_cache, *overrides,
                                 "operational.enabled=false")
        on = common.default_run(tmp / "on", panel, jax_cache, *overrides)
        stage = json.loads((tmp / "on" / "summary.json").read_text())["operational"]
        cpu0 = common.children_cpu_s()
        seq_wall = common.run_script("experiment=paper_sequence", f"hydra.run.dir={tmp / 'seq'}",
                                     f"panel.cache_dir={tmp / 'seq_panel'}",
                                     f"compile_cache_dir={tmp / 'seq_jax'}", *overrides)
        seq_cpu = common.children_cpu_s() - cpu0
        seq = json.loads((tmp / "seq" / "summary.json").read_text())
    out = {"warm_default_run": stage_fields(off, on, stage),
           "goal_sequence_cold": sequence_fields(seq, seq_wall, seq_cpu)}
    added = out["warm_default_run"]["added_wall_s"]
    print(f"operational stage in a warm default run: {stage['seconds']:.1f} s inside the run; "
          f"wall {off['wall_s']:.1f} s off -> {on['wall_s']:.1f} s on ({added:+.1f} s; target "
          f"< {TARGETS['added_s']:.0f} s)")
    print(f"goal sequence {seq['goals']} cold, end to end: {seq_wall:.1f} s wall, {seq_cpu:.0f} "
          f"CPU s (target < {TARGETS['sequence_s']:.0f} s; load average "
          f"{common.load_average():.1f}); whole-sequence success "
          f"{seq['sequence']['success_pooled']:.3f}")
    return out


def main(args) -> dict:
    """`benchmark.py operational`: writes benchmarks/operational.json."""
    started = time.perf_counter()
    result = bench_operational()
    common.write_result("operational", result, started)
    return result
