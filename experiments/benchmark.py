"""Benchmarks: speed and memory targets are checked here, not by timed tests.

    python experiments/benchmark.py NAME [overrides ...] [options]

Each benchmark is one module of `experiments/bench/speed/` (speed and memory against targets)
or `experiments/bench/results/` (the docs' results reproduced); its docstring says what it
measures. It prints a table and writes `benchmarks/<name>.json` (machine-readable).
`experiments/bench/helpers/` holds what they share and the child processes they start. `all`
runs panel, learning, run and sweep, then renders the docs' performance table from
benchmarks/*.json (`perf_table.py`); `table` only renders it.
"""

from __future__ import annotations

import argparse

import perf_table
from bench.helpers import common
from bench.results import (
    bound,
    dqn,
    function_approximation,
    learners,
    min_drag,
    ndim,
    operational_nd,
    plants,
    precision,
    seeds,
)
from bench.speed import learning, operational, panel, run, sweep

BENCHMARKS = {"panel": panel, "learning": learning, "run": run, "sweep": sweep,
              "operational": operational, "seeds": seeds, "learners": learners, "dqn": dqn,
              "operational_nd": operational_nd, "ndim": ndim, "plants": plants,
              "min_drag": min_drag, "precision": precision, "bound": bound,
              "function_approximation": function_approximation}
ALL = ("panel", "learning", "run", "sweep")  # the benchmarks behind the performance table


def listing() -> str:
    """--help's list of benchmarks, under the folder of bench/ each lives in."""
    lines = []
    for group in ("speed", "results"):
        lines.append(f"{group} (experiments/bench/{group}/):")
        lines += [f"  {name:12s} {module.__doc__.splitlines()[0]}"
                  for name, module in BENCHMARKS.items()
                  if module.__name__ == f"bench.{group}.{name}"]
    return "\n".join([*lines, "tables:", f"  {'all':12s} {', '.join(ALL)}; then the performance "
                      "table", f"  {'table':12s} only the performance table, from "
                      "benchmarks/*.json"])


def parser() -> argparse.ArgumentParser:
    """The command line: a benchmark's name, Hydra overrides, and the options some take."""
    p = argparse.ArgumentParser(description=__doc__, epilog=listing(),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("what", choices=[*BENCHMARKS, "table", "all"])
    p.add_argument("overrides", nargs="*",
                   help="seeds, learners, dqn, ndim: Hydra overrides of the default config "
                        "(seeds: written to benchmarks/seeds_<overrides>.json)")
    p.add_argument("--quick", action="store_true", help="panel: one repeat, no full grid")
    p.add_argument("--before", default=None,
                   help="panel: a checkout of older code, timed in the same run "
                        "(e.g. git archive <commit> | tar -x -C /tmp/before)")
    p.add_argument("--seeds", type=int, default=None,
                   help="seeds per run (learning, sweep, ndim, bound: 5; seeds, learners: 40)")
    p.add_argument("--summary", default=None,
                   help="dqn: the default run's summary.json (else a fresh default run)")
    return p


def main(argv=None) -> int:
    """Run the chosen benchmarks; each writes its JSON into benchmarks/."""
    args = parser().parse_intermixed_args(argv)  # options before or after the overrides
    if args.what == "table":
        return perf_table.main([])
    common.check_checkout()
    import jax

    jax.config.update("jax_enable_x64", True)  # this process is the benchmark's own: as the CLI
    for name in ALL if args.what == "all" else (args.what,):
        BENCHMARKS[name].main(args)
    if args.what == "all":
        print(perf_table.write(perf_table.TABLES["perf"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
