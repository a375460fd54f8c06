"""The default run's numbers, pinned: `python experiments/run.py` reproduces them on any machine.

`tests/golden/default_run.json` holds what the default config (the paper's numerical example,
seeds 0-4) produced: per-level counts, boxes, success curves and transitions, the composite
agent, the optimal-policy ceiling, the single-resolution baseline, the operational stage's
summary (without its timing), and a sha256 digest of every array in `q_tables.npz` (final Q,
snapshots, success arrays, regions, pseudo-goals, maps) and `operational.npz` (the plotted
flights). Beside it, `tests/golden/default_run_q.npz` keeps the final Q tables and the flights
themselves (compressed), so that a float that moved is compared by how much it moved.

Two ways to compare a run with the pins:

- **On any machine** (the test): what is computed exactly is compared exactly: counts, boxes,
  states, step caps, transitions, integer and boolean arrays, and every Monte Carlo success as
  a count of runs. Floats that pass through LAPACK (the panel solves, the c_l fit), XLA's
  vectorized float math (the learner's float32 updates, the flights' RK4 and interpolation) or
  SciPy's quantiles (the intervals) may round differently on another CPU, instruction set or
  BLAS build; they are compared within the tolerances below, each with its reason. Measured:
  with XLA limited to SSE4.2 or AVX (`XLA_FLAGS=--xla_cpu_max_isa=AVX`) and another OpenBLAS
  build, every final Q table moves by at most 6e-8, every c_l by 3e-12, and not one success
  count moves.
- **Bit for bit** (refactoring: code moved, no number may move), against pins made on the
  same machine, e.g. at the commit before the move:

    python experiments/run.py progress=false hydra.run.dir=/tmp/before   # at the old commit
    python tests/test_golden.py --pin /tmp/before --golden /tmp/pins     # pins of this machine
    python experiments/run.py progress=false hydra.run.dir=/tmp/after    # after the move
    python tests/test_golden.py --exact /tmp/after --golden /tmp/pins

  Without `--golden` both use `tests/golden/`. A change that moves a number on purpose re-pins
  `tests/golden/` (`--pin RUN_DIR`) in the same commit and says which numbers moved and why.

The run uses a fresh panel cache (the c_l tables are part of what is pinned), unless
`MULTIRES_Q_GOLDEN_PANEL_CACHE` names a directory to reuse (for quick local reruns).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
GOLDEN_DIR = ROOT / "tests" / "golden"
LEVEL_KEYS = ("level", "spacing", "lower", "upper", "goal_band", "states", "state_action_pairs",
              "pseudo_goals", "step_cap", "success_curve", "episodes_to_98", "env_steps",
              "env_steps_curve", "optimal_policy_success")
SINGLE_KEYS = ("states", "state_action_pairs", "trained", "episodes", "success_curve",
               "episodes_to_98", "env_steps", "env_steps_curve", "num_envs", "eps_decay_episodes")

# ---- Tolerances on a machine other than the pinning one ----------------------------------------
# Final Q tables (float32): the learner's updates are float32 sums and products that XLA may
# vectorize or fuse differently per instruction set. Observed 6e-8 (SSE4.2 against AVX2); the
# per-step rewards are about 1e-3, so 1e-6 is far below any value the greedy policy compares.
Q_ATOL = 1e-6
# Every other float of the summary and of the flights (float64): panel solves and the c_l fit
# through LAPACK, RK4 and interpolation through XLA, intervals through SciPy. Measured on
# another BLAS build (OpenBLAS 0.3.27 for Sandy Bridge, numpy 2.1, scipy 1.16) with XLA limited
# to AVX: every c_l table moves by up to 3e-12, and what is a difference of two c_l (the
# table-vs-panel error, an overshoot) by as much in absolute terms, 1e-7 of its size; all else
# in the 13th significant digit. 1e-9 relative or 1e-10 absolute leaves a margin of 30 or more
# and still catches a change of method, setting or seed (those move the 3rd-6th digit).
RTOL = 1e-9
ATOL = 1e-10
# Floats that are settings or exact arithmetic on them (h g_f^j, delta g_f^j): compared exactly
# (paths with list indices dropped).
EXACT_FLOATS = {"levels.spacing", "levels.lower", "levels.upper", "levels.goal_band",
                "operational.final_band", "operational.dt_s", "operational.horizon_s",
                "operational.sample_interval_s", "operational.cl_table_vs_panel.tolerance"}
# Arrays that are floats computed through XLA, compared within the tolerances above; snapshots
# are too large to keep beside the pins (19 MB): the success count of every snapshot pins what
# they decide, and `--exact` compares their digests.
FLIGHT_ARRAYS = ("times", "x", "cmd", "cl", "goal")


def paths(golden_dir: Path) -> tuple[Path, Path]:
    """(the pinned numbers, the pinned arrays) in `golden_dir`."""
    return golden_dir / "default_run.json", golden_dir / "default_run_q.npz"


def array_digests(path: Path) -> tuple[dict, dict]:
    """(sha256 of every array in an .npz but its config, their shapes), by name."""
    with np.load(path) as d:
        names = [name for name in sorted(d.files) if name != "config_json"]
        digests = {name: hashlib.sha256(np.ascontiguousarray(d[name]).tobytes()).hexdigest()
                   for name in names}
        shapes = {name: list(d[name].shape) for name in names}
    return digests, shapes


def pinned_arrays(run_dir: Path) -> dict[str, np.ndarray]:
    """What `default_run_q.npz` keeps: every final Q table and the plotted flights, by name."""
    with np.load(Path(run_dir) / "q_tables.npz") as d:
        arrays = {name: d[name] for name in sorted(d.files) if name.endswith("_q")}
    with np.load(Path(run_dir) / "operational.npz") as d:
        arrays |= {f"operational_{name}": d[name] for name in FLIGHT_ARRAYS}
    return arrays


def without_timings(flight: dict) -> dict:
    """The operational summary less its wall-clock time (the only entry that varies)."""
    return {k: v for k, v in flight.items() if k != "seconds"}


def golden_numbers(run_dir: Path) -> dict:
    """The pinned numbers of a finished run directory (no timings, paths or provenance)."""
    s = json.loads((Path(run_dir) / "summary.json").read_text())
    assert s["complete"] is True
    digests, shapes = array_digests(Path(run_dir) / "q_tables.npz")
    flight_digests, _ = array_digests(Path(run_dir) / "operational.npz")
    single = s["single_resolution"]
    return {
        "seeds": s["seeds"],
        "levels": [{k: lvl.get(k) for k in LEVEL_KEYS} for lvl in s["levels"]],
        "composite_success": s["composite_success"],
        "optimal_policy": s["optimal_policy"],
        "multiresolution": {k: s["multiresolution"][k] for k in ("states", "state_action_pairs")},
        "single_resolution": {k: single.get(k) for k in SINGLE_KEYS},
        "operational": without_timings(s["operational"]),
        "success_counts": success_counts(run_dir, s),
        "operational_sha256": flight_digests,
        "array_shapes": shapes,
        "array_sha256": digests,
    }


def counts(rates, runs: int, where: str) -> list:
    """Success rates as the exact counts of runs they are (each k / runs, stored in float32)."""
    x = np.asarray(rates, np.float64) * runs
    k = np.rint(x)
    assert np.all(np.abs(x - k) < 1e-3), f"{where}: not a count of {runs} runs"
    return k.astype(np.int64).tolist()


def success_counts(run_dir: Path, s: dict) -> dict[str, list]:
    """Every Monte Carlo success as a count: each snapshot of each level and of the baseline
    (of `evaluation.runs` runs) per seed, the composite agent's and the flights' per seed."""
    runs, op = s["config"]["evaluation"]["runs"], s["operational"]
    with np.load(Path(run_dir) / "q_tables.npz") as d:
        out = {name: counts(d[name], runs, name) for name in sorted(d.files)
               if name.endswith("_success")}
    return out | {
        "composite": counts(s["composite_success"]["per_seed"], runs, "composite"),
        "flights": counts(op["success"]["per_seed"], op["runs_per_seed"], "flights"),
        "flights_agent": counts(op["agent_success"]["per_seed"], op["runs_per_seed"],
                                "flights_agent")}


def differences(got, want, path: str = "") -> list[str]:
    """Where pinned numbers differ beyond the stated tolerances (empty: they agree)."""
    if isinstance(want, dict) and isinstance(got, dict):
        if got.keys() != want.keys():
            return [f"{path}: keys {sorted(got)} != {sorted(want)}"]
        return [d for k in want for d in differences(got[k], want[k], f"{path}.{k}".lstrip("."))]
    if isinstance(want, list) and isinstance(got, list):
        if len(got) != len(want):
            return [f"{path}: length {len(got)} != {len(want)}"]
        return [d for i, (g, w) in enumerate(zip(got, want, strict=True))
                for d in differences(g, w, f"{path}[{i}]")]
    if not isinstance(want, float) or re.sub(r"\[\d+\]", "", path) in EXACT_FLOATS:
        return [] if got == want and type(got) is type(want) else [f"{path}: {got!r} != {want!r}"]
    if isinstance(got, float) and math.isclose(got, want, rel_tol=RTOL, abs_tol=ATOL):
        return []
    return [f"{path}: {got!r} != {want!r} (beyond {RTOL:g} relative)"]


# The pinned numbers, compared by `differences`; the rest of the golden file is array digests.
NUMBERS = ("seeds", "levels", "composite_success", "optimal_policy", "multiresolution",
           "single_resolution", "operational", "success_counts")


def check_golden(run_dir: Path, golden_dir: Path = GOLDEN_DIR) -> None:
    """Assert a run reproduces its pins: exact where the computation is, else within tolerance."""
    golden, golden_arrays = paths(golden_dir)
    expected, got = json.loads(golden.read_text()), golden_numbers(run_dir)
    assert got.keys() == expected.keys()
    assert got["array_shapes"] == expected["array_shapes"]
    for key in NUMBERS:  # one key at a time, so a failure names what moved
        moved = differences(got[key], expected[key], key)
        assert moved == [], f"{key}: {moved[:10]}"
    exact = [n for n, dtype in array_dtypes(run_dir).items() if dtype.kind in "biu"]
    moved = [n for n in exact if got["array_sha256"][n] != expected["array_sha256"][n]]
    assert moved == [], f"integer or boolean arrays moved: {moved}"
    with np.load(golden_arrays) as pins:
        arrays = pinned_arrays(run_dir)
        assert sorted(arrays) == sorted(pins.files)
        for name in sorted(pins.files):
            a, ref = arrays[name], pins[name]
            assert a.shape == ref.shape and a.dtype == ref.dtype, name
            if name.endswith("_q"):
                dq = float(np.max(np.abs(a.astype(np.float64) - ref)))
                assert dq <= Q_ATOL, f"{name} moved by {dq:g} > {Q_ATOL:g}"
            else:
                np.testing.assert_allclose(a, ref, rtol=RTOL, atol=ATOL, err_msg=name)


def array_dtypes(run_dir: Path) -> dict[str, np.dtype]:
    """The dtype of every array of a run's q_tables.npz but its config."""
    with np.load(Path(run_dir) / "q_tables.npz") as d:
        return {name: d[name].dtype for name in sorted(d.files) if name != "config_json"}


