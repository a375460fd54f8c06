"""Three and four morphing dimensions: the experiment configs, the N-D outputs."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import MC_STANDARD_ERRORS
from hydra import compose, initialize_config_dir

from multires_q.core.errors import ConfigError
from multires_q.discretization.area import make_cost, patch_states
from multires_q.discretization.hierarchy import build_hierarchy
from multires_q.reporting import outputs, plots
from multires_q.settings import adapter, schema, validation

ROOT = Path(__file__).resolve().parents[1]
schema.register_configs()


def _typed(*overrides: str) -> schema.Config:
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        return validation.from_dictconfig(compose(config_name="config",
                                                  overrides=list(overrides)))


@pytest.mark.parametrize(("name", "axes"), [
    ("three_dof", ["thickness", "camber", "camber_position"]),
    ("four_dof", ["thickness", "camber", "camber_position", "alpha_deg"])])
def test_the_experiment_configs_compose_into_capped_paper_schedules(name, axes):
    cfg = _typed(f"experiment={name}")
    d = cfg.discretization
    assert cfg.airfoil.axes == axes and len(d.h) == len(axes) and cfg.goal.value == 0.2
    assert adapter.level_bands(cfg) == pytest.approx([0.05, 0.01, 0.002])
    h_next = [x * d.g_f for x in d.h]
    assert d.area_cap >= patch_states(d.h, h_next) == round(2 / d.g_f + 1) ** len(axes)


@pytest.mark.parametrize(("override", "pattern"), [
    ("airfoil.axes=[thickness,camber,camber,alpha_deg]", r"must not repeat an axis"),
    ("airfoil.upper=[18.0,5.0,0.6,40.0]", r"alpha_deg must lie in \[-30, 30\].* 40\.0"),
    ("airfoil.lower=[10.0,0.0,0.0,-2.0]", r"camber_position .* must be in \(0, 1\)"),
    ("discretization.area_cap=10000", r"area_cap=10000 is smaller than one patch: .* 14641 "),
    ("discretization.area_cost=lift", r"area_cost must be one of .* got 'lift'"),
])
def test_bad_four_dimensional_input_fails_before_any_work_with_one_line(override, pattern):
    with pytest.raises(ConfigError, match=pattern) as info:
        _typed("experiment=four_dof", override)
    assert "\n" not in str(info.value)


def _cl_3d(p):
    """Synthetic 3-D lift (test_area's): c_l = 0.2 is a tilted sheet across the domain."""
    return 0.11 * p[:, 1] + 0.002 * (p[:, 0] - 10.0) + 0.05 * (p[:, 2] - 0.4) ** 2


def test_the_value_policy_slice_holds_exactly_the_final_levels_states_through_a_goal():
    levels = build_hierarchy((10, 0, 0.2), (18, 5, 0.6), (1.0, 0.5, 0.1), 0.5, 3, 0.2,
                             cl_fn=_cl_3d, cap=2000,
                             cost=make_cost("shape_distance", reference=(14, 2.5, 0.4)))
    lv = levels[-1]
    q = np.random.default_rng(0).random((lv.n_states, 6)).astype(np.float32)
    q0 = np.zeros_like(q)
    q0[:5] = q[:5]  # five rows never updated
    sl = outputs.value_policy_slice(lv, q, q0)
    pts = lv.coords()
    anchor = pts[np.flatnonzero(lv.pseudo_goals)]
    on = np.isclose(pts[:, 2], sl.fixed[2])
    assert sl.axes == (0, 1) and list(sl.fixed) == [2]
    assert np.any(np.isclose(anchor[:, 2], sl.fixed[2]))  # the slice passes through a goal
    assert np.isfinite(sl.value).sum() == on.sum()
    for s in np.flatnonzero(on):
        i = int(np.argmin(np.abs(sl.x - pts[s, 0])))
        j = int(np.argmin(np.abs(sl.y - pts[s, 1])))
        assert np.isclose(sl.x[i], pts[s, 0]) and np.isclose(sl.y[j], pts[s, 1])
        assert sl.value[i, j] == q[s].max() and sl.cl[i, j] == lv.cl[s]
        expected = (plots.POLICY_GOAL if lv.pseudo_goals[s] else
                    plots.POLICY_UNVISITED if s < 5 else int(q[s].argmax()))
        assert sl.policy[i, j] == expected
    assert np.any(sl.policy == plots.POLICY_GOAL)


@pytest.mark.slow  # the real levels' panel tables, cold: about 9 s (3-D) and 4 s (4-D)
@pytest.mark.parametrize("name", ["three_dof", "four_dof"])
def test_the_real_n_d_experiments_build_the_levels_their_benchmark_ran(name, panel_cache):
    """The full-size experiments' hierarchies, built without training, hold exactly the
    per-level states, pseudo-goals and boxes of their measured runs (benchmarks/ndim.json)."""
    from multires_q.discretization.grid import single_resolution_counts
    from multires_q.discretization.hierarchy import hierarchy_counts
    from multires_q.settings import adapter
    from multires_q.settings.plant_table import goal_table

    ran = json.loads((ROOT / "benchmarks" / "ndim.json").read_text())["experiments"][name]
    cfg = _typed(f"experiment={name}", f"panel.cache_dir={panel_cache}", "progress=false")
    levels = adapter.build_levels(cfg, goal_table(cfg))
    assert [lv.n_states for lv in levels] == [r["states"] for r in ran["levels"]]
    assert [int(lv.pseudo_goals.sum()) for lv in levels] == [r["pseudo_goals"]
                                                             for r in ran["levels"]]
    for lv, r in zip(levels, ran["levels"], strict=True):
        for key in ("lower", "upper", "spacing"):
            got = lv.grid.h if key == "spacing" else getattr(lv.grid, key)
            np.testing.assert_allclose(got, r[key], rtol=0, atol=1e-12)
    counts = hierarchy_counts(levels)
    assert (counts.states, counts.state_actions) == (ran["states"], ran["state_action_pairs"])
    single = single_resolution_counts(cfg.airfoil.lower, cfg.airfoil.upper, levels[-1].grid.h)
    assert single.states == ran["single_resolution_states_eq10"]


# The tiny runs train to their Q* ceiling (2,000 episodes a level; at 200 the 3-D composite
# was 0.81 and the 4-D 0.41 against ceilings of 0.985 and 0.945).
TINY_3D = ["experiment=three_dof", "progress=false", "num_seeds=2", "num_envs=4",
           "discretization.h=[2.0,1.0,0.1]", "discretization.g_f=0.5", "discretization.M=2",
           "discretization.area_cap=300", "agent.episodes_per_level=2000",
           "agent.record_every=1000", "evaluation.runs=64", "evaluation.ceiling_runs=200",
           "operational.enabled=false", "baseline.enabled=false"]


def assert_composite_at_its_ceiling(s: dict) -> None:
    """The learned composite success (seeds x evaluation.runs runs) and the Q* ceiling's
    (optimal_policy.runs runs, other keys) differ by at most MC_STANDARD_ERRORS = 4.5 standard
    errors of the difference of two independent estimates, both at the ceiling's p."""
    learned, ceiling = s["composite_success"], s["optimal_policy"]
    p = ceiling["composite"]["mean"]
    n_learned = len(learned["per_seed"]) * s["config"]["evaluation"]["runs"]
    se = math.sqrt(p * (1 - p) * (1 / n_learned + 1 / ceiling["runs"]))
    assert 0 < p < 1 and n_learned == 2 * 64 and ceiling["runs"] == 200
    assert abs(learned["mean"] - p) <= MC_STANDARD_ERRORS * se, (learned["mean"], p, se)


@pytest.fixture(scope="module")
def tiny_3d_run(tmp_path_factory, panel_cache):
    run_dir = tmp_path_factory.mktemp("three_dof") / "run"
    cmd = [sys.executable, str(ROOT / "experiments" / "run.py"), *TINY_3D,
           f"hydra.run.dir={run_dir}", f"panel.cache_dir={panel_cache}"]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, PYTHONHASHSEED="0"))
    assert proc.returncode == 0, proc.stderr[-4000:]
    return run_dir


