"""Worker processes for big CPU lift tables: one fresh Python process per usable core.

`panel.lift_table_report` hands a table's direct solves here when `batches.plan_table` says
so (a CPU, at least WORKER_MIN_POINTS solves). Each worker imports only the panel modules,
solves its slab with `batches.coefficient_chunks` (the same bits as in process) and reports
its chunks on stdout for the progress bar; workers never outlive the run (`coefficient_pool`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence

import numpy as np

from multires_q.aero.batches import coefficient_chunks
from multires_q.core import interrupt

_WORKER_ENV = {
    # One core per worker: multithreaded BLAS/XLA competing for 2 cores was 7-600x slower.
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1",
    "JAX_PLATFORMS": "cpu",
    "JAX_ENABLE_X64": "1",
}


# First lines of a worker, before anything is imported (importing jax takes seconds, and the
# parent may die meanwhile): arm Linux's parent-death signal (PR_SET_PDEATHSIG = 1, SIGKILL),
# then exit if the parent is already gone (the signal would never come).
_ARM_PARENT_DEATH = (
    "import ctypes, os, signal, sys\n"
    "if sys.platform.startswith('linux'):\n"
    "    ctypes.CDLL(None).prctl(1, signal.SIGKILL, 0, 0, 0)\n"
    "if os.getppid() != {parent_pid}:\n"
    "    os._exit(1)\n"
    # A terminal's Ctrl-C (or a scheduler's SIGTERM) reaches the whole process group: the
    # parent decides when to stop, at a safe point, and then kills its workers itself.
    "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
    "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
)


def _watch_parent_pipe() -> None:
    """Exit when stdin reaches end of file: its only writer is the parent, gone or giving up.

    The second mechanism beside the parent-death signal (see `coefficient_pool`); works anywhere.
    """
    import threading

    def watch() -> None:
        try:  # the raw descriptor: a buffered reader's lock would block interpreter shutdown
            while os.read(0, 1 << 16):
                pass
        except OSError:
            pass
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


def worker_main(in_path: str | os.PathLike, out_path: str | os.PathLike, n_panels: Sequence[int],
                order: float, closed_te: bool, batches: Sequence[int],
                watch_parent: bool = False) -> None:
    """Entry point of a worker process: solve the slab in `in_path`, write results to `out_path`.

    Prints the number of points of each finished chunk on stdout (the parent's progress bar).
    """
    import sys

    if watch_parent:
        _watch_parent_pipe()
    pts = np.load(in_path)

    def report(m: int) -> None:
        sys.stdout.write(f"{m}\n")
        sys.stdout.flush()

    a_cos, a_sin, piv, berr = coefficient_chunks(pts, tuple(n_panels), order, closed_te,
                                                  tuple(batches), report)
    np.savez(out_path, a_cos=a_cos, a_sin=a_sin, piv=piv, berr=berr)


WORKER_DIR_PREFIX = "multires_q_lift_"


def remove_stale_worker_dirs(tmpdir: str | None = None) -> list[str]:
    """Delete the worker folders of table runs whose process is gone (e.g. SIGKILLed).

    Each folder is named `multires_q_lift_<pid>_<random>`; one whose <pid> no longer exists
    can only be garbage (a reused pid keeps its folder: conservative).
    """
    import re
    import shutil
    import tempfile

    tmpdir = tmpdir or tempfile.gettempdir()
    removed = []
    pattern = re.compile(rf"^{WORKER_DIR_PREFIX}(\d+)_")
    for name in os.listdir(tmpdir):
        match = pattern.match(name)
        path = os.path.join(tmpdir, name)
        if not match or not os.path.isdir(path):
            continue
        try:
            os.kill(int(match.group(1)), 0)
        except ProcessLookupError:
            shutil.rmtree(path, ignore_errors=True)
            removed.append(path)
        except (PermissionError, OverflowError):
            pass  # another user's live process, or not a pid
    return removed


def coefficient_pool(pts: np.ndarray, n_panels: Sequence[int], order: float, closed_te: bool,
                     batches: Sequence[int], workers: int,
                     on_chunk: Callable[[int], object] | None = None) -> tuple[np.ndarray, ...]:
    """Lift coefficients of the shapes `pts` [K, >=3] (t, m, p), split over `workers` fresh Python
    processes (one core each); returns what `batches.coefficient_chunks` returns.

    Plain subprocesses rather than multiprocessing: spawn re-imports the caller's __main__, which
    breaks scripts without a main guard; XLA did not use the second core for batched solves.

    Workers never outlive this process. Each one first arms (`_ARM_PARENT_DEATH`, before its
    imports) Linux's PR_SET_PDEATHSIG with SIGKILL, so the kernel kills it when the thread
    that started it ends (this call blocks that thread until the workers are done, so that is
    the death of the process, SIGKILL included, or this call returning); measured: gone 0.04 s
    after a SIGKILL of the parent. It also watches its stdin (`_watch_parent_pipe`), a pipe
    whose only writer is this process: the pipe reaches end of file when this process dies (on
    any platform), and the worker exits, but only once its Python thread gets to run (measured:
    9 s while the worker was inside XLA on a loaded machine), so it is the fallback. Workers still
    running when this call leaves (an error, KeyboardInterrupt) are killed here. Each worker
    prints the points of every finished chunk on stdout, which drives `on_chunk` (the bar).
    """
    import subprocess
    import sys
    import tempfile

    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = dict(os.environ, **_WORKER_ENV)
    env["PYTHONPATH"] = os.pathsep.join([root] + [p for p in [env.get("PYTHONPATH")] if p])
    slabs = np.array_split(np.arange(len(pts)), workers)
    remove_stale_worker_dirs()
    with tempfile.TemporaryDirectory(prefix=f"{WORKER_DIR_PREFIX}{os.getpid()}_") as tmp:
        procs = []
        try:
            for w, rows in enumerate(slabs):
                in_path = os.path.join(tmp, f"in{w}.npy")
                out_path = os.path.join(tmp, f"out{w}.npz")
                err_path = os.path.join(tmp, f"err{w}.txt")
                np.save(in_path, pts[rows])
                # The package's lazy __init__ loads nothing: a worker imports only the
                # panel modules, and its start-up is the time it cannot solve.
                code = _ARM_PARENT_DEATH.format(parent_pid=os.getpid()) + (
                    "from multires_q.aero.pool import worker_main\n"
                    f"worker_main({in_path!r}, {out_path!r}, {list(n_panels)!r}, {order!r}, "
                    f"{closed_te!r}, {list(batches)!r}, watch_parent=True)\n"
                )
                with open(err_path, "wb") as err_file:
                    proc = subprocess.Popen(
                        [sys.executable, "-c", code], env=env, stdin=subprocess.PIPE,
                        stdout=subprocess.PIPE, stderr=err_file)
                procs.append((proc, out_path, err_path))
            _follow_workers([p for p, _, _ in procs], on_chunk)
            parts = []
            for proc, out_path, err_path in procs:
                if proc.wait() != 0:
                    with open(err_path, "rb") as f:
                        err = f.read().decode(errors="replace")
                    raise RuntimeError(
                        f"lift_table worker failed (exit {proc.returncode}): {err[-2000:]}")
                with np.load(out_path) as data:
                    parts.append(tuple(data[f] for f in ("a_cos", "a_sin", "piv", "berr")))
        finally:
            for proc, _, _ in procs:
                if proc.poll() is None:
                    proc.kill()
                proc.wait()
                for stream in (proc.stdin, proc.stdout):
                    stream.close()
    return tuple(np.concatenate(p) for p in zip(*parts, strict=True))


def _follow_workers(procs, on_chunk) -> None:
    """Read the workers' chunk reports until every one has closed its stdout."""
    import selectors

    sel = selectors.DefaultSelector()
    for proc in procs:
        sel.register(proc.stdout, selectors.EVENT_READ)
    pending = {proc.stdout: b"" for proc in procs}
    while pending:
        interrupt.check()  # a stop asked for: the caller's `finally` kills the workers
        for key, _ in sel.select(timeout=0.2):
            data = os.read(key.fileobj.fileno(), 4096)
            if not data:
                sel.unregister(key.fileobj)
                pending.pop(key.fileobj)
                continue
            *lines, pending[key.fileobj] = (pending[key.fileobj] + data).split(b"\n")
            if on_chunk is not None:
                for line in lines:
                    if line.strip().isdigit():
                        on_chunk(int(line))
    sel.close()
