"""The benchmark tooling: every subcommand listed and importable, its helpers on tiny inputs."""

from __future__ import annotations

import cProfile
import importlib
import inspect
import json
import os
import pkgutil
import pstats
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SPEED = ("panel", "learning", "run", "sweep", "operational")
RESULTS = ("seeds", "learners", "dqn", "operational_nd", "ndim", "plants", "min_drag",
           "precision", "bound", "function_approximation")
NAMES = SPEED + RESULTS


def busy(seconds: float = 0.05) -> None:
    """A tiny function to profile: it takes at least `seconds` of wall time."""
    time.sleep(seconds)


class Dispatcher:
    """A callable instance, as `aot.jit` functions are: its calls all run through __call__."""

    def __call__(self):
        busy()


def calls_twice(fn) -> None:
    """Calls `fn` from a comprehension, as `training.train_level` calls the learner."""
    [fn() for _ in range(2)]


def test_help_lists_every_subcommand():
    out = subprocess.run([sys.executable, str(ROOT / "experiments" / "benchmark.py"), "--help"],
                         capture_output=True, text=True, check=True).stdout
    for name in (*NAMES, "all", "table"):
        assert re.search(rf"^  {name} +\S", out, re.M), f"--help does not list {name}"


def test_options_may_come_before_or_after_the_overrides():
    import benchmark

    after = benchmark.parser().parse_intermixed_args(["seeds", "a=1", "b=2", "--seeds", "10"])
    before = benchmark.parser().parse_intermixed_args(["seeds", "--seeds", "10", "a=1", "b=2"])
    assert after == before and after.overrides == ["a=1", "b=2"] and after.seeds == 10


def _modules(package: str) -> set[str]:
    """The modules of a bench/ package, by dotted name."""
    path = importlib.import_module(package).__path__
    return {f"{package}.{m.name}" for m in pkgutil.iter_modules(path)}


def test_the_dispatcher_runs_exactly_the_speed_and_results_modules():
    import benchmark

    assert tuple(benchmark.BENCHMARKS) == NAMES
    assert _modules("bench") == {"bench.helpers", "bench.results", "bench.speed"}
    assert {module.__name__ for module in benchmark.BENCHMARKS.values()} == (
        _modules("bench.speed") | _modules("bench.results"))
    for group, names in (("speed", SPEED), ("results", RESULTS)):
        for name in names:
            assert benchmark.BENCHMARKS[name] is importlib.import_module(f"bench.{group}.{name}")


def test_help_lists_each_benchmark_under_its_folder():
    import benchmark

    lines = benchmark.listing().splitlines()
    heads = [i for i, line in enumerate(lines) if not line.startswith(" ")]
    groups = {lines[i]: [line.split()[0] for line in lines[i + 1:j]]
              for i, j in zip(heads, [*heads[1:], len(lines)], strict=True)}
    assert groups == {"speed (experiments/bench/speed/):": list(SPEED),
                      "results (experiments/bench/results/):": list(RESULTS),
                      "tables:": ["all", "table"]}


@pytest.mark.parametrize("name", NAMES)
def test_every_benchmark_module_imports_and_exposes_main(name):
    import benchmark

    module = benchmark.BENCHMARKS[name]
    assert callable(module.main)
    assert module.__doc__.splitlines()[0].strip()  # the --help line


def _child_module(monkeypatch, stdout: str, call) -> str:
    """The module a benchmark starts as `python -m MODULE` (its run faked, its output stdout)."""
    from bench.helpers import common

    cmds = []

    def run_checked(cmd, **kwargs):
        cmds.append(cmd)
        return stdout, 1.0

    monkeypatch.setattr(common, "run_checked", run_checked)
    call()
    assert cmds and cmds[0][1] == "-m"
    return cmds[0][2]


def test_the_child_processes_are_the_helpers_modules(monkeypatch, tmp_path):
    import numpy as np
    from bench.speed import panel, run

    np.save(tmp_path / "pts.npy", np.zeros((2, 4)))
    child = json.dumps({"import_s": 1, "table_s": 1, "cpu_s": 1, "peak_rss_gib_self": 1,
                        "peak_rss_gib_largest_worker": 1})
    table = _child_module(monkeypatch, child, lambda: panel.cold_table(
        ROOT, tmp_path / "pts.npy", tmp_path / "out.npy", None))
    profile = _child_module(monkeypatch, "{}", lambda: run.profile(tmp_path, tmp_path, tmp_path))
    assert (table, profile) == ("bench.helpers.panel_table", "bench.helpers.run_profile")
    assert {table, profile} <= _modules("bench.helpers")


def test_machine_description_names_where_the_numbers_come_from():
    from bench.helpers import common

    machine = common.machine()
    assert set(machine) == {"host", "cpus", "platform", "python"}
    assert machine["cpus"] == os.cpu_count()


