"""Panel solver: cold tables (8,421 / 100,651 vertices), older code, XFOIL, accuracy.

Every timing is a fresh Python process (`bench.helpers.panel_table`) that imports multires_q and
solves one table (`panel.lift_table`), so start-up, compilation and worker processes are all
inside it:
  - "cold": an empty persistent XLA compilation cache, which this run fills (what a first-ever
    `make run` pays: cli.py points JAX at `.cache/jax`);
  - "cold process, warm compile cache": a fresh process reading the cache the cold run filled
    (what `make run` gets after its first run).
"table" figures time the `lift_table` call alone (compile and worker start-up included);
"process" figures add the interpreter's start and `import multires_q`. The old code (--before)
runs without a compile cache.
Each table runs twice: as `make run` builds it (the default `panel.fit`: a verified Chebyshev
fit in (t, m) of ~113 direct solves, `multires_q.aero.fit`), and with every vertex solved
directly (`fit=False`: the solver's own rate, and the XFOIL ratio per airfoil actually solved);
the largest |fit - direct| over each whole table is measured in the same run.
The tables: the default run's level-3 box (t 10-18 %, m 1.3-1.7 %, step 0.02: 8,421 vertices)
and its finest grid (t 10-18, m 0-5, step 0.02: 100,651 vertices; not with --quick).
`--before PATH` times the same cold processes on another checkout (the code before a change)
and checks that its tables and the direct ones give the same bits. XFOIL (`bench.helpers.xfoil`) is
the same-run anchor on a sample of the level-3 box.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.helpers import common, xfoil

LEVEL3 = {"t": (10.0, 18.0), "m": (1.3, 1.7), "step": 0.02}  # the default run's level 3 box
XFOIL_AIRFOILS = 1000  # sample of the level-3 box solved by XFOIL
TARGETS = {"level3_cold_airfoils_per_s": 4000.0, "grid_airfoils_per_s": 5000.0,
           "xfoil_ratio": 18.0, "accuracy_max_abs": 0.002,
           "fit_max_abs": 1e-9}  # panel.fit_tol: the lattice fit's bound against direct solves


def box_points(t_range, m_range, step, p=0.4, alpha=0.0):
    """Vertices (t, m, p, alpha) of a t x m box at one spacing, t-major like the grid levels."""
    from multires_q.discretization.grid import GridLevel

    grid = GridLevel((t_range[0], m_range[0]), (t_range[1], m_range[1]), (step, step))
    tm = grid.vertices()
    k = len(tm)
    return np.column_stack([tm, np.full(k, p), np.full(k, alpha)])


def grid_points():
    """The paper's finest grid: t 10..18 %, m 0..5 % at step 0.02 (401 x 251 = 100,651)."""
    return box_points((10.0, 18.0), (0.0, 5.0), 0.02)


def level3_points():
    """The default run's level-3 box: 401 x 21 = 8,421 vertices."""
    return box_points(LEVEL3["t"], LEVEL3["m"], LEVEL3["step"])


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def cold_table(code_root: Path, pts_path: Path, out_path: Path, compile_cache: Path | None,
               fit: bool = True) -> dict:
    """One fresh process solving the table at pts_path with the code at code_root (with the
    lattice fit, or every vertex solved directly)."""
    env = common.child_env(code_root)
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    if compile_cache is not None:
        env["JAX_COMPILATION_CACHE_DIR"] = str(compile_cache)
        env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0.1"  # as cli.py sets it
    cmd = [sys.executable, "-m", "bench.helpers.panel_table", str(pts_path), str(out_path),
           "fit" if fit else "direct"]
    stdout, wall = common.run_checked(cmd, cwd=common.EXPERIMENTS, env=env)
    child = json.loads(stdout.strip().splitlines()[-1])
    k = len(np.load(pts_path))
    return {"vertices": k, "fit": child.get("fit"), "process_wall_s": wall,
            "import_s": child["import_s"],
            "table_s": child["table_s"], "airfoils_per_s_table": k / child["table_s"],
            "airfoils_per_s_process": k / wall,
            # All CPU seconds of the process and its workers (imports included): what the
            # table costs whatever else the machine runs; wall figures depend on that load.
            "cpu_s": child["cpu_s"], "airfoils_per_cpu_s": k / child["cpu_s"],
            "peak_rss_gib_self": child["peak_rss_gib_self"],
            "peak_rss_gib_largest_worker": child["peak_rss_gib_largest_worker"]}


