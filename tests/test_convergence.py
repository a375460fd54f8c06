"""What a result says about itself: the convergence verdict against Q*, the exact bound, where
the agent ends against the refined optimum of the goal set, and timings that belong to the
process that spent them (a resume)."""

from __future__ import annotations

import json
import logging
import math

import numpy as np
import pytest

import multires_q
from multires_q.plants.function import FunctionPlant
from multires_q.reporting import convergence, run_summary


def circle(points: np.ndarray) -> np.ndarray:
    """(x^2 + y^2, the squared distance to (2, 1)): the goal set r^2 = 1 is the unit circle,
    on which the cost is least at (2, 1) / sqrt(5), where it is (sqrt(5) - 1)^2."""
    x, y = points.T
    return np.column_stack([x**2 + y**2, (x - 2) ** 2 + (y - 1) ** 2])


def corner(points: np.ndarray) -> np.ndarray:
    """x + y: the goal 1.9 +- 0.05 holds only the vertices next to the corner (1, 1)."""
    return points.sum(axis=1)


CIRCLE = FunctionPlant(circle, axes=[("x", -1.5, 1.5), ("y", -1.5, 1.5)],
                       outputs=["r2", "cost"], identity="test-circle-v1")
CORNER = FunctionPlant(corner, axes=[("x", 0, 1), ("y", 0, 1)], outputs=["s"],
                       identity="test-corner-v1")
FAST = {"evaluation.runs": 200, "evaluation.ceiling_runs": 2000, "panel.use_cache": False}


@pytest.fixture(scope="module")
def circle_run(tmp_path_factory):
    """The circle at h = 0.25 (13 x 13 vertices), 2 levels, 2 seeds, its optimum measured."""
    run_dir = tmp_path_factory.mktemp("circle")
    return multires_q.learn(CIRCLE, goal=1.0, band=0.15, h=0.25, g_f=0.5, M=2, seeds=2,
                            area_cost="cost", run_dir=run_dir,
                            **FAST, **{"evaluation.optimum": True})


# ---- the verdict, by hand -----------------------------------------------------------------------
def test_a_level_is_converged_within_the_margin_of_its_q_star_score_and_not_below_it():
    curve = [[100, 0.5, 0, 1], [200, 0.9, 0, 1]]
    assert convergence.verdict(0.95, 0.96, curve)["converged"] is True  # 0.01 below
    assert convergence.verdict(1.00, 0.99, curve)["converged"] is True  # above Q*'s score
    below = convergence.verdict(0.90, 0.95, curve)
    assert below["converged"] is False and below["basis"] == "optimal_policy"
    assert below["gap"] == pytest.approx(0.05)


def test_without_a_q_star_score_a_level_is_converged_when_its_curve_stops_rising():
    # 8 snapshots of 100 episodes: the last quarter is 700-800, the quarter before 500-600.
    flat = [[100 * k, m, 0, 1] for k, m in enumerate([.2, .5, .7, .8, .90, .91, .92, .91], 1)]
    assert convergence.rise(flat) == pytest.approx((0.92 + 0.91) / 2 - (0.90 + 0.91) / 2)
    assert convergence.verdict(0.91, None, flat) | {"rise": None} == {
        "success": 0.91, "optimal_policy_success": None, "gap": None, "rise": None,
        "basis": "plateau", "converged": True}
    rising = [[100, 0.2, 0, 1], [200, 0.5, 0, 1]]  # two snapshots: the last against the first
    assert convergence.rise(rising) == pytest.approx(0.3)
    assert convergence.verdict(0.5, None, rising)["converged"] is False
    assert convergence.verdict(0.5, None, rising[:1])["converged"] is None


def test_the_advice_names_episodes_or_the_spacing_and_cap_by_the_level_s_size():
    assert convergence.advice(1, 400, 5000).startswith("raise agent.episodes_per_level (now "
                                                       "5,000)")
    more_states = convergence.advice(2, 161_051, 20_000)
    assert more_states.startswith("shrink the level (161,051 states")
    assert "discretization.area_cap" in more_states and "agent.episodes_per_level" in more_states
    assert "area_cap" not in convergence.advice(1, 161_051, 20_000)  # level 1 has no cap


