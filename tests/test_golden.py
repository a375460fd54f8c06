"""The default run's numbers, pinned: `python experiments/run.py` must reproduce them bit for bit.

`tests/golden/default_run.json` holds what the default config (the paper's numerical example,
seeds 0-4) produced: per-level counts, boxes, success curves and transitions, the composite
agent, the optimal-policy ceiling, the single-resolution baseline, and a sha256 digest of every
array in `q_tables.npz` (final Q, snapshots, success arrays, regions, pseudo-goals, maps).
A refactoring must leave all of it unchanged; a change that moves a number on purpose updates
the file in the same commit and says which numbers moved and why:

    python experiments/run.py progress=false hydra.run.dir=/tmp/golden
    python tests/test_golden.py /tmp/golden      # rewrites tests/golden/default_run.json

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
LEVEL_KEYS = ("level", "spacing", "lower", "upper", "goal_band", "states", "state_action_pairs",
              "pseudo_goals", "step_cap", "success_curve", "episodes_to_98", "env_steps",
              "env_steps_curve", "optimal_policy_success")
SINGLE_KEYS = ("states", "state_action_pairs", "trained", "episodes", "success_curve",
               "episodes_to_98", "env_steps", "env_steps_curve", "num_envs", "eps_decay_episodes")


def golden_numbers(run_dir: Path) -> dict:
    """The pinned numbers of a finished run directory (no timings, paths or provenance)."""
    s = json.loads((Path(run_dir) / "summary.json").read_text())
    assert s["complete"] is True
    with np.load(Path(run_dir) / "q_tables.npz") as d:
        digests = {name: hashlib.sha256(np.ascontiguousarray(d[name]).tobytes()).hexdigest()
                   for name in sorted(d.files) if name != "config_json"}
        shapes = {name: list(d[name].shape) for name in sorted(d.files) if name != "config_json"}
    single = s["single_resolution"]
    return {
        "seeds": s["seeds"],
        "levels": [{k: lvl.get(k) for k in LEVEL_KEYS} for lvl in s["levels"]],
        "composite_success": s["composite_success"],
        "optimal_policy": s["optimal_policy"],
        "multiresolution": {k: s["multiresolution"][k] for k in ("states", "state_action_pairs")},
        "single_resolution": {k: single.get(k) for k in SINGLE_KEYS},
        "array_shapes": shapes,
        "array_sha256": digests,
    }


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
    expected = json.loads(GOLDEN.read_text())
    got = golden_numbers(default_run)
    for key in expected:  # one key at a time, so a failure names what moved
        assert got[key] == expected[key], key
    assert got.keys() == expected.keys()


if __name__ == "__main__":
    GOLDEN.parent.mkdir(parents=True, exist_ok=True)
    GOLDEN.write_text(json.dumps(golden_numbers(Path(sys.argv[1])), indent=1) + "\n")
    print(f"wrote {GOLDEN}")
