"""XFOIL as the panel benchmark's same-run anchor: inviscid c_l, one process per usable core.

Debian's `xfoil` with an FPE-trap shim (built with the C compiler); skipped, with the reason,
where either is missing.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np

PANELS = 160  # points per airfoil file, as XFOIL's PANE lays out its own


def setup(tmp: Path) -> tuple[str | None, str | None]:
    """(xfoil path, FPE shim path) or (None, why not)."""
    xfoil = shutil.which("xfoil")
    if xfoil is None:
        return None, "xfoil not found on PATH (Debian: apt-get install xfoil)"
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        return None, "no C compiler for the FPE-trap shim (gcc)"
    src = tmp / "nofpe.c"
    # gfortran's trap setup makes Debian's xfoil die with SIGFPE at start (../shared/notes).
    src.write_text("void _gfortran_set_fpe(int x) { (void)x; }\n")
    shim = tmp / "nofpe.so"
    proc = subprocess.run([cc, "-shared", "-fPIC", "-o", str(shim), str(src)],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        return None, f"building the FPE shim failed: {proc.stderr[-300:]}"
    return xfoil, str(shim)


def script(files, alphas, polars) -> str:
    """XFOIL commands: graphics off, then per airfoil LOAD, PANE, OPER, a polar file, ALFA.

    PDEL 0 drops the stored polar again: XFOIL keeps at most 12 per session.
    """
    lines = ["PLOP", "G F", ""]
    for f, a, pol in zip(files, alphas, polars, strict=True):
        lines += [f"LOAD {f}", "PANE", "OPER", "PACC", str(pol), "", f"ALFA {a:.6f}", "PACC",
                  "PDEL 0", ""]
    return "\n".join(lines + ["QUIT", ""])


def read_polar(path: Path) -> float:
    """c_l of the single row of an XFOIL polar file (NaN if XFOIL did not converge)."""
    try:
        rows = [ln.split() for ln in path.read_text().splitlines()]
    except OSError:
        return float("nan")
    data = [r for r in rows if len(r) >= 3 and r[0].replace(".", "", 1).lstrip("-").isdigit()]
    return float(data[-1][1]) if data else float("nan")


def bench_xfoil(pts: np.ndarray, tmp: Path) -> dict:
    """XFOIL inviscid on `pts` (t, m, p, alpha), one process per usable core, start-up included."""
    from multires_q.aero import batches
    from multires_q.aero.airfoil import naca4_nodes

    xfoil, shim = setup(tmp)
    if xfoil is None:
        return {"skipped": shim}
    work = tmp / "xfoil"
    work.mkdir()
    files, polars = [], []
    for i, (t, m, p, _) in enumerate(pts):
        nodes = np.asarray(naca4_nodes(t, m, p, PANELS))[::-1]  # XFOIL: counterclockwise from TE
        f = work / f"a{i}.dat"
        f.write_text(f"A{i}\n" + "".join(f"{x:.10f} {y:.10f}\n" for x, y in nodes))
        files.append(f.name)
        polars.append(f"p{i}.txt")
    cores = batches.usable_cpus()
    slabs = np.array_split(np.arange(len(pts)), cores)
    env = dict(os.environ, LD_PRELOAD=shim)
    t0 = time.perf_counter()
    procs = [subprocess.Popen([xfoil], stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, cwd=work, env=env, text=True)
             for _ in slabs]
    for proc, rows in zip(procs, slabs, strict=True):
        proc.stdin.write(script([files[i] for i in rows], pts[rows, 3], [polars[i] for i in rows]))
        proc.stdin.close()
    for proc in procs:
        proc.wait()
    wall = time.perf_counter() - t0
    cl = np.array([read_polar(work / pol) for pol in polars])
    return {"airfoils": len(pts), "processes": cores, "panels": PANELS, "wall_s": wall,
            "airfoils_per_s": len(pts) / wall, "converged": int(np.isfinite(cl).sum()),
            "cl": cl}