def cold_set(code_root: Path, tables: dict, tmp: Path, tag: str, with_cache: bool,
             fit: bool = True) -> dict:
    """Cold rows for each table: no compile cache, then (optionally) a warm compile cache."""
    rows = {}
    for name, pts_path in tables.items():
        out = tmp / f"{tag}_{name}.npy"
        # Cold: an empty compile cache, which this first run fills (as a first `make run`).
        cache = tmp / f"{tag}_{name}_jax" if with_cache else None
        rows[name] = {"cold": cold_table(code_root, pts_path, out, cache, fit)}
        if with_cache:
            rows[name]["cold_process_warm_compile_cache"] = cold_table(
                code_root, pts_path, tmp / "again.npy", cache, fit)
        print(f"  {tag} {name}: " + ", ".join(
            f"{kind} {row['airfoils_per_s_table']:,.0f}/s ({row['table_s']:.2f} s table, "
            f"{row['process_wall_s']:.2f} s process, {row['cpu_s']:.1f} CPU s)"
            for kind, row in rows[name].items()) + f"; load average {_load()}", flush=True)
    return rows


def compare_before(before: str, tables: dict, tmp: Path) -> dict:
    """The older checkout's cold tables, and how far they are from this code's."""
    out = {"before_code": str(before)}
    git = subprocess.run(["git", "-C", str(before), "rev-parse", "--short", "HEAD"],
                         capture_output=True, text=True)
    out["before_commit"] = git.stdout.strip() if git.returncode == 0 else None
    out["before"] = cold_set(Path(before), tables, tmp, "before", with_cache=False)
    # Against this code's table of the same kind: fitted if the older code fits, else every
    # vertex solved.
    same_kind = {name: "after" if out["before"][name]["cold"]["fit"] else "direct"
                 for name in tables}
    diffs = {name: np.abs(np.load(tmp / f"{same_kind[name]}_{name}.npy")
                          - np.load(tmp / f"before_{name}.npy")) for name in tables}
    if any(kind == "after" for kind in same_kind.values()):  # also its direct tables
        out["before_direct"] = cold_set(Path(before), tables, tmp, "before_direct",
                                        with_cache=False, fit=False)
        out["direct_bit_identical_to_before"] = {
            name: bool(np.array_equal(np.load(tmp / f"direct_{name}.npy"),
                                      np.load(tmp / f"before_direct_{name}.npy")))
            for name in tables}
    out["before_compared_with"] = same_kind
    out["bit_identical_to_before"] = {name: bool(np.all(d == 0.0)) for name, d in diffs.items()}
    out["before_max_abs"] = {name: float(np.max(d)) for name, d in diffs.items()}
    print("  |this - before| (same kind of table): " + ", ".join(
        f"{name} {v:.1e}" for name, v in out["before_max_abs"].items()), flush=True)
    return out


def xfoil_anchor(level3: np.ndarray, tmp: Path) -> dict:
    """XFOIL on a fixed sample of the level-3 box, and its largest |c_l - ours| there."""
    from multires_q.aero import panel

    sample = level3[np.random.default_rng(0).choice(len(level3), XFOIL_AIRFOILS, replace=False)]
    print(f"XFOIL on {len(sample)} level-3 airfoils:", flush=True)
    xf = xfoil.bench_xfoil(sample, tmp)
    if "skipped" in xf:
        print(f"  skipped: {xf['skipped']}", flush=True)
        return xf
    ours = panel.lift_table(sample, fit=False)
    ok = np.isfinite(xf["cl"])
    xf["cl_max_abs_vs_ours"] = float(np.max(np.abs(xf.pop("cl")[ok] - ours[ok])))
    print(f"  {xf['airfoils_per_s']:,.0f}/s over {xf['processes']} processes, "
          f"|c_l - ours| <= {xf['cl_max_abs_vs_ours']:.4f}", flush=True)
    return xf


def accuracy() -> dict:
    """Max |c_l - converged reference| of the default method over the paper's box."""
    from multires_q.aero import panel, solver

    pts = solver.accuracy_points()
    cl = panel.lift_table(pts)
    ref = np.array([solver.reference_lift(*row) for row in pts])
    err = np.abs(cl - ref)
    worst = int(np.argmax(err))
    return {"points": len(pts), "reference_panels": list(solver.REFERENCE_PANELS),
            "max_abs": float(err.max()), "worst_point": pts[worst].tolist()}


