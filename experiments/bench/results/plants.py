"""Viscous plant: NeuralFoil against XFOIL's viscous mode on the paper's boxes (plants.json).

XFOIL (Debian's `xfoil`, with the FPE-trap shim of `bench.helpers.xfoil`) solves every point of two
lattices at the plant's Reynolds number: the paper's 2-D case (t 10-18 %, m 0-5 %, p 0.4,
alpha 0) and a (camber, alpha) box at t 12 % (alpha -2..4 deg). Each section is loaded from
the very coordinates the plant fits (`plants.kulfan.naca_coordinates`) and repanelled by PANE;
its alphas are swept up from 0, then (after INIT) down from 0. Jobs of a few sections run in
one XFOIL process each, one process per usable core at a time, each under a timeout, so a hung
XFOIL loses only its job. Points XFOIL does not converge (no polar row) are counted and left
out of the differences. Throughput: every point over the wall time of all XFOIL processes,
start-up included; NeuralFoil's warm call over the same points (its first call, with the
imports, beside it). Written under `viscous_vs_xfoil` of benchmarks/plants.json (other keys
of that file are kept).
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from bench.helpers import common, xfoil

REYNOLDS, MACH, MODEL_SIZE = 1e6, 0.0, "large"
ITER = 200  # XFOIL's viscous Newton iterations per point
SECTIONS_PER_JOB = 8
JOB_TIMEOUT_S = 60.0
BOXES = {  # name -> (t values %, m values %, p, alpha values deg)
    "thickness_camber": (np.arange(10.0, 18.01, 0.5), np.arange(0.0, 5.01, 0.25), 0.4, [0.0]),
    "camber_alpha": ([12.0], np.arange(0.0, 5.01, 0.25), 0.4, np.arange(-2.0, 4.01, 0.5)),
}
# NeuralFoil 0.3.3's README (the package's METADATA, section "Accuracy"): mean absolute error
# on its test set with respect to XFoil, per model size; ln(C_D) reads as C_D's relative error.
STATED_MAE = {"xxsmall": (0.040, 0.078, 0.007), "xsmall": (0.030, 0.057, 0.005),
              "small": (0.027, 0.050, 0.005), "medium": (0.020, 0.039, 0.003),
              "large": (0.016, 0.030, 0.003), "xlarge": (0.013, 0.024, 0.002),
              "xxlarge": (0.012, 0.022, 0.002), "xxxlarge": (0.012, 0.020, 0.002)}
STATED_SOURCE = ("neuralfoil 0.3.3 README (package METADATA), section Accuracy: 'Mean Absolute "
                 "Error (MAE) of Given Metric, on the Test Dataset, with respect to XFoil'; "
                 "'NeuralFoil is typically accurate to within a few percent of XFoil's "
                 "predictions'")


def box_points(t, m, p, alphas) -> np.ndarray:
    """(t, m, p, alpha) [K, 4], section-major."""
    tt, mm, aa = np.meshgrid(t, m, alphas, indexing="ij")
    return np.column_stack([tt.ravel(), mm.ravel(), np.full(tt.size, p), aa.ravel()])


def _sweep(alphas) -> list[str]:
    """ALFA commands up from 0, then INIT and down from 0 (XFOIL restarts from the last point)."""
    up = sorted(a for a in alphas if a >= 0)
    down = sorted((a for a in alphas if a < 0), reverse=True)
    return [f"ALFA {a:.4f}" for a in up] + (["INIT"] + [f"ALFA {a:.4f}" for a in down]
                                            if down else [])


def job_script(sections) -> str:
    """XFOIL commands for [(dat file, polar file, alphas)]: viscous at REYNOLDS, MACH.

    VISC toggles viscous mode, so only the first section says it; the others set RE. INIT
    toggles too: a new section's boundary layers start fresh without it.
    """
    lines = ["PLOP", "G F", ""]
    for k, (dat, polar, alphas) in enumerate(sections):
        re_cmd = f"VISC {REYNOLDS:.6g}" if k == 0 else f"RE {REYNOLDS:.6g}"
        lines += [f"LOAD {dat}", "PANE", "OPER", re_cmd, f"MACH {MACH:g}", f"ITER {ITER}",
                  "PACC", polar, "", *_sweep(alphas), "PACC", "PDEL 0", ""]
    return "\n".join(lines + ["QUIT", ""])


def read_polar(path: Path) -> dict[float, tuple[float, float, float]]:
    """alpha -> (c_l, c_d, c_m) of the converged rows of an XFOIL polar file."""
    if not path.exists():
        return {}
    rows = {}
    for line in path.read_text().splitlines():
        parts = line.split()
        try:
            vals = [float(v) for v in parts[:5]]
        except ValueError:
            continue
        if len(vals) == 5:
            rows[round(vals[0], 3)] = (vals[1], vals[2], vals[4])
    return rows


def _run_job(xfoil_bin: str, env: dict, work: Path, script: str) -> bool:
    """One XFOIL process; False when it ran past JOB_TIMEOUT_S (its finished rows stay)."""
    try:
        subprocess.run([xfoil_bin], input=script, text=True, cwd=work, env=env,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       timeout=JOB_TIMEOUT_S)
        return True
    except subprocess.TimeoutExpired:
        return False


def run_xfoil(pts: np.ndarray, tmp: Path) -> dict:
    """XFOIL viscous at every point: c_l, c_d, c_m [K, 3] (NaN: not converged) and timings."""
    from multires_q.aero import batches
    from multires_q.plants import kulfan

    xfoil_bin, shim = xfoil.setup(tmp)
    if xfoil_bin is None:
        return {"skipped": shim}
    work = tmp / "viscous"
    work.mkdir()
    shapes, which = np.unique(pts[:, :3], axis=0, return_inverse=True)
    which = which.reshape(-1)
    coords = kulfan.naca_coordinates(shapes[:, 0] / 100, shapes[:, 1] / 100, shapes[:, 2])
    sections = []
    for s, xy in enumerate(coords):
        (work / f"s{s}.dat").write_text(f"S{s}\n" + "".join(f"{x:.10f} {y:.10f}\n"
                                                           for x, y in xy))
        sections.append((f"s{s}.dat", f"s{s}.pol", sorted(set(pts[which == s, 3]))))
    jobs = [sections[i:i + SECTIONS_PER_JOB] for i in range(0, len(sections), SECTIONS_PER_JOB)]
    env = dict(os.environ, LD_PRELOAD=shim)
    cores = batches.usable_cpus()
    t0 = time.perf_counter()
    with ThreadPoolExecutor(cores) as pool:
        finished = list(pool.map(lambda job: _run_job(xfoil_bin, env, work,
                                                      job_script(job)), jobs))
    wall = time.perf_counter() - t0
    values = np.full((len(pts), 3), np.nan)
    for s, (_, polar, _) in enumerate(sections):
        rows = read_polar(work / polar)
        for i in np.flatnonzero(which == s):
            values[i] = rows.get(round(float(pts[i, 3]), 3), (np.nan,) * 3)
    return {"values": values, "wall_s": wall, "processes": len(jobs), "parallel": cores,
            "timed_out_jobs": len(finished) - sum(finished), "points_per_s": len(pts) / wall}


def _stats(diff: np.ndarray) -> dict:
    a = np.abs(diff)
    return {"max_abs": float(a.max()), "median_abs": float(np.median(a)),
            "mean_abs": float(a.mean())}


def compare(nf: np.ndarray, xf: np.ndarray) -> dict:
    """Differences NeuralFoil - XFOIL over the points XFOIL converged."""
    ok = np.isfinite(xf).all(axis=1)
    n, x = nf[ok], xf[ok]
    rel = np.abs(n[:, 1] - x[:, 1]) / x[:, 1]
    worst = int(np.argmax(np.abs(n[:, 0] - x[:, 0])))
    return {"points": int(len(nf)), "converged": int(ok.sum()),
            "not_converged": int((~ok).sum()), "c_l": _stats(n[:, 0] - x[:, 0]),
            "c_d": _stats(n[:, 1] - x[:, 1]),
            "c_d_relative": {"max": float(rel.max()), "median": float(np.median(rel))},
            "ln_c_d": _stats(np.log(n[:, 1]) - np.log(x[:, 1])),
            "c_m": _stats(n[:, 2] - x[:, 2]), "c_l_worst_index_among_converged": worst,
            "confidence": {"min": float(nf[:, 3].min()), "median": float(np.median(nf[:, 3]))}}


def run_neuralfoil(pts: np.ndarray) -> tuple[np.ndarray, dict]:
    """The plant at every point: values [K, 4], the first call's and the best warm call's time."""
    t0 = time.perf_counter()
    from multires_q.plants.neuralfoil import NeuralFoilPlant

    plant = NeuralFoilPlant(reynolds=REYNOLDS, mach=MACH, model_size=MODEL_SIZE)
    values = plant.evaluate(pts)
    first = time.perf_counter() - t0
    warm = []
    for _ in range(3):
        t0 = time.perf_counter()
        plant.evaluate(pts)
        warm.append(time.perf_counter() - t0)
    return values, {"first_call_s": first, "warm_s": min(warm),
                    "points_per_s": len(pts) / min(warm), "identity": plant.identity()}


def _rows(pts, nf, xf) -> list[list]:
    """Every point: t, m, p, alpha, NeuralFoil c_l, c_d, c_m, confidence, XFOIL c_l, c_d, c_m."""
    return [[*map(float, p), *map(float, n), *(None if np.isnan(v) else float(v) for v in x)]
            for p, n, x in zip(pts, nf, xf, strict=True)]


def bench_plants() -> dict:
    """Both tools on every box (module docstring)."""
    boxes = {name: box_points(*spec) for name, spec in BOXES.items()}
    pts = np.concatenate(list(boxes.values()))
    nf, nf_time = run_neuralfoil(pts)
    with tempfile.TemporaryDirectory() as tmp:
        xf = run_xfoil(pts, Path(tmp))
    result = {"reynolds": REYNOLDS, "mach": MACH, "model_size": MODEL_SIZE, "xfoil_iter": ITER,
              "xfoil_panels": "PANE default (160 nodes)",
              "boxes": {n: {"t": list(map(float, s[0])), "m": list(map(float, s[1])),
                            "p": s[2], "alpha": list(map(float, s[3]))}
                        for n, s in BOXES.items()},
              "neuralfoil": nf_time,
              "stated_mae_vs_xfoil": dict(zip(("c_l", "ln_c_d", "c_m"), STATED_MAE[MODEL_SIZE],
                                              strict=True)) | {"source": STATED_SOURCE}}
    if "skipped" in xf:
        return result | {"xfoil": xf}
    values = xf.pop("values")
    result["xfoil"] = xf
    result["speed_ratio"] = nf_time["points_per_s"] / xf["points_per_s"]
    start, per_box = 0, {}
    for name, bpts in boxes.items():
        stop = start + len(bpts)
        per_box[name] = compare(nf[start:stop], values[start:stop])
        per_box[name]["rows"] = _rows(bpts, nf[start:stop], values[start:stop])
        start = stop
    result["all"] = compare(nf, values)
    result["boxes_compared"] = per_box
    return result


def main(args) -> dict:
    """`benchmark.py plants`: writes `viscous_vs_xfoil` of benchmarks/plants.json."""
    started = time.perf_counter()
    result = bench_plants()
    summary = {k: v for k, v in result.items() if k != "boxes_compared"}
    print(json.dumps(summary, indent=2))
    common.update_result("plants", "viscous_vs_xfoil", result, started)
    return result
