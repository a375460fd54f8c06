"""Compiled batches of the panel solver: how a table is cut (`plan_table`) and run in this process.

`coefficient_chunks` solves shapes batch by batch through compiled solvers, one panel batch at a
time per process (`SOLVE_LOCK`); `aero.pool` runs the same function in worker processes.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from multires_q.aero.solver import (
    DEFAULT_PANELS,
    LiftCoefficients,
    coefficients_batch,
    combine_panel_counts,
)
from multires_q.core import interrupt

# CPU batches of one panel count hold about this many bytes of influence matrices (B * N^2 * 8):
# a batch that stays near the cores' L2 runs faster per airfoil than one whose matrices stream
# through memory (docs/performance.md, "Why the constants are what they are").
CPU_BATCH_BYTES = 4 << 20
# On an accelerator, a batch may use this fraction of the device's memory, at about
# DEVICE_BYTES_PER_ENTRY bytes per influence-matrix entry (matrix, LU factors, the residual's
# copies and the fused assembly's temporaries, with margin), capped at MAX_DEVICE_BATCH.
DEVICE_MEMORY_FRACTION = 0.25
DEVICE_BYTES_PER_ENTRY = 64
DEFAULT_DEVICE_MEMORY = 4 << 30  # assumed when the device does not report its memory
MAX_DEVICE_BATCH = 16384
# A CPU table goes to worker processes (one per usable core) only from this many points: a
# fresh worker pays Python, JAX and a compile before its first airfoil, while this process's
# batched LU already spreads over XLA's intra-op threads.
WORKER_MIN_POINTS = 16384


class TablePlan(NamedTuple):
    """How a lift table runs: in this process or over workers, and its batch per panel count."""

    in_process: bool  # True: this process (on its default device); False: worker processes
    workers: int  # worker processes (1 when in_process)
    batches: tuple[int, ...]  # airfoils per compiled batch, one per panel count


def _floor_pow2(x: float) -> int:
    """Largest power of two <= x (at least 1)."""
    return 1 << max(int(x), 1).bit_length() - 1


def plan_table(backend: str, device_memory: int | None, n_points: int, cpu_count: int,
               n_panels: int | tuple[int, ...] | list[int] = DEFAULT_PANELS,
               chunk: int | None = None) -> TablePlan:
    """Pure choice of where a lift table runs and in what batches.

    On an accelerator ('gpu', 'cuda', 'rocm', 'tpu') everything runs in this process on the
    device (worker processes would each claim it), in batches that fit DEVICE_MEMORY_FRACTION
    of `device_memory` bytes (DEFAULT_DEVICE_MEMORY if unknown). On a CPU the batches fit
    CPU_BATCH_BYTES of matrices, and the table goes to `cpu_count` workers once it has
    WORKER_MIN_POINTS points. `chunk` caps every batch.

    Args:
      backend: `jax.default_backend()`.
      device_memory: bytes of the default device's memory (None on a CPU or if unknown).
      n_points: points in the table.
      cpu_count: usable CPU cores.
      n_panels: panel counts of the solve (tuple of ints).
      chunk: optional cap on airfoils per batch.

    Returns:
      TablePlan(in_process, workers, batches).
    """
    counts = tuple(n_panels) if isinstance(n_panels, tuple | list) else (int(n_panels),)
    cap = MAX_DEVICE_BATCH if chunk is None else int(chunk)
    if backend in ("gpu", "cuda", "rocm", "tpu"):
        memory = device_memory if device_memory else DEFAULT_DEVICE_MEMORY
        budget = DEVICE_MEMORY_FRACTION * memory
        batches = tuple(min(cap, MAX_DEVICE_BATCH, _floor_pow2(budget / (DEVICE_BYTES_PER_ENTRY
                                                                          * n * n)))
                        for n in counts)
        return TablePlan(True, 1, batches)
    batches = tuple(min(cap, _floor_pow2(CPU_BATCH_BYTES / (8 * n * n))) for n in counts)
    cores = max(int(cpu_count), 1)
    if cores > 1 and n_points >= WORKER_MIN_POINTS:
        return TablePlan(False, cores, batches)
    return TablePlan(True, 1, batches)


def usable_cpus() -> int:
    """CPU cores this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def device_memory() -> int | None:
    """Bytes of memory of the default device, or None where it does not say (a CPU)."""
    try:
        stats = jax.devices()[0].memory_stats()
    except Exception:  # backends without memory_stats
        return None
    return int(stats["bytes_limit"]) if stats and "bytes_limit" in stats else None