def test_the_shared_paths_are_this_checkouts():
    from bench.helpers import common

    assert (common.ROOT, common.OUT) == (ROOT, ROOT / "benchmarks")
    assert common.RUN_SCRIPT == ROOT / "experiments" / "run.py" and common.RUN_SCRIPT.is_file()


def test_write_result_adds_the_machine_and_the_benchmark_seconds(tmp_path):
    from bench.helpers import common

    path = common.write_result("tiny", {"rows": [1, 2]}, time.perf_counter() - 1.0, out=tmp_path)
    assert path == tmp_path / "tiny.json"
    doc = json.loads(path.read_text())
    assert doc["rows"] == [1, 2] and doc["machine"] == common.machine()
    assert doc["benchmark_s"] >= 1.0


def test_seeds_file_names_match_the_committed_ones():
    from bench.results import seeds

    assert seeds.result_name([]) == "seeds"
    name = seeds.result_name(["agent.q_init=0", "env.boundary_penalty=-0.01"])
    assert (ROOT / "benchmarks" / f"{name}.json").is_file()


def test_check_checkout_refuses_a_multires_q_from_elsewhere(monkeypatch, tmp_path):
    from bench.helpers import common

    monkeypatch.setattr(common, "ROOT", tmp_path)
    with pytest.raises(SystemExit, match="PYTHONPATH"):
        common.check_checkout()


def test_child_env_puts_the_checkout_first_on_the_path():
    from bench.helpers import common

    env = common.child_env(extra={"TINY": "1"})
    assert env["PYTHONPATH"].split(os.pathsep)[0] == str(common.ROOT) and env["TINY"] == "1"


def test_measured_run_sees_the_memory_a_child_holds():
    from bench.helpers import common

    hold = "import time; b = b'x' * (96 << 20); time.sleep(0.5)"  # every page written
    wall, peak_tree, peak_one = common.measured_run([sys.executable, "-c", hold], every_s=0.05)
    assert wall >= 0.5 and peak_tree >= 96 and peak_one >= 96


def test_measured_run_raises_with_the_childs_error():
    from bench.helpers import common

    with pytest.raises(RuntimeError, match="boom"):
        common.measured_run([sys.executable, "-c", "raise SystemExit('boom')"])


def test_function_times_reads_calls_and_cumulative_seconds_from_pstats():
    from bench.helpers import run_profile

    profile = cProfile.Profile()
    profile.enable()
    busy()
    calls_twice(Dispatcher())
    profile.disable()
    stats = pstats.Stats(profile)
    calls, seconds = run_profile.function_times(stats, busy)
    assert calls == 3 and seconds >= 0.15
    # A callable instance, counted only where it is called from (a comprehension in it too).
    calls, seconds = run_profile.function_times(stats, Dispatcher(), calls_twice)
    assert calls == 2 and seconds >= 0.1
    assert run_profile.function_times(stats, Dispatcher(), busy) is None
    assert run_profile.function_times(stats, json.dumps) is None  # never called


def test_thread_profiles_time_each_thread_on_its_own():
    from bench.helpers import run_profile

    with run_profile.thread_profiles() as profiles:
        worker = threading.Thread(target=busy, args=(0.1,), name="worker")
        worker.start()
        busy()
        worker.join()
    stages = run_profile.resolve_stages({f"{__name__}:busy": None})
    rows = run_profile.stage_rows(run_profile.thread_stats(profiles), stages)
    by_thread = {r["thread"]: r for r in rows}
    assert set(by_thread) == {threading.current_thread().name, "worker"}
    assert {r["stage"] for r in rows} == {f"{__name__}.busy"}
    assert by_thread["worker"]["calls"] == 1 and by_thread["worker"]["wall_s"] >= 0.1


def test_every_profiled_stage_names_a_library_function():
    from bench.helpers import run_profile

    stages = run_profile.resolve_stages(run_profile.STAGES)
    assert len(stages) == len(run_profile.STAGES)
    for fn, caller in stages.values():  # a Python function pstats can see
        assert inspect.isfunction(run_profile.entry_point(fn))
        assert caller is None or inspect.isfunction(caller)


def test_compile_events_sum_per_event_and_count_programs():
    from bench.helpers import run_profile

    events = run_profile.CompileEvents()
    events.on_duration("/jax/core/compile/backend_compile_duration", 0.5, fun_name="jit(f)")
    events.on_duration("/jax/core/compile/backend_compile_duration", 0.25, fun_name="jit(g)")
    events.on_duration("/jax/core/compile/jaxpr_trace_duration", 0.125, fun_name="jit(f)")
    fields = events.fields()
    assert fields["compile_s"] == {"backend_compile": 0.75, "jaxpr_trace": 0.125}
    assert fields["compile_top"][0] == {"event": "backend_compile", "function": "f", "s": 0.5}
    assert fields["programs_compiled"] == 2 and fields["persistent_cache_hits"] == 0
