"""Size limits: a run that cannot fit stops at once with one line, before any work is written."""

from __future__ import annotations

import math
import types
from pathlib import Path

import numpy as np
import pytest
from test_run import run_main

from multires_q.core.errors import ConfigError, SizeLimitError
from multires_q.discretization import hierarchy
from multires_q.discretization.grid import GridLevel, distinct_vertices, min_spacing, states_bound
from multires_q.drivers import ceiling
from multires_q.reporting import aggregate
from multires_q.settings import adapter, limits, schema, validation

HYDRA_FILES = {".hydra", "run.log"}  # what Hydra itself writes into a run directory


def _cl(points):
    """A smooth stand-in for the panel table: c_l rises with camber and a little with thickness."""
    t, m = points[:, 0], points[:, 1]
    return 0.12 * m * (1 + 0.0085 * t)


def test_states_bound_is_eq_10_when_the_spacing_divides_the_box():
    # 401 x 251 vertices: the paper's single-resolution grid (Table IV).
    assert states_bound((10, 0), (18, 5), (0.02, 0.02)) == 100651 == GridLevel(
        (10, 0), (18, 5), (0.02, 0.02)).n_vertices
    # 8 / 3 = 2.67 steps: a refined box can reach past its parent by less than one step: 3 + 1.
    assert states_bound((10,), (18,), (3.0,)) == 4


def test_every_level_is_checked_exactly_and_the_next_one_bounded_before_its_cl_table():
    calls, evaluated = [], []

    def check(size):
        calls.append((size.level, size.exact, size.states, len(evaluated)))

    def cl(points):
        evaluated.append(len(points))
        return _cl(points)

    levels = hierarchy.build_hierarchy((10, 0), (18, 5), 0.5, 0.2, 3, 0.2, cl_fn=cl,
                                      check_size=check)
    assert [(j, exact) for j, exact, _, _ in calls] == [
        (1, True), (2, False), (2, True), (3, False), (3, True)]
    # Level j's exact count and level j+1's bound come before level j's c_l table (j tables
    # evaluated so far = j - 1).
    assert [done for _, _, _, done in calls] == [0, 0, 1, 1, 2]
    exact = {j: n for j, e, n, _ in calls if e}
    bound = {j: n for j, e, n, _ in calls if not e}
    assert exact == {lv.level: lv.n_states for lv in levels}
    assert all(bound[j] >= exact[j] for j in bound)
    # Level 3's bound is level 2's box at h^3 (Eqs. 2-11): (L/h + 1) per axis.
    g2 = levels[1].grid
    assert bound[3] == math.prod(round((hi - lo) / 0.02) + 1
                                 for lo, hi in zip(g2.lower, g2.upper, strict=True))


def test_memory_estimate_counts_q_tables_seeds_and_snapshots_exactly():
    cfg = schema.Config()
    cfg.baseline.enabled = False
    est = limits.estimate_memory(cfg, {1: 1000}, None)
    # 5 seeds x 1000 states x 4 actions x float32, x (learner state + host copy + one call of
    # 5 snapshots); 25 kept snapshots twice (device list, concatenation).
    row = 5 * 1000 * 4 * 4
    assert est["q_tables"] * limits.GIB == pytest.approx(row * 7)
    assert est["snapshots"] * limits.GIB == pytest.approx(row * 25 * 2)
    cfg.agent.snapshot_max_states = 999  # a level this big keeps its final Q only
    assert limits.estimate_memory(cfg, {1: 1000}, None)["snapshots"] == 0
    assert est["total"] == pytest.approx(sum(v for k, v in est.items() if k != "total"))


def test_memory_limit_defaults_to_a_fraction_of_the_available_memory():
    cfg = schema.Config()
    assert limits.memory_limit(cfg, available_gib=20.0).gib == pytest.approx(15.0)
    assert 0 < limits.available_memory_gib() < 1e5
    cfg.limits.max_memory_gib = 3.5
    assert limits.memory_limit(cfg, available_gib=20.0) == (3.5, "limits.max_memory_gib")


def test_spacing_below_float64_resolution_is_an_error_naming_the_level_and_the_override():
    cfg = schema.Config()
    cfg.discretization.M = 100
    with pytest.raises(SizeLimitError) as err:
        limits.check_start(cfg, available_gib=20.0)
    msg = str(err.value)
    assert "level 11 of 100" in msg and "float64" in msg and "discretization.M<=10" in msg
    assert "\n" not in msg
    cfg.discretization.M = 10  # the last level still resolved: h^10 = 2.56e-7 >= 1.6e-7
    limits.check_resolution(cfg)