# jaxlib's batched LU (`lapack_dgetrf_ffi`) splits its batch over XLA's intra-op threads and
# blocks a pool thread until the pieces finish: two such solves at once in one process, from two
# threads, deadlocked (gdb: both pool threads in ParallelBatchMap's BlockingCounter::Wait, jax
# 0.10.2, 2 cores). This process runs one panel batch at a time; parallelism is inside the LU
# (XLA's pool) or over worker processes.
SOLVE_LOCK = threading.Lock()


# Compiled batch solvers by (panel count, batch, closed_te): the same XLA executables as
# `coefficients_batch` (same bits, tested), compiled ahead so a table's panel counts compile
# concurrently (XLA compiles without the GIL: about a second less of a cold table's ~2 s).
_EXECUTABLES: dict = {}


def _compile(key):
    """Lower and compile `coefficients_batch` for key = (n_panels, batch, closed_te)."""
    n, size, closed_te = key
    spec = jax.ShapeDtypeStruct((size,), jnp.float64)
    return coefficients_batch.lower(spec, spec, spec, n_panels=n, closed_te=closed_te).compile()


def compiled_solvers(keys: Sequence[tuple[int, int, bool]]) -> list[jax.stages.Compiled]:
    """The compiled solvers for `keys`, compiling the missing ones at the same time."""
    missing = [k for k in dict.fromkeys(keys) if k not in _EXECUTABLES]
    if len(missing) > 1:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(len(missing), thread_name_prefix="panel-compile") as pool:
            _EXECUTABLES.update(zip(missing, pool.map(_compile, missing), strict=True))
    elif missing:
        _EXECUTABLES[missing[0]] = _compile(missing[0])
    return [_EXECUTABLES[k] for k in keys]


def _coefficients_blocks(block, solver, size):
    """LiftCoefficients (NumPy) from one compiled solver for the rows of `block`, `size` at a
    time.

    The last rows are padded to `size` (one compiled shape per table and panel count); each
    airfoil's numbers do not depend on its batch (tested).
    """
    k = len(block)
    parts = []
    for start in range(0, k, size):
        rows = block[start : start + size]
        m = len(rows)
        if m < size:  # pad to the compiled shape instead of recompiling
            rows = np.concatenate([rows, np.repeat(rows[-1:], size - m, axis=0)])
        geometry = tuple(jnp.asarray(rows[:, j]) for j in range(3))
        with SOLVE_LOCK:
            out = solver(*geometry)
            parts.append([np.asarray(v)[:m] for v in out])
    return LiftCoefficients(*(np.concatenate(v) for v in zip(*parts, strict=True)))


def coefficient_chunks(shapes: np.ndarray, n_panels: Sequence[int], order: float, closed_te: bool,
                       batches: Sequence[int], on_chunk: Callable[[int], object] | None = None
                       ) -> tuple[np.ndarray, ...]:
    """Lift coefficients of validated shapes [K, >=3] (t, m, p) in this process, batch by batch
    (`batches[i]` airfoils per compiled batch at `n_panels[i]`).

    Returns (a_cos, a_sin, pivot_ratio, backward_error), NumPy [K]; with two panel counts the
    coefficients are Richardson-extrapolated. `on_chunk(m)` is called after each block of
    max(batches) shapes with the number it finished.
    """
    k = shapes.shape[0]
    out = [np.empty(k) for _ in range(4)]
    # Small tables: a power of two at least k, so a few compiled shapes serve every size.
    batches = tuple(min(b, 1 << max(k - 1, 0).bit_length()) for b in batches)
    solvers = compiled_solvers([(n, b, closed_te) for n, b in zip(n_panels, batches, strict=True)])
    step = max(batches)
    for start in range(0, k, step):
        interrupt.check()
        block = shapes[start : start + step]
        m = block.shape[0]
        levels = [_coefficients_blocks(block, solver, b)
                  for solver, b in zip(solvers, batches, strict=True)]
        rows = slice(start, start + m)
        for j, v in enumerate(combine_panel_counts(levels, n_panels, order)):
            out[j][rows] = v
        if on_chunk is not None:
            on_chunk(m)
    return tuple(out)