def bench_panel(quick: bool = False, before: str | None = None) -> dict:
    """All panel figures; see the module docstring."""
    import jax

    from multires_q.aero import batches, solver

    # Accelerators: every table runs in process on the device (batches.plan_table); the JSON
    # says which backend these numbers are from.
    result = {"n_panels": list(solver.DEFAULT_PANELS), "order": solver.DEFAULT_ORDER,
              "backend": jax.default_backend(),
              "cpus_usable": batches.usable_cpus(), "load_average_start": _load(),
              "plan_level3": batches.plan_table("cpu", None, 8421, batches.usable_cpus())._asdict(),
              "plan_grid": batches.plan_table("cpu", None, 100651, batches.usable_cpus())._asdict()}
    with tempfile.TemporaryDirectory(prefix="bench_panel_") as tmpdir:
        tmp = Path(tmpdir)
        tables = {"level3": tmp / "level3.npy"}
        np.save(tables["level3"], level3_points())
        if not quick:
            tables["grid"] = tmp / "grid.npy"
            np.save(tables["grid"], grid_points())
        print("cold tables (fresh processes):", flush=True)
        result["after"] = cold_set(common.ROOT, tables, tmp, "after", with_cache=True)
        # The solver itself: every vertex solved directly (panel.fit=false), same processes.
        result["after_direct"] = cold_set(common.ROOT, tables, tmp, "direct", with_cache=True,
                                          fit=False)
        # The whole table, fit against direct solves of every vertex (the fit's real error).
        result["fit_vs_direct_max_abs"] = {
            name: float(np.max(np.abs(np.load(tmp / f"after_{name}.npy")
                                      - np.load(tmp / f"direct_{name}.npy"))))
            for name in tables}
        print("  |fit - direct| over whole tables: " + ", ".join(
            f"{name} {v:.1e}" for name, v in result["fit_vs_direct_max_abs"].items()), flush=True)
        if before:
            result.update(compare_before(before, tables, tmp))
        result["xfoil"] = xfoil_anchor(np.load(tables["level3"]), tmp)
    result["accuracy"] = accuracy()
    print(f"accuracy: max |c_l - reference| = {result['accuracy']['max_abs']:.2e}", flush=True)
    result["load_average_end"] = _load()
    result["targets"] = targets(result)
    return result


def targets(r: dict) -> dict:
    """Each target of `TARGETS` with the measured figure and whether it is met."""
    lv3 = r["after"]["level3"]
    out = {
        "level3_cold": {"target": TARGETS["level3_cold_airfoils_per_s"],
                        "measured": lv3["cold"]["airfoils_per_s_table"]},
        "level3_cold_process_warm_compile_cache": {
            "target": TARGETS["level3_cold_airfoils_per_s"],
            "measured": lv3["cold_process_warm_compile_cache"]["airfoils_per_s_table"]},
        "accuracy_max_abs": {"target": TARGETS["accuracy_max_abs"],
                             "measured": r["accuracy"]["max_abs"]},
    }
    if "grid" in r["after"]:
        grid = r["after"]["grid"]
        out["grid"] = {"target": TARGETS["grid_airfoils_per_s"],
                       "measured": grid["cold"]["airfoils_per_s_table"]}
        out["grid_warm_compile_cache"] = {
            "target": TARGETS["grid_airfoils_per_s"],
            "measured": grid["cold_process_warm_compile_cache"]["airfoils_per_s_table"]}
    if "airfoils_per_s" in r["xfoil"]:
        for kind in ("cold", "cold_process_warm_compile_cache"):
            out[f"xfoil_ratio_level3_{kind}"] = {
                "target": TARGETS["xfoil_ratio"],
                "measured": lv3[kind]["airfoils_per_s_table"] / r["xfoil"]["airfoils_per_s"]}
            # Per airfoil actually solved: the direct table's rate (no fit) against XFOIL's.
            out[f"xfoil_ratio_level3_direct_{kind}"] = {
                "target": TARGETS["xfoil_ratio"],
                "measured": (r["after_direct"]["level3"][kind]["airfoils_per_s_table"]
                             / r["xfoil"]["airfoils_per_s"])}
    for name, value in r.get("fit_vs_direct_max_abs", {}).items():
        out[f"fit_vs_direct_{name}_max_abs"] = {"target": TARGETS["fit_max_abs"],
                                                 "measured": value}
    for row in out.values():
        row["met"] = (row["measured"] <= row["target"] if row["target"] < 1
                      else row["measured"] >= row["target"])
    return out


def main(args) -> dict:
    """`benchmark.py panel [--quick] [--before PATH]`: writes benchmarks/panel.json."""
    started = time.perf_counter()
    result = bench_panel(quick=args.quick, before=args.before)
    print(json.dumps(result, indent=2))
    common.write_result("panel", result, started)
    return result
