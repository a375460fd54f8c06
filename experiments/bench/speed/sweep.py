"""The paper sweep (`+sweep=gf_M`: g_f x M = 12 jobs, 5 seeds each): wall time, peak memory.

The aggregated table, CSV and figure are copied to benchmarks/sweep/ (not for a subset).
"""

from __future__ import annotations

import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.helpers import common

TARGETS = {"wall_s": 600.0, "peak_rss_gib": 8.0}
RESULTS = ("results.md", "results.csv", "results.png")


def bench_sweep(num_seeds: int = 5, jobs: tuple[str, ...] = ()) -> dict:
    """The full sweep with `num_seeds` seeds per job, cold caches.

    `jobs`: command-line sweep overrides that run a subset instead (they win over the
    sweep's own params, e.g. `("discretization.g_f=0.2,0.25,0.5",)`); its table is then not
    copied into benchmarks/sweep/.
    """
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cmd = [sys.executable, str(common.RUN_SCRIPT), "+sweep=gf_M", "progress=false",
               f"num_seeds={num_seeds}", f"hydra.sweep.dir={tmp / 'sweep'}",
               f"panel.cache_dir={tmp / 'panel'}", f"compile_cache_dir={tmp / 'jax'}", *jobs]
        load = common.load_average()
        t0 = time.perf_counter()
        # Not checked: a failed sweep is a result too (its exit status and stderr are kept).
        proc = subprocess.run(cmd, cwd=common.ROOT, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        table = (tmp / "sweep" / "results.md").read_text() if proc.returncode == 0 else None
        if table and not jobs:  # keep the aggregated table, CSV and figure beside the JSON
            (common.OUT / "sweep").mkdir(parents=True, exist_ok=True)
            for name in RESULTS:
                shutil.copyfile(tmp / "sweep" / name, common.OUT / "sweep" / name)
    print(f"paper sweep: exit {proc.returncode}, {wall:.0f} s wall, peak RSS {peak:.0f} MiB")
    print(table if table else proc.stderr[-3000:])
    return {"returncode": proc.returncode, "wall_s": wall, "peak_rss_mib": peak,
            "num_seeds": num_seeds, "jobs": list(jobs), "results_md": table,
            "load_average_1min": [load, common.load_average()], "targets": dict(TARGETS)}


def main(args) -> dict:
    """`benchmark.py sweep [--seeds N]`: writes benchmarks/sweep.json."""
    started = time.perf_counter()
    result = bench_sweep(num_seeds=args.seeds or 5)
    common.write_result("sweep", result, started)
    return result