def test_the_float64_floor_still_indexes_a_grid_exactly():
    h = min_spacing((10,), (18,))[0]
    assert 1e-7 < h < 1e-6
    coarse = GridLevel((17.0,), (17.0 + 500 * h,), (5 * h,))
    fine = GridLevel((17.0 + 100 * h,), (17.0 + 200 * h,), (h,))
    k = np.arange(fine.n_vertices)
    assert np.array_equal(fine.index(fine.coords(k), snap="exact"), k)
    assert len(distinct_vertices([coarse, fine])) == 101 + 101 - 21


def test_a_level_over_the_states_limit_names_the_level_the_count_and_the_override():
    cfg = schema.Config()
    cfg.limits.max_states_per_level = 100_000
    guard = limits.SizeGuard(cfg, available_gib=20.0)
    with pytest.raises(SizeLimitError) as err:
        guard(hierarchy.LevelSize(3, (0.02, 0.02), 100_651, False, (10.0, 0.0), (18.0, 5.0)))
    msg = str(err.value)
    for part in ("level 3 of 3", "h = 0.02, 0.02", "at most 100,651 states", "GiB",
                 "limits.max_states_per_level=100,000", "limits.max_states_per_level=N"):
        assert part in msg, part


def test_a_refined_level_over_the_limit_names_area_cap_when_its_goal_set_crosses_the_box():
    cfg = schema.Config()
    cfg.limits.max_states_per_level = 1000
    guard = limits.SizeGuard(cfg, available_gib=20.0)
    guard(hierarchy.LevelSize(1, (0.5, 0.5), 187, True, (10.0, 0.0), (18.0, 5.0)))
    with pytest.raises(SizeLimitError, match="level 1's goal set may cross its box") as err:
        guard(hierarchy.LevelSize(2, (0.1, 0.1), 4131, False, (10.0, 0.0), (18.0, 5.0)))
    assert "discretization.area_cap=N" in str(err.value)
    with pytest.raises(SizeLimitError, match="level 1's goal set crosses its box"):
        guard(hierarchy.LevelSize(2, (0.1, 0.1), 4131, True, (10.0, 0.0), (18.0, 5.0)))
    with pytest.raises(SizeLimitError) as err:  # a patch of the box: the band shrank it
        guard(hierarchy.LevelSize(2, (0.01, 0.01), 10_201, True, (12.0, 1.0), (13.0, 2.0)))
    assert "area_cap" not in str(err.value)
    cfg.discretization.area_cap = 900  # capped already: the cap is not the advice
    with pytest.raises(SizeLimitError) as err:
        limits.SizeGuard(cfg, available_gib=20.0)(
            hierarchy.LevelSize(2, (0.1, 0.1), 4131, False, (10.0, 0.0), (18.0, 5.0)))
    assert "area_cap" not in str(err.value)


def test_skipped_baseline_and_ceiling_say_why_with_their_size_and_limit(monkeypatch):
    cfg = schema.Config()
    cfg.baseline.max_states = 100_000
    levels = [types.SimpleNamespace(grid=GridLevel((10, 0), (18, 5), (0.02, 0.02)),
                                    n_states=100_651)]
    assert adapter.baseline_skip_reason(cfg, levels) == {
        "reason": "states > baseline.max_states", "states": 100_651, "limit": 100_000}
    cfg.baseline.max_states = 100_651
    assert adapter.baseline_skip_reason(cfg, levels) is None
    monkeypatch.setattr(ceiling, "CEILING_MAX_STATES", 100_000)
    opt = ceiling.optimal_policy_success(levels, None, None, None, gamma=0.9, q_dtype="float32",
                                         runs=10, random_action_prob=0.05, seed=0)
    assert opt["skipped"]["states"] == 100_651 and opt["skipped"]["limit"] == 100_000
    data = {"single_resolution": {"skipped": {"reason": "states > baseline.max_states",
                                              "states": 1_002_001, "limit": 250_000}},
            "optimal_policy": opt}
    text = aggregate.skipped_text(data)
    assert text.startswith("baseline: 1,002,001 states > 250,000 (states > baseline.max_states)")
    assert "ceiling: 100,651 states > 100,000" in text
    assert aggregate.skipped_text({"optimal_policy": {"runs": 1}}) is None


def test_bad_limits_are_config_errors():
    cfg = schema.Config()
    cfg.limits.memory_fraction = 1.5
    with pytest.raises(ConfigError, match="limits.memory_fraction"):
        validation.validate(cfg)


