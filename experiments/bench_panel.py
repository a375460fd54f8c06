"""Panel-solver benchmark: airfoils/s at the default setting, full 100,651-vertex grid, peak memory.

Usage: .venv/bin/python experiments/bench_panel.py [--quick]
"""

import argparse
import json
import resource
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from multires_q import panel  # noqa: E402


def grid_points(t_step=0.02, m_step=0.02, p=0.4, alpha=0.0):
    """Vertices of the paper's finest grid: t 10..18 %, m 0..5 % (401 x 251 at step 0.02)."""
    t = 10.0 + t_step * np.arange(round(8.0 / t_step) + 1)
    m = m_step * np.arange(round(5.0 / m_step) + 1)
    tt, mm = np.meshgrid(t, m, indexing="ij")
    k = tt.size
    return np.stack([tt.ravel(), mm.ravel(), np.full(k, p), np.full(k, alpha)], axis=-1)


def _peak_mb():
    """Peak resident memory of this process and of its largest finished child, in MiB."""
    self_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    child_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return self_mb, child_mb


def run(n=4096, quick=False, repeats=3):
    """Time n grid vertices (in-process, 2 workers) and the full grid; return the numbers."""
    points = grid_points()
    rng = np.random.default_rng(0)
    batch = points[rng.choice(len(points), size=min(n, len(points)), replace=False)]
    panel.lift_table(batch[: panel.DEFAULT_CHUNK], workers=1)  # compile outside the timing
    one = []
    for _ in range(1 if quick else repeats):
        t0 = time.perf_counter()
        panel.lift_table(batch, workers=1)
        one.append(time.perf_counter() - t0)
    result = {
        "n_panels": list(panel.DEFAULT_PANELS),
        "order": panel.DEFAULT_ORDER,
        "batch": len(batch),
        "airfoils_per_s_one_process": len(batch) / min(one),
    }
    if not quick:
        two = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            panel.lift_table(batch, workers=2)
            two.append(time.perf_counter() - t0)
        result["airfoils_per_s_two_workers"] = len(batch) / min(two)  # incl. worker start-up
        t0 = time.perf_counter()
        cl = panel.lift_table(points)
        full = time.perf_counter() - t0
        result.update(
            grid_vertices=len(points),
            grid_seconds=full,
            grid_airfoils_per_s=len(points) / full,
            grid_cl_min=float(cl.min()),
            grid_cl_max=float(cl.max()),
        )
    self_mb, child_mb = _peak_mb()
    result.update(
        peak_rss_mb_self=self_mb,
        peak_rss_mb_child=child_mb,
        peak_rss_mb_total_bound=self_mb + 2 * child_mb,
    )
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="one in-process batch only")
    parser.add_argument("-n", type=int, default=4096, help="batch size for airfoils/s")
    args = parser.parse_args()
    print(json.dumps(run(n=args.n, quick=args.quick), indent=2))