def check_exact(run_dir: Path, golden_dir: Path = GOLDEN_DIR) -> None:
    """Assert a run reproduces its pins bit for bit (pins made on this machine)."""
    golden, golden_arrays = paths(golden_dir)
    expected, got = json.loads(golden.read_text()), golden_numbers(run_dir)
    for key in expected:  # one key at a time, so a failure names what moved
        assert got[key] == expected[key], key
    assert got.keys() == expected.keys()
    with np.load(golden_arrays) as pins:
        arrays = pinned_arrays(run_dir)
        assert sorted(arrays) == sorted(pins.files)
        for name in pins.files:
            assert arrays[name].tobytes() == pins[name].tobytes(), name


def write_golden(run_dir: Path, golden_dir: Path = GOLDEN_DIR) -> None:
    """Pin a finished default run: both files in `golden_dir`."""
    golden, golden_arrays = paths(golden_dir)
    golden_dir.mkdir(parents=True, exist_ok=True)
    golden.write_text(json.dumps(golden_numbers(run_dir), indent=1) + "\n")
    np.savez_compressed(golden_arrays, **pinned_arrays(run_dir))


@pytest.fixture(scope="module")
def default_run(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("golden") / "run"
    cache = os.environ.get("MULTIRES_Q_GOLDEN_PANEL_CACHE") or tmp_path_factory.mktemp("panel")
    cmd = [sys.executable, str(ROOT / "experiments" / "run.py"), "progress=false",
           f"hydra.run.dir={run_dir}", f"panel.cache_dir={cache}"]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return run_dir


@pytest.mark.slow
def test_the_default_run_reproduces_its_pinned_numbers_and_q_tables(default_run):
    check_golden(default_run)


def _nudged_copy(run_dir: Path, tmp_path: Path, change) -> Path:
    """A copy of a run's summary and arrays, with `change(summary, q_tables, flights)` applied."""
    copy = tmp_path / "nudged"
    copy.mkdir()
    summary = json.loads((run_dir / "summary.json").read_text())
    with np.load(run_dir / "q_tables.npz") as d:
        q = {k: d[k] for k in d.files}
    with np.load(run_dir / "operational.npz") as d:
        flights = {k: d[k] for k in d.files}
    change(summary, q, flights)
    (copy / "summary.json").write_text(json.dumps(summary))
    np.savez(copy / "q_tables.npz", **q)
    np.savez(copy / "operational.npz", **flights)
    return copy


def _one_ulp_noise(summary, q, flights):
    """What another CPU does: the floats move in their last bits, no count moves."""
    for name in [n for n in q if n.endswith("_q")]:
        q[name] = np.nextafter(q[name], np.float32(1))
    flights["cl"] = flights["cl"] * (1 + 1e-15)
    op = summary["operational"]
    op["overshoot"]["mean"] *= 1 + 1e-13
    op["cl_table_vs_panel"]["max_abs"] *= 1 + 1e-12


@pytest.mark.slow
@pytest.mark.parametrize("change, moved", [
    (_one_ulp_noise, None),
    (lambda s, q, f: s["levels"][1].update(states=s["levels"][1]["states"] + 1), "levels"),
    (lambda s, q, f: q.update(level2_q=q["level2_q"] + np.float32(1e-5)), "level2_q"),
    (lambda s, q, f: q["level3_success"].__setitem__((2, 7), q["level3_success"][2, 7] - 0.002),
     "level3_success"),
    (lambda s, q, f: s["operational"]["overshoot"].update(
        mean=s["operational"]["overshoot"]["mean"] * (1 + 1e-6)), "operational"),
    (lambda s, q, f: f.update(x=f["x"] + 1e-6), "operational_x"),
    (lambda s, q, f: q["level1_up"].__setitem__(3, q["level1_up"][3] + 1), "integer"),
], ids=["float_noise_passes", "a_count", "a_q_table", "one_success_run", "a_flight_statistic",
        "a_flight", "a_map"])
def test_the_tolerant_check_passes_float_noise_and_fails_on_what_a_change_moves(
        default_run, tmp_path, change, moved):
    """The cross-machine check can fail: each thing a real change moves is caught, while the
    last-bit noise another CPU makes is not (the numbers of a copy of the run, nudged)."""
    nudged = _nudged_copy(default_run, tmp_path, change)
    if moved is None:
        check_golden(nudged)
        with pytest.raises(AssertionError):
            check_exact(nudged)
    else:
        with pytest.raises(AssertionError, match=moved):
            check_golden(nudged)


@pytest.mark.slow
def test_the_default_hierarchy_flies_into_the_final_band_wherever_the_monte_carlo_succeeds(
        default_run):
    """The default run's own agent (seed 0 of its tables): flights of the composite agent
    succeed exactly where the Monte Carlo at epsilon = 0 does (same keys, same runs), each such
    flight settles in the final band, and the table c_l agrees with the panel solver within
    operational.cl_tolerance (1e-4) along the run's flights."""
    import jax.numpy as jnp

    from multires_q.discretization import crosslevel
    from multires_q.experiment import flights
    from multires_q.learning import composite
    from multires_q.learning.level_env import level_tables
    from multires_q.settings import adapter, schema
    from multires_q.settings.plant_table import goal_table

    summary = json.loads((default_run / "summary.json").read_text())
    s = summary["operational"]
    cfg = schema.Config()
    cfg.panel.cache_dir = summary["config"]["panel"]["cache_dir"]  # the run's own tables
    cfg.progress = False
    assert s["cl_table_vs_panel"]["max_abs"] <= cfg.operational.cl_tolerance == 1e-4
    assert s["cl_table_vs_panel"]["points"] == cfg.operational.cl_check_points
    assert (default_run / "operational.png").is_file()

    levels = adapter.build_levels(cfg, goal_table(cfg))
    maps = crosslevel.level_maps(levels)
    with np.load(default_run / "q_tables.npz") as d:
        qs = [jnp.asarray(d[f"level{lv.level}_q"][:1]) for lv in levels]  # seed 0
    level_params = [adapter.env_params(lv.grid, cfg) for lv in levels]
    f, keys = flights.fly_run(cfg, [0], levels, maps, qs, level_params)
    rate = composite.composite_success(
        keys, [level_tables(lv) for lv in levels], qs, maps.up, maps.down, level_params,
        runs=cfg.operational.starts, random_action_prob=0.0)
    agent = np.asarray(f.final.success)
    np.testing.assert_array_equal(agent.mean(axis=1), np.asarray(rate))
    assert agent.mean() > 0.95
    assert np.all(f.settled[agent])
    # The run's summary came from the same flights, bit for bit (seed 0 of its seeds).
    assert s["success"]["per_seed"][0] == float(f.settled.mean(axis=1)[0])


def main(argv: list[str] | None = None) -> int:
    """`--pin RUN_DIR`, `--exact RUN_DIR`, or RUN_DIR (the cross-machine check)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n", 1)[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", type=Path, help="a finished default run's directory")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--pin", action="store_true", help="write its numbers as the pins")
    mode.add_argument("--exact", action="store_true", help="compare bit for bit")
    p.add_argument("--golden", type=Path, default=GOLDEN_DIR,
                   help=f"the pins' directory (default {GOLDEN_DIR.relative_to(ROOT)})")
    args = p.parse_args(argv)
    if args.pin:
        write_golden(args.run_dir, args.golden)
        print(f"pinned {args.run_dir} in {args.golden}")
        return 0
    (check_exact if args.exact else check_golden)(args.run_dir, args.golden)
    print(f"{args.run_dir}: {'bit-identical to' if args.exact else 'agrees with'} {args.golden}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