def _assert_fails_fast(tmp_path: Path, panel_cache, *overrides: str) -> str:
    """Run the CLI; assert one error line, exit 2, and only Hydra's files in the run dir."""
    run_dir = tmp_path / "run"
    proc = run_main(run_dir, *overrides, cache_dir=panel_cache, check=False)
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("multires_q: error:")]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert {p.name for p in run_dir.iterdir()} <= HYDRA_FILES
    return lines[0]


def test_cli_m_100_fails_at_once_on_float64_resolution(tmp_path, panel_cache):
    line = _assert_fails_fast(tmp_path, panel_cache, "experiment=paper",
                              "discretization.M=100")
    assert "level 11 of 100" in line and "float64 lattice resolution" in line
    assert "discretization.M<=10" in line and "states" in line and "GiB" in line


def test_cli_gf_001_m_4_fails_on_level_3_before_level_2_is_solved(tmp_path, panel_cache):
    line = _assert_fails_fast(tmp_path, panel_cache, "experiment=paper",
                              "discretization.g_f=0.01", "discretization.M=4")
    assert "level 3 of 4 (h = 5e-05, 5e-05): at most" in line
    assert "level 2's box" in line and "limits.max_states_per_level=20,000,000" in line


def _in_process_error(tmp_path: Path, capsys, *overrides: str) -> str:
    """The smoke config through the CLI's entry function, in this process (no start-up cost)."""
    from hydra import compose, initialize_config_dir

    from multires_q.experiment.cli import run_from_dictconfig

    schema.register_configs()
    configs = Path(__file__).resolve().parents[1] / "configs"
    with initialize_config_dir(config_dir=str(configs), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["experiment=smoke", *overrides])
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    with pytest.raises(SystemExit) as stop:
        run_from_dictconfig(cfg, run_dir)
    assert stop.value.code == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("multires_q: error:")]
    assert len(lines) == 1, err
    assert list(run_dir.iterdir()) == []  # nothing written
    return lines[0]


def test_smoke_one_state_over_its_states_limit_fails(tmp_path, capsys):
    # The smoke run's largest grids hold 357 states (level 2's bound, the baseline); at 356
    # the run stops before any panel solve. tests/test_run.py runs it at exactly 357.
    line = _in_process_error(tmp_path, capsys, "limits.max_states_per_level=356")
    assert "level 2 of 2 (h = 0.5, 0.25): at most 357 states" in line


def test_smoke_just_over_its_memory_limit_fails_naming_the_override(tmp_path, capsys):
    # Its estimate is 0.8502 GiB; tests/test_run.py runs it at 0.851.
    line = _in_process_error(tmp_path, capsys, "limits.max_memory_gib=0.85")
    assert "estimated memory 0.8502 GiB (runtime 0.85," in line
    assert "over the memory limit 0.85 GiB (limits.max_memory_gib)" in line
    assert "limits.max_memory_gib=GIB" in line


def test_a_goal_sequence_over_its_states_limit_fails_before_any_work(tmp_path, capsys):
    # experiment=paper_sequence checks every goal's hierarchy as the single-goal run does.
    line = _in_process_error(tmp_path, capsys, "operational.goals=[0.2,0.4]",
                             "operational.dwell_s=[10.0,10.0]", "limits.max_states_per_level=356")
    assert "level 2 of 2 (h = 0.5, 0.25): at most 357 states" in line


def test_a_dqn_over_its_states_limit_fails_before_any_work(tmp_path, capsys):
    # learner=dqn reads the whole domain's c_l table at h^M: the smoke config's is
    # [10, 18] x [0, 5] at (0.5, 0.25), 17 x 21 = 357 states.
    line = _in_process_error(tmp_path, capsys, "learner=dqn",
                             "limits.max_states_per_level=356")
    assert line.startswith("multires_q: error: DQN's c_l table ("
                           "dqn.cl_source=table, h = 0.5, 0.25 over [10, 18] x [0, 5]): "
                           "357 states, estimated memory")
    assert "over limits.max_states_per_level=356" in line and "dqn.cl_source=solver" in line
    assert not any((tmp_path / "run").iterdir())  # nothing was written
    (tmp_path / "run").rmdir()
    line = _in_process_error(tmp_path, capsys, "learner=dqn", "limits.max_memory_gib=1e-6")
    assert "over the memory limit 1e-06 GiB (limits.max_memory_gib)" in line