def test_an_unconverged_level_gets_one_line_with_its_scores_and_the_setting_to_raise():
    rows = [{"level": 1, "states": 187, "optimal_policy_success": 0.99,
             "success_curve": [[100, 0.5, 0, 1], [200, 0.98, 0, 1]]},
            {"level": 2, "states": 9000, "optimal_policy_success": 0.95,
             "success_curve": [[100, 0.2, 0, 1], [200, 0.4, 0, 1]]},
            {"level": 3, "states": 50, "optimal_policy_success": None,
             "success_curve": [[100, 0.2, 0, 1], [200, 0.6, 0, 1]]}]
    block = convergence.assess(rows, {"mean": 0.3}, {"composite": {"mean": 0.9}},
                               {"levels": [1.0, 0.96, 0.7], "composite": 0.91}, 200)
    assert [v["converged"] for v in block["levels"]] == [True, False, False]
    assert block["converged"] is False and block["composite"]["converged"] is False
    assert [v["max_success"] for v in block["levels"]] == [1.0, 0.96, 0.7]
    assert block["composite"]["max_success"] == 0.91
    assert convergence.warning_lines(block) == [
        "level 2 has not converged: success 0.400, more than 0.02 below its Q* policy's 0.950; "
        "shrink the level (9,000 states, more than its episodes) with discretization.area_cap "
        "or discretization.h, or raise agent.episodes_per_level (now 200)",
        "level 3 has not converged: success 0.600 still rising (+0.400 over the last quarter "
        "of its episodes; no Q* score); raise agent.episodes_per_level (now 200), or shrink the "
        "level (50 states) with discretization.area_cap or discretization.h"]


# ---- a run that has not converged, and one that has (whole runs: about 30 s each) -----------
@pytest.mark.slow
def test_a_run_with_too_few_episodes_says_so_in_one_warning_line_per_level(tmp_path, caplog):
    caplog.set_level(logging.WARNING, logger="multires_q")
    r = multires_q.learn(CORNER, goal=1.9, band=0.05, h=0.05, M=1, seeds=2, run_dir=tmp_path,
                         **FAST, **{"agent.episodes_per_level": 20, "agent.record_every": 10})
    (line,) = [rec.getMessage() for rec in caplog.records
               if rec.name == "multires_q" and rec.levelno == logging.WARNING]
    v = r.summary["convergence"]["levels"][0]
    assert r.converged == (False,) and r.summary["levels"][0]["converged"] is False
    assert r.summary["convergence"]["converged"] is False and v["basis"] == "optimal_policy"
    assert v["success"] < v["optimal_policy_success"] - convergence.MARGIN
    assert line == (f"level 1 has not converged: success {v['success']:.3f}, more than 0.02 "
                    f"below its Q* policy's {v['optimal_policy_success']:.3f}; shrink the level "
                    f"(441 states, more than its episodes) with discretization.h, or raise "
                    f"agent.episodes_per_level (now 20)")


@pytest.mark.slow
def test_a_converged_run_says_so_and_its_scores_sit_under_the_exact_bound(circle_run, caplog):
    r = circle_run
    assert r.converged == (True, True) and r.summary["convergence"]["converged"] is True
    assert [lv["converged"] for lv in r.summary["levels"]] == [True, True]
    bound = r.summary["max_success"]
    assert r.max_success == bound["composite"] and len(bound["levels"]) == 2
    runs = 2 * 200  # the composite test's runs, both seeds
    assert r.success <= r.max_success + 4.5 * math.sqrt(r.max_success * (1 - r.max_success)
                                                        / runs + 1e-12)
    assert r.optimal_policy_success == r.summary["optimal_policy"]["composite"]["mean"]
    with pytest.warns(DeprecationWarning, match="optimal_policy_success"):
        assert r.ceiling == r.optimal_policy_success


