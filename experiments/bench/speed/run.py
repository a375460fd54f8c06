"""The default run (`experiments/run.py`): cold, warm, cold compile, loop kernels off; a profile.

Cold: no caches; warm: caches present; cold compile: panel cache present, empty XLA cache (the
critical path without the panel tables); the warm run with loop kernels off, the same-run
anchor; the warm run with the fast baseline of earlier versions (64 parallel episodes,
epsilon over 15,000 episodes) for the docs' comparison; and a profile of a warm run
(`bench.helpers.run_profile`: stages per thread from cProfile, compile events, cache hits).
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

from bench.helpers import common

FAST_BASELINE = ("baseline.num_envs=64", "baseline.eps_decay_episodes=15000")
# The same-run anchor of the warm run: loop kernels off (XLA's default threshold, 1 KB, set
# by hand: `kernels.enable_loop_kernels` then leaves it), i.e. the batched learner and the
# evaluation pool of the previous versions, with the same numbers.
NO_LOOP_KERNELS = {"XLA_FLAGS": "--xla_backend_extra_options="
                                "xla_cpu_small_while_loop_byte_threshold=1024"}
TARGETS = {"cold_wall_s": 45.0, "warm_wall_s": 8.0}
SAME_NUMBERS = ("composite_success", "episodes_to_98", "single_episodes_to_98",
                "single_final_success")


def profile(run_dir: Path, cache: Path, jax_cache: Path, *overrides: str) -> dict:
    """`bench.helpers.run_profile` in a fresh process; its fields, the process's wall and load."""
    cmd = [sys.executable, "-m", "bench.helpers.run_profile", str(run_dir), str(cache),
           str(jax_cache), *overrides]
    load = common.load_average()
    stdout, wall = common.run_checked(cmd, cwd=common.EXPERIMENTS, env=common.child_env())
    out = json.loads(stdout.strip().splitlines()[-1])
    out.update(wall_s=wall, load_average_1min=[load, common.load_average()])
    return out


def report(runs: dict, profiled: dict, same: bool) -> None:
    """Print every run, the targets, and the profile's stages (longest first)."""
    for name, r in runs.items():
        t = r["timings_s"]
        print(f"default run {name}: {r['wall_s']:.1f} s wall, {r['cpu_s']:.1f} CPU s (inside: "
              f"{t['total']:.1f} s; panel {t['panel']:.1f}, learning {t['learning']:.1f}, "
              f"evaluation {t['evaluation']:.1f}), peak RSS {r['peak_rss_mib']:.0f} MiB, "
              f"load average {r['load_average_1min'][0]:.1f}")
    cold, warm = runs["cold"], runs["warm"]
    anchor = runs["warm, loop kernels off (anchor)"]
    print(f"  targets: cold <= {TARGETS['cold_wall_s']:.0f} s ({cold['wall_s']:.1f}), warm <= "
          f"{TARGETS['warm_wall_s']:.0f} s ({warm['wall_s']:.1f}); warm is "
          f"{anchor['wall_s'] / warm['wall_s']:.1f}x the anchor, same numbers: {same}")
    p = profiled
    print(f"profile of a warm run ({p['wall_s']:.1f} s wall, startup {p['startup_s']:.1f} s, "
          f"{p['cpu_s']:.1f} CPU s, loop kernels {p['loop_kernels']}): compile events "
          f"{p['compile_s']}, {p['programs_compiled']} programs, {p['persistent_cache_hits']} "
          f"persistent-cache hits, {p['persistent_cache_misses']} misses; aot executables "
          f"{p.get('aot_executables')}; {p['run_s_vs_warm_total']:.2f}x the unprofiled run")
    for st in sorted(p["stages"], key=lambda x: -x["wall_s"]):
        print(f"  {st['stage']:40s} {st['thread']:14s} {st['calls']:4d} calls "
              f"{st['wall_s']:7.2f} s")


def bench_run(overrides=()) -> dict:
    """Every run of the module docstring, in order, on shared caches in a temporary folder.

    `overrides`: Hydra overrides given to every run (none for the benchmark itself; a smaller
    experiment exercises the code).
    """
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        panel, jax_cache = tmp / "panel", tmp / "jax"

        def default(name, *extra, jax_dir=jax_cache, env=None):
            return common.default_run(tmp / name, panel, jax_dir, *overrides, *extra, env=env)

        cold = default("cold")
        warm = default("warm")
        cold_compile = default("cold_compile", jax_dir=tmp / "jax2")
        default("anchor_compile", env=NO_LOOP_KERNELS)  # fills the anchor's compile cache
        anchor = default("anchor", env=NO_LOOP_KERNELS)
        fast = default("fast", *FAST_BASELINE)
        profiled = profile(tmp / "profile", panel, jax_cache, *overrides)
    fast["overrides"] = list(FAST_BASELINE)
    anchor["env"] = NO_LOOP_KERNELS
    # cProfile's own cost: the profiled run against the same warm run without it.
    profiled["run_s_vs_warm_total"] = profiled["run_s"] / warm["timings_s"]["total"]
    same = all(anchor[k] == warm[k] for k in SAME_NUMBERS)
    report({"cold": cold, "warm": warm, "cold compile, warm panel": cold_compile,
            "warm, loop kernels off (anchor)": anchor, "warm, fast baseline": fast},
           profiled, same)
    return {"cold": cold, "warm": warm, "cold_compile_warm_panel": cold_compile,
            "warm_no_loop_kernels": anchor, "anchor_same_numbers": same,
            "warm_fast_baseline": fast, "profile": profiled, "targets": dict(TARGETS)}


def main(args) -> dict:
    """`benchmark.py run`: writes benchmarks/run.json."""
    started = time.perf_counter()
    result = bench_run()
    common.write_result("run", result, started)
    return result
