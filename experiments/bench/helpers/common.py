"""What the benchmarks share: paths, the machine, JSON output, timed and measured child runs."""

from __future__ import annotations

import importlib.util
import json
import os
import platform
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
EXPERIMENTS = ROOT / "experiments"
OUT = ROOT / "benchmarks"
RUN_SCRIPT = EXPERIMENTS / "run.py"


def machine() -> dict:
    """Where the numbers were measured (written beside every result)."""
    return {"host": platform.node(), "cpus": os.cpu_count(), "platform": platform.platform(),
            "python": platform.python_version()}


def load_average() -> float:
    """The 1-minute load average: the machine is shared, so every timing records it."""
    return os.getloadavg()[0]


def write_result(name: str, result: dict, started: float, out: Path = OUT) -> Path:
    """Write `result` with the machine and the benchmark's own seconds to `out/<name>.json`."""
    from multires_q.core.io import write_json

    result["machine"] = machine()
    result["benchmark_s"] = time.perf_counter() - started
    path = Path(out) / f"{name}.json"
    write_json(path, result)
    return path


def update_result(name: str, key: str, result: dict, started: float, out: Path = OUT) -> Path:
    """Write `result` (with the machine and seconds) under `key` of `out/<name>.json`, keeping
    the file's other keys: one file that several benchmarks fill."""
    from multires_q.core.io import write_json

    path = Path(out) / f"{name}.json"
    data = json.loads(path.read_text()) if path.exists() else {}
    data[key] = {**result, "machine": machine(), "benchmark_s": time.perf_counter() - started}
    write_json(path, data)
    return path


def check_checkout() -> None:
    """Exit unless `import multires_q` finds this checkout's package.

    Nothing here edits sys.path, so an installed copy of another checkout would otherwise be
    measured in process while the child runs (`experiments/run.py`) measure this one.
    """
    spec = importlib.util.find_spec("multires_q")
    found = Path(spec.origin).resolve().parent if spec and spec.origin else None
    if found != ROOT / "multires_q":
        raise SystemExit(f"benchmark: multires_q resolves to {found}, not {ROOT / 'multires_q'}: "
                         f"install this checkout (pip install -e {ROOT}) or set PYTHONPATH={ROOT}")


def child_env(code_root: Path = ROOT, extra: dict | None = None) -> dict:
    """The environment of a child that imports multires_q from `code_root` (as `aero.pool`
    starts its workers), with `extra` variables set."""
    path = [str(code_root), *[p for p in [os.environ.get("PYTHONPATH")] if p]]
    return {**os.environ, "PYTHONPATH": os.pathsep.join(path), **(extra or {})}


def children_cpu_s() -> float:
    """User + system CPU seconds of finished child processes so far."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def typed_config(overrides=()):
    """The validated typed config of configs/config.yaml with Hydra `overrides`."""
    from hydra import compose, initialize_config_dir

    from multires_q.settings import schema, validation

    schema.register_configs()
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        return validation.from_dictconfig(compose(config_name="config", overrides=list(overrides)))


def run_checked(cmd: list[str], cwd: Path = ROOT, env: dict | None = None) -> tuple[str, float]:
    """Run `cmd`; (its stdout, wall seconds). A failure raises with the end of its stderr."""
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if proc.returncode:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return proc.stdout, wall


def run_script(*overrides: str, env: dict | None = None) -> float:
    """`experiments/run.py` with Hydra `overrides` (progress off); its wall seconds."""
    cmd = [sys.executable, str(RUN_SCRIPT), "progress=false", *overrides]
    return run_checked(cmd, env=None if env is None else {**os.environ, **env})[1]


def default_run(run_dir: Path, cache: Path, jax_cache: Path, *overrides: str,
                env: dict | None = None) -> dict:
    """The default run in a child process: wall, CPU, peak RSS, and its summary's figures."""
    load = load_average()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall = run_script(f"hydra.run.dir={run_dir}", f"panel.cache_dir={cache}",
                      f"compile_cache_dir={jax_cache}", *overrides, env=env)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    summary = json.loads((Path(run_dir) / "summary.json").read_text())
    single = summary["single_resolution"]
    return {"wall_s": wall, "peak_rss_mib": max(after.ru_maxrss, before.ru_maxrss) / 1024,
            "cpu_s": (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime),
            "load_average_1min": [load, load_average()],  # before, after: 2 shared cores
            "timings_s": summary["timings_s"], "throughput": summary["throughput"],
            "composite_success": summary["composite_success"],
            "episodes_to_98": [lv["episodes_to_98"] for lv in summary["levels"]],
            "single_episodes_to_98": single.get("episodes_to_98"),
            "single_env_steps_to_98": single.get("env_steps_to_98"),
            "single_final_success": (single.get("success_curve") or [[None, None]])[-1][1]}


def tree_rss_mib(pid: int) -> float:
    """Resident memory of a process and all its descendants now (MiB, from /proc)."""
    total, todo = 0, [pid]
    while todo:
        p = todo.pop()
        try:
            status = Path(f"/proc/{p}/status").read_text()
            total += int(re.search(r"VmRSS:\s+(\d+)", status).group(1))
            for task in Path(f"/proc/{p}/task").iterdir():
                todo += [int(c) for c in (task / "children").read_text().split()]
        except (OSError, AttributeError):  # exited meanwhile, or a kernel thread
            continue
    return total / 1024


def measured_run(cmd: list[str], every_s: float = 0.2) -> tuple[float, float, float]:
    """Run `cmd`; (wall s, peak RSS of its whole process tree sampled every `every_s`, MiB,
    largest single process's peak RSS, MiB).

    The largest process comes from wait4's rusage: the child's own peak, or a reaped
    descendant's if larger (Linux), with no wrapper process between.
    """
    with tempfile.TemporaryFile("w+") as err:  # a file, not a pipe: a chatty child never blocks
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=err, text=True)
        peak_tree = 0.0
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            peak_tree = max(peak_tree, tree_rss_mib(proc.pid))
            time.sleep(every_s)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)  # reaped here, not by Popen
        if proc.returncode:
            err.seek(0)
            raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}): {err.read()[-2000:]}")
    return wall, peak_tree, usage.ru_maxrss / 1024