# ---- where the agent ends ---------------------------------------------------------------------
@pytest.mark.slow
def test_the_optimum_is_refined_on_the_goal_set_to_the_analytic_minimum(circle_run):
    opt = circle_run.optimum
    assert opt == circle_run.summary["optimum"] and opt["goal_output"] == "r2"
    refined, lattice = opt["refined"], opt["reference"]
    assert refined["accepted"] is True
    assert refined["minimum"] == pytest.approx((math.sqrt(5) - 1) ** 2, abs=1e-7)
    assert [refined["at"]["x"], refined["at"]["y"]] == pytest.approx(
        [2 / math.sqrt(5), 1 / math.sqrt(5)], abs=1e-5)
    assert abs(refined["goal_output"] - 1.0) <= 1e-3 * opt["goal_band"]
    m = np.array([lattice["at"]["x"], lattice["at"]["y"]])
    best = np.array([refined["at"]["x"], refined["at"]["y"]])
    for row in opt["seeds"]:
        ends = row["ends"]
        assert sum(e["count"] for e in ends) <= round(row["ended_at_goal"] * row["runs"])
        assert row["distinct_ends"] >= len(ends) > 0
        assert [e["count"] for e in ends] == sorted((e["count"] for e in ends), reverse=True)
        for e in ends:
            p = np.array([e["at"]["x"], e["at"]["y"]])
            r2, cost = circle(p[None])[0]
            assert (e["goal_output"], e["cost"]) == (r2, cost)
            assert abs(r2 - 1.0) <= opt["goal_band"]
            assert e["distance_to_lattice_minimum"] == float(np.linalg.norm(p - m))
            assert e["distance_to_refined_optimum"] == float(np.linalg.norm(p - best))
        assert row["mean_excess_refined"] == row["mean"] / refined["minimum"] - 1
        assert row["max_excess"] == row["max"] / lattice["minimum"] - 1


# ---- timings after a resume ---------------------------------------------------------------------
def test_a_resumed_level_s_seconds_belong_to_the_process_that_trained_it():
    from multires_q.drivers.training import LevelResult

    def result(learn_s, eval_s, resumed):
        z = np.zeros((1, 1))
        return LevelResult(z, None, np.zeros(1), z, 10, learn_s, eval_s, z, resumed=resumed)

    levels = [result(3.0, 1.0, True), result(5.0, 2.0, False)]
    base = result(7.0, 0.5, True)
    assert run_summary.timings(0.25, levels, base, 0.125) == {
        "panel": 0.25, "learning": 5.0, "evaluation": 2.125, "levels_learning": [None, 5.0],
        "levels_evaluation": [None, 2.0], "single_resolution_learning": None}
    assert run_summary.resumed_timings(levels, base) == {
        "from_checkpoint": ["level_1", "single_resolution"], "learning": 10.0,
        "evaluation": 1.5, "levels_learning": [3.0, None], "levels_evaluation": [1.0, None],
        "single_resolution_learning": 7.0}
    assert run_summary.resumed_timings(levels[1:], None) is None


@pytest.mark.slow
def test_a_rerun_from_checkpoints_reports_only_its_own_seconds(circle_run):
    first = circle_run.summary
    again = multires_q.learn(CIRCLE, goal=1.0, band=0.15, h=0.25, g_f=0.5, M=2, seeds=2,
                             area_cost="cost", run_dir=circle_run.run_dir,
                             **FAST, **{"evaluation.optimum": True}).summary
    t, resumed = again["timings_s"], again["timings_s_resumed"]
    assert first["timings_s_resumed"] is None
    assert t["levels_learning"] == t["levels_evaluation"] == [None, None]
    assert resumed["from_checkpoint"] == ["level_1", "level_2"]
    assert resumed["levels_learning"] == first["timings_s"]["levels_learning"]
    assert resumed["levels_evaluation"] == first["timings_s"]["levels_evaluation"]
    assert t["learning"] == 0 and t["evaluation"] <= t["total"]
    assert again["throughput"]["env_steps_per_s"] is None  # nothing trained here
    assert json.loads((circle_run.run_dir / "summary.json").read_text())["timings_s"] == t
    for key in ("composite_success", "optimal_policy", "max_success", "convergence", "levels"):
        assert again[key] == first[key], key  # the same numbers, bit for bit