def test_a_tiny_three_dimensional_run_writes_the_n_d_figures_and_not_the_2_d_ones(tiny_3d_run):
    for name in ("patches.png", "fig7_value_policy_slice.png", "fig6_success.png",
                 "table4.md", "q_tables.npz"):
        assert (tiny_3d_run / name).stat().st_size > 0, name
    for name in ("levels.png", "cl_map.png", "fig7_value_policy.png"):
        assert not (tiny_3d_run / name).exists(), name


def test_a_tiny_three_dimensional_run_counts_states_against_the_single_resolution_formula(
        tiny_3d_run):
    s = json.loads((tiny_3d_run / "summary.json").read_text())
    multi, single = s["multiresolution"], s["single_resolution"]
    # Eqs. 10-11 by hand: (8/1 + 1)(5/0.5 + 1)(0.4/0.05 + 1) vertices, 2N = 6 actions each.
    assert single["states"] == 9 * 11 * 9 and single["state_action_pairs"] == 6 * 9 * 11 * 9
    assert [lv["states"] for lv in s["levels"]][1] <= 300
    assert multi["state_action_pairs_fraction_of_single"] == pytest.approx(
        multi["state_action_pairs"] / single["state_action_pairs"])
    assert_composite_at_its_ceiling(s)  # measured: 0.969 against 0.985 (1.2 standard errors)
    assert all(len(lv["success_curve"]) == 2 for lv in s["levels"])
    md = (tiny_3d_run / "table4.md").read_text()
    assert "(paper)" not in md and "Single-resolution, by formula (Eqs. 10-11, 3-D)" in md
    frac = multi["state_action_pairs_fraction_of_single"]
    assert f"State-action pairs kept: {frac:.3g} of single resolution" in md
    assert math.isclose(frac, multi["fraction_of_single"])  # every state has 2N actions


@pytest.mark.slow
def test_a_tiny_four_dimensional_run_goes_through_the_pipeline(tmp_path, panel_cache):
    run_dir = tmp_path / "run"
    tiny = [o for o in TINY_3D if not o.startswith(("experiment=", "discretization."))]
    cmd = [sys.executable, str(ROOT / "experiments" / "run.py"), "experiment=four_dof", *tiny,
           "discretization.h=[4.0,1.0,0.2,1.0]", "discretization.g_f=0.5", "discretization.M=2",
           "discretization.area_cap=1000", f"hydra.run.dir={run_dir}",
           f"panel.cache_dir={panel_cache}"]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["complete"] and len(s["levels"]) == 2 and s["levels"][1]["states"] <= 1000
    # (8/2 + 1)(5/0.5 + 1)(0.4/0.1 + 1)(6/0.5 + 1) states at the finest spacing, 8 actions.
    assert s["single_resolution"]["states"] == 5 * 11 * 5 * 13
    assert_composite_at_its_ceiling(s)  # measured: 0.930 against 0.945 (0.6 standard errors)
    assert (run_dir / "patches.png").exists() and (run_dir / "fig7_value_policy_slice.png").exists()
