"""Where a warm default run's time goes, read from cProfile on every thread and JAX's events.

Started by `bench.speed.run` as `python -m bench.helpers.run_profile RUN_DIR PANEL_CACHE JAX_CACHE
[OVERRIDES...]` (cwd experiments/, PYTHONPATH at this checkout). It runs the default run in
this process as `experiments/run.py` does (loop kernels, compilation cache, then
`pipeline.run_experiment`) under one `cProfile.Profile` per thread (this one, and each
thread the run starts: `threading.setprofile` enables one there), and prints one JSON line:

- `stages`: per stage of `STAGES` and thread, calls and cumulative wall seconds, read from
  pstats by the function's code (file, first line, name). A function compiled by `aot.jit`
  is a `CachedJit` instance whose calls all run through `CachedJit.__call__`, so its stage is
  that method as called from the one function that calls it (pstats' caller edges from that
  function's code and the comprehensions nested in it). A jitted call returns once
  dispatched, as before; the thread names are the run's own.
- `compile_s`, `compile_top`, `programs_compiled`, persistent-cache hits and misses: JAX's
  compile events (`jax.monitoring`); `aot_executables`: `multires_q.xla.aot.counts`.
- `startup_s`, `run_s`, `cpu_s`, `timings_s` (the run's own, from its summary).

Stages were timed before by wrapping the library's functions; cProfile now times every
Python call of the run, so `run_s`, `wall_s` and the Python-heavy stages (figures, outputs)
include its overhead: `bench.speed.run` records `run_s` against the unprofiled warm run's total.
"""

from __future__ import annotations

import collections
import contextlib
import cProfile
import inspect
import json
import pkgutil
import pstats
import resource
import sys
import threading
import time
from pathlib import Path

from bench.helpers import common

# Function -> the caller whose calls count (None: all): what the default run's wall time is
# made of, on the thread that runs each (the baseline's beside the levels). An `aot.jit`
# function's calls all run through `CachedJit.__call__`: those from its one caller count.
STAGES = {
    "multires_q.settings.adapter:build_levels": None,
    "multires_q.experiment.pipeline:train_levels": None,
    "multires_q.experiment.pipeline:composite_summary": None,
    "multires_q.drivers.ceiling:optimal_policy_success": None,
    "multires_q.learning.planning:optimal_q": None,
    "multires_q.drivers.ceiling:tables_success": None,
    "multires_q.experiment.pipeline:operational_stage": None,
    "multires_q.reporting.outputs:write_level_outputs": None,
    "multires_q.reporting.outputs:write_outputs": None,
    "multires_q.reporting.outputs:write_flight_outputs": None,
    "multires_q.experiment.single_resolution:run": None,
    "multires_q.learning.evaluate:success_rate": None,
    "multires_q.learning.composite:composite_success": None,
    "multires_q.learning.qlearning:train_chunks": "multires_q.drivers.training:train_level",
}


def stage_name(function: str) -> str:
    """A stage's name in the JSON: its function's path below the package."""
    return function.removeprefix("multires_q.").replace(":", ".")


def code_key(code) -> tuple[str, int, str]:
    """pstats' key of a code object: (file, first line, name)."""
    return code.co_filename, code.co_firstlineno, code.co_name


def code_keys(fn) -> set[tuple[str, int, str]]:
    """The keys of a function's code and of the code nested in it: a call from a
    comprehension or lambda inside it is its own caller in pstats (Python < 3.12)."""
    todo, keys = [inspect.unwrap(fn).__code__], set()
    while todo:
        code = todo.pop()
        keys.add(code_key(code))
        todo += [c for c in code.co_consts if inspect.iscode(c)]
    return keys


def entry_point(fn):
    """The Python function a call of `fn` runs: itself, or its class's `__call__` (the shared
    dispatcher of callable instances such as `aot.jit` functions)."""
    return fn if inspect.isfunction(fn) or inspect.ismethod(fn) else type(fn).__call__


def function_times(stats: pstats.Stats, fn, caller=None) -> tuple[int, float] | None:
    """(calls, cumulative seconds) of `fn` in `stats`, only its calls from `caller` (or code
    nested in it) if given; None if it was not called (so)."""
    entry = stats.stats.get(code_key(inspect.unwrap(entry_point(fn)).__code__))
    if entry is None:
        return None
    _, calls, _, cumulative, callers = entry
    if caller is not None:
        edges = [edge for key, edge in callers.items() if key in code_keys(caller)]
        if not edges:
            return None
        calls, cumulative = sum(e[1] for e in edges), sum(e[3] for e in edges)
    return calls, cumulative


