"""Goal sequences: reachability before learning, and the experiment end to end at a tiny size."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from multires_q.core.errors import ConfigError
from multires_q.experiment import sequence
from multires_q.settings import schema, validation

ROOT = Path(__file__).resolve().parents[1]
# The smoke hierarchy (h = (1, 0.5), g_f = 0.5, M = 2), two of the three goals, short dwells.
TINY = ["experiment=paper_sequence", "progress=false", "discretization.h=[1.0,0.5]",
        "discretization.g_f=0.5", "discretization.M=2", "agent.episodes_per_level=200",
        "agent.record_every=100", "evaluation.runs=64", "num_seeds=2", "num_envs=8",
        "operational.starts=16", "operational.goals=[0.2,0.4]", "operational.dwell_s=[10.0,10.0]",
        "operational.cl_check_points=0"]


def linear_cl(p):
    return 0.115 * p[:, 1] + 0.002 * (p[:, 0] - 14.0)


def test_a_goal_outside_the_reachable_range_is_named_with_the_range():
    cfg = schema.Config()
    cfg.operational.goals = [0.2, 0.9, 0.1]
    with pytest.raises(ConfigError, match=r"operational.goals\[1\]=0.9 is outside the c_l range "
                                          r"\[-0.008, 0.583\]"):
        sequence.check_goals_reachable(cfg, linear_cl)
    cfg.operational.goals = [0.0, 0.583]
    assert sequence.check_goals_reachable(cfg, linear_cl) == pytest.approx((-0.008, 0.583))


def test_goal_config_changes_only_the_goal_and_drops_the_sequence():
    cfg = schema.Config()
    cfg.operational.goals, cfg.operational.dwell_s = [0.2, 0.4], [5.0, 6.0]
    g = sequence.goal_config(cfg, 0.4)
    assert g.goal.value == 0.4 and g.operational.goals is None and g.operational.dwell_s is None
    assert cfg.goal.value == 0.2 and cfg.operational.goals == [0.2, 0.4]  # not written back
    assert sequence.dwell_times(cfg) == [5.0, 6.0]


@pytest.mark.parametrize(("override", "setting"), [
    ("operational.dwell_s=[1.0]", "operational.dwell_s"),
    ("operational.goals=[]", "operational.goals"),
    ("learner=dqn", "operational.goals"),  # the sequence flies the hierarchy's agents
])
def test_bad_sequence_settings_are_config_errors_naming_the_setting(override, setting):
    from hydra import compose, initialize_config_dir

    schema.register_configs()
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["experiment=paper_sequence", override])
    with pytest.raises(ConfigError, match=setting.replace(".", r"\.")):
        validation.from_dictconfig(cfg)


def _run(tmp_path, panel_cache, *overrides):
    cmd = [sys.executable, str(ROOT / "experiments" / "run.py"), *TINY, *overrides,
           f"hydra.run.dir={tmp_path / 'run'}", f"panel.cache_dir={panel_cache}"]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)


@pytest.mark.slow  # a subprocess and a cold level-1 panel table (~15 s)
def test_an_unreachable_goal_fails_before_any_learning(tmp_path, panel_cache):
    proc = _run(tmp_path, panel_cache, "operational.goals=[0.2,1.5]")
    assert proc.returncode == 2
    line = [ln for ln in proc.stderr.splitlines() if ln.startswith("multires_q: error:")]
    assert len(line) == 1 and "operational.goals[1]=1.5" in line[0] and "c_l range" in line[0]
    assert not (tmp_path / "run" / "goal_1").exists()  # nothing was trained


@pytest.mark.slow
def test_the_goal_sequence_experiment_runs_end_to_end_at_a_tiny_size(tmp_path, panel_cache):
    proc = _run(tmp_path, panel_cache)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = tmp_path / "run"
    s = json.loads((run / "summary.json").read_text())
    assert s["complete"] and s["goals"] == [0.2, 0.4]
    lo, hi = s["reachable_cl"]
    assert lo <= 0.2 and hi >= 0.4
    seq = s["sequence"]
    assert [seg["goal"] for seg in seq["segments"]] == [0.2, 0.4]
    assert seq["runs_per_seed"] == 16
    settled = np.array([seg["success"]["per_seed"] for seg in seq["segments"]])  # [K, seeds]
    whole = np.array(seq["success"]["per_seed"])
    # Seed by seed, over the same 16 flights, whole-sequence success lies between the worst
    # segment's and the union bound sum_k settled_k - (K - 1).
    assert np.all(whole <= settled.min(axis=0) + 1e-12)
    assert np.all(whole >= settled.sum(axis=0) - (len(settled) - 1) - 1e-12)
    # And the tiny run does fly the sequence: measured 1.0 on both seeds (every segment 16/16,
    # composite Monte Carlo 0.97-0.98 at 5 % random actions); 12 of 16 flights is the floor.
    assert np.all(whole >= 0.75)
    for seg in seq["segments"]:
        t = seg["settling_time_s"]
        # A median settling time exists exactly where some flight of the segment settled.
        assert (t["median"] is None) == (max(seg["success"]["per_seed"]) == 0)
        if t["median"] is None:
            assert t["p90"] is None and t["max"] is None
        else:
            assert 0 < t["median"] <= t["p90"] <= t["max"] <= seg["dwell_s"]
    assert (run / "goal_sequence.png").is_file()
    with np.load(run / "goal_sequence.npz") as d:
        assert d["times"][-1] == pytest.approx(20.0)
        assert set(np.unique(d["goal"])) == {0.2, 0.4}
    for k in (1, 2):
        assert (run / f"goal_{k}" / "checkpoints" / "level_2.npz").is_file()
