"""The default run's numbers, pinned: `python experiments/run.py` must reproduce them bit for bit.

`tests/golden/default_run.json` holds what the default config (the paper's numerical example,
seeds 0-4) produced: per-level counts, boxes, success curves and transitions, the composite
agent, the optimal-policy ceiling, the single-resolution baseline, the operational stage's
summary (without its timing), and a sha256 digest of every array in `q_tables.npz` (final Q,
snapshots, success arrays, regions, pseudo-goals, maps) and `operational.npz` (the plotted
flights). Beside the digests, `tests/golden/default_run_q.npz` keeps the final Q tables
themselves (compressed), so a digest that moves also shows by how much (max |dQ| <= 1e-6).
A refactoring must leave all of it unchanged; a change that moves a number on purpose updates
both files in the same commit and says which numbers moved and why:

    python experiments/run.py progress=false hydra.run.dir=/tmp/golden
    python tests/test_golden.py /tmp/golden      # rewrites both files in tests/golden/

The run uses a fresh panel cache (the c_l tables are part of what is pinned), unless
`MULTIRES_Q_GOLDEN_PANEL_CACHE` names a directory to reuse (for quick local reruns).
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "golden" / "default_run.json"
GOLDEN_Q = ROOT / "tests" / "golden" / "default_run_q.npz"
Q_TOLERANCE = 1e-6  # max |dQ| of any final Q table against the reference arrays
LEVEL_KEYS = ("level", "spacing", "lower", "upper", "goal_band", "states", "state_action_pairs",
              "pseudo_goals", "step_cap", "success_curve", "episodes_to_98", "env_steps",
              "env_steps_curve", "optimal_policy_success")
SINGLE_KEYS = ("states", "state_action_pairs", "trained", "episodes", "success_curve",
               "episodes_to_98", "env_steps", "env_steps_curve", "num_envs", "eps_decay_episodes")


def array_digests(path: Path) -> tuple[dict, dict]:
    """(sha256 of every array in an .npz but its config, their shapes), by name."""
    with np.load(path) as d:
        names = [name for name in sorted(d.files) if name != "config_json"]
        digests = {name: hashlib.sha256(np.ascontiguousarray(d[name]).tobytes()).hexdigest()
                   for name in names}
        shapes = {name: list(d[name].shape) for name in names}
    return digests, shapes


def final_q_tables(run_dir: Path) -> dict[str, np.ndarray]:
    """The final Q table of every level and of the single-resolution baseline, by name."""
    with np.load(Path(run_dir) / "q_tables.npz") as d:
        return {name: d[name] for name in sorted(d.files) if name.endswith("_q")}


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
        "operational_sha256": flight_digests,
        "array_shapes": shapes,
        "array_sha256": digests,
    }


def q_differences(run_dir: Path, reference: Path = GOLDEN_Q) -> dict[str, float]:
    """max |dQ| of each final Q table of a run against the reference arrays (inf: shape moved)."""
    got = final_q_tables(run_dir)
    with np.load(reference) as ref:
        assert sorted(ref.files) == sorted(got), (sorted(ref.files), sorted(got))
        return {name: (float(np.max(np.abs(got[name].astype(np.float64) - ref[name])))
                       if got[name].shape == ref[name].shape else float("inf"))
                for name in sorted(got)}


def check_golden(run_dir: Path) -> None:
    """Assert a run directory reproduces every pinned number, digest and Q table."""
    expected = json.loads(GOLDEN.read_text())
    got = golden_numbers(run_dir)
    # The size first: a digest that moved is then reported with how far its table moved.
    moved = {name: dq for name, dq in q_differences(run_dir).items() if dq > Q_TOLERANCE}
    assert not moved, f"final Q tables moved by more than {Q_TOLERANCE}: {moved}"
    for key in expected:  # one key at a time, so a failure names what moved
        assert got[key] == expected[key], key
    assert got.keys() == expected.keys()


def write_golden(run_dir: Path) -> None:
    """Rewrite both golden files from a finished default run."""
    GOLDEN.parent.mkdir(parents=True, exist_ok=True)
    GOLDEN.write_text(json.dumps(golden_numbers(run_dir), indent=1) + "\n")
    np.savez_compressed(GOLDEN_Q, **final_q_tables(run_dir))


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


if __name__ == "__main__":
    write_golden(Path(sys.argv[1]))
    print(f"wrote {GOLDEN} and {GOLDEN_Q}")