def resolve_stages(stages: dict) -> dict:
    """{stage name: (function, caller or None)} from `STAGES`-like paths; a path that names
    nothing raises here, before the run rather than after it."""
    return {stage_name(fn): (pkgutil.resolve_name(fn), caller and pkgutil.resolve_name(caller))
            for fn, caller in stages.items()}


def stage_rows(per_thread: list[tuple[str, pstats.Stats]], resolved: dict) -> list[dict]:
    """One row per stage of `resolved` (`resolve_stages`) and thread that ran it."""
    rows = []
    for thread, stats in per_thread:
        for name, (fn, caller) in resolved.items():
            found = function_times(stats, fn, caller)
            if found is not None:
                rows.append({"stage": name, "thread": thread, "calls": found[0],
                             "wall_s": round(found[1], 3)})
    return rows


@contextlib.contextmanager
def thread_profiles():
    """Profile this thread and every thread started inside; yields [(thread name, Profile)]."""
    profiles = []

    # C functions are never stages; leaving them out cuts the profiler's own cost.
    def start(*_):  # the first event of a new thread: a profiler of its own from here on
        sys.setprofile(None)
        profile = cProfile.Profile(builtins=False)
        profiles.append((threading.current_thread().name, profile))
        profile.enable()

    main = cProfile.Profile(builtins=False)
    profiles.append((threading.current_thread().name, main))
    threading.setprofile(start)
    main.enable()
    try:
        yield profiles
    finally:
        main.disable()
        threading.setprofile(None)


def thread_stats(profiles) -> list[tuple[str, pstats.Stats]]:
    """pstats of each profiled thread that made a call."""
    out = []
    for name, profile in profiles:
        try:
            out.append((name, pstats.Stats(profile)))
        except TypeError:  # pstats refuses a profile without a single call
            continue
    return out


class CompileEvents:
    """JAX's compile events of this process (tracing, lowering, compile or cache load)."""

    def __init__(self):
        self.lock = threading.Lock()
        self.seconds = collections.defaultdict(float)  # (event, function) -> s
        self.counts = collections.Counter()

    def listen(self) -> None:
        from jax import monitoring

        monitoring.register_event_duration_secs_listener(self.on_duration)
        monitoring.register_event_listener(lambda event, **kw: self.counts.update([event]))

    def on_duration(self, event, secs, **kw):
        with self.lock:
            self.counts[event] += 1
            if event.startswith("/jax/core/compile/"):
                name = str(kw.get("fun_name", "?")).removeprefix("jit(").removesuffix(")")
                self.seconds[(event.rsplit("/", 1)[-1].removesuffix("_duration"), name)] += secs

    def fields(self) -> dict:
        per_event = collections.defaultdict(float)
        for (event, _), secs in self.seconds.items():
            per_event[event] += secs
        top = sorted(self.seconds.items(), key=lambda kv: -kv[1])[:20]
        return {"compile_s": {k: round(v, 3) for k, v in per_event.items()},
                "compile_top": [{"event": k[0], "function": k[1], "s": round(v, 3)}
                                for k, v in top],
                "programs_compiled": self.counts["/jax/core/compile/backend_compile_duration"],
                "persistent_cache_hits": self.counts["/jax/compilation_cache/cache_hits"],
                "persistent_cache_misses": self.counts["/jax/compilation_cache/cache_misses"]}


def main(run_dir: str, cache: str, jax_cache: str, *overrides: str) -> dict:
    """The run, profiled; the fields of the module docstring."""
    t_start = time.perf_counter()
    from multires_q.experiment import cli
    from multires_q.xla.kernels import loop_kernels

    cli.configure_process()  # as the command line does, before the backend starts
    events = CompileEvents()
    events.listen()
    from multires_q.experiment import pipeline
    from multires_q.xla import aot

    stages = resolve_stages(STAGES)
    cfg = common.typed_config(["progress=false", f"panel.cache_dir={cache}",
                               f"compile_cache_dir={jax_cache}", *overrides])
    cli.enable_compilation_cache(cfg.compile_cache_dir)
    t_ready = time.perf_counter()
    with thread_profiles() as profiles:
        doc = pipeline.run_experiment(cfg, Path(run_dir))
    run_s = time.perf_counter() - t_ready
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return {"loop_kernels": loop_kernels(), "startup_s": t_ready - t_start, "run_s": run_s,
            "cpu_s": ru.ru_utime + ru.ru_stime, "timings_s": doc["timings_s"],
            "stages": stage_rows(thread_stats(profiles), stages), **events.fields(),
            "aot_executables": dict(aot.counts),  # loaded / compiled by multires_q.xla.aot
            "stages_measured_by": "cProfile per thread, pstats cumulative time"}


if __name__ == "__main__":
    print(json.dumps(main(*sys.argv[1:])))
