"""End to end: `experiments/run.py` at a tiny size writes a summary and figures that make sense."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
TINY = ["experiment=smoke", "progress=false", "num_seeds=2", "evaluation.runs=64"]


def run_main(run_dir: Path, *overrides: str, cache_dir: Path, check=True):
    """Run the main job in a subprocess, as a user would."""
    cmd = [sys.executable, str(ROOT / "experiments" / "run.py"), *TINY, *overrides,
           f"hydra.run.dir={run_dir}", f"panel.cache_dir={cache_dir}"]
    env = dict(os.environ, PYTHONHASHSEED="0")
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600, env=env)
    if check and proc.returncode != 0:
        raise AssertionError(f"run.py failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return proc


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("panel_cache")


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory, cache_dir):
    run_dir = tmp_path_factory.mktemp("smoke") / "run"
    run_main(run_dir, cache_dir=cache_dir)
    return run_dir


def test_summary_has_the_documented_keys_and_sane_values(smoke_run):
    s = json.loads((smoke_run / "summary.json").read_text())
    assert s["complete"] is True
    for key in ("goal", "levels", "composite_success", "multiresolution", "single_resolution",
                "timings_s", "seeds", "config", "provenance"):
        assert key in s
    assert s["seeds"] == [0, 1]
    assert len(s["levels"]) == s["config"]["discretization"]["M"] == 2
    for lvl in s["levels"]:
        for key in ("level", "spacing", "lower", "upper", "goal_band", "states",
                    "state_action_pairs", "pseudo_goals", "success_curve", "episodes_to_98"):
            assert key in lvl
        assert lvl["state_action_pairs"] == 4 * lvl["states"]
        assert 0 < lvl["pseudo_goals"] < lvl["states"]
        curve = np.asarray(lvl["success_curve"])
        assert curve.shape == (2, 4)  # 200 episodes recorded every 100
        assert list(curve[:, 0]) == [100, 200]
        assert np.all((curve[:, 2] <= curve[:, 1]) & (curve[:, 1] <= curve[:, 3]))
        assert np.all((0 <= curve[:, 1:]) & (curve[:, 1:] <= 1))
    # The optimal-policy ceiling (Q* by value iteration, same Monte Carlo test) per level.
    opt = s["optimal_policy"]
    assert opt["runs"] == 10_000 and len(opt["levels"]) == 2
    assert [lvl["optimal_policy_success"] for lvl in s["levels"]] == opt["levels"]
    assert all(0.5 < x <= 1 for x in opt["levels"])
    assert opt["composite"]["lower"] <= opt["composite"]["mean"] <= opt["composite"]["upper"]
    # level 2 lies inside level 1, with half the spacing (g_f = 0.5)
    l1, l2 = s["levels"]
    assert l2["spacing"] == [0.5 * h for h in l1["spacing"]]
    assert all(a >= b for a, b in zip(l2["lower"], l1["lower"], strict=True))
    c = s["composite_success"]
    assert 0 <= c["lower"] <= c["mean"] <= c["upper"] <= 1
    assert s["single_resolution"]["trained"] is True
    assert s["single_resolution"]["states"] == 17 * 21  # h = (0.5, 0.25) over 8 x 5
    assert s["multiresolution"]["states"] <= l1["states"] + l2["states"]
    t = s["timings_s"]
    assert t["total"] >= t["learning"] > 0 and t["evaluation"] > 0


def test_figures_tables_and_q_tables_are_written(smoke_run):
    for name in ("fig6_success.png", "fig7_value_policy.png", "cl_map.png", "levels.png",
                 "table4.md", "table4.csv", "q_tables.npz", "cl_level1.csv"):
        path = smoke_run / name
        assert path.is_file() and path.stat().st_size > 0, name
    assert (smoke_run / "fig6_success.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with np.load(smoke_run / "q_tables.npz") as q:
        assert q["level1_q"].shape == (2, 99, 4)
        assert q["level1_snapshots"].shape == (2, 2, 99, 4)
        assert np.isfinite(q["level1_q"]).all()
        assert json.loads(str(q["config_json"]))["seed"] == 0
    assert "8,881" in (smoke_run / "table4.md").read_text()


def test_a_complete_job_is_skipped_when_run_again(smoke_run, cache_dir):
    proc = run_main(smoke_run, cache_dir=cache_dir)
    assert "skipping" in proc.stdout


def test_bad_input_gives_one_line_error_and_keeps_the_run_directory(smoke_run, cache_dir):
    before = (smoke_run / "summary.json").read_bytes()
    proc = run_main(smoke_run, "discretization.g_f=1.5", cache_dir=cache_dir, check=False)
    assert proc.returncode != 0
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("multires_q: error:")]
    assert len(lines) == 1 and "discretization.g_f" in lines[0] and "1.5" in lines[0]
    assert "Traceback" not in proc.stderr
    assert (smoke_run / "summary.json").read_bytes() == before
