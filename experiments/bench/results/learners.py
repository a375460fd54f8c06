"""The four learners over 40 seeds on the default levels, each beside its ceiling.

Composite success with its t-interval over seeds, episodes to 98 % per level, and the
ceiling under the same test (Q* for q_learning/double_q, the best epsilon-soft table for
sarsa/expected_sarsa: Monte Carlo with the ceiling's 10,000 runs and exact), beside the best
success any policy has under the test; the figure benchmarks/learners.png.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from bench.helpers import common

# The learners (name -> Hydra overrides), measured on the default hierarchy.
LEARNERS = {
    "q_learning": (),
    "sarsa": ("agent.algorithm=sarsa",),
    "expected_sarsa": ("agent.algorithm=expected_sarsa",),
    "double_q": ("agent.algorithm=double_q",),
    "q_learning, gamma 0.99": ("agent.gamma=0.99",),
    "sarsa, gamma 0.99": ("agent.algorithm=sarsa", "agent.gamma=0.99"),
    "expected_sarsa, gamma 0.99": ("agent.algorithm=expected_sarsa", "agent.gamma=0.99"),
    # epsilon at the evaluation's 5 % for the last 2,000 episodes of each level
    "q_learning, gamma 0.99, eps held": ("agent.gamma=0.99", "agent.eps_hold_episodes=2000"),
    "sarsa, gamma 0.99, eps held": ("agent.algorithm=sarsa", "agent.gamma=0.99",
                                    "agent.eps_hold_episodes=2000"),
    "expected_sarsa, gamma 0.99, eps held": ("agent.algorithm=expected_sarsa", "agent.gamma=0.99",
                                             "agent.eps_hold_episodes=2000"),
}
ON_POLICY = ("sarsa", "expected_sarsa")  # their fixed point is the best epsilon-soft table
TARGET = 0.99  # composite success (the paper's)


def learner_ceilings(gammas, overrides) -> dict:
    """`ceiling.learner_ceilings` of the default hierarchy for each discount in `gammas`."""
    from multires_q.discretization import crosslevel
    from multires_q.drivers import ceiling
    from multires_q.learning.level_env import level_tables
    from multires_q.settings import adapter

    cfg = common.typed_config(overrides)
    levels = adapter.build_levels(cfg)
    maps = crosslevel.level_maps(levels)
    tables = [level_tables(lv) for lv in levels]
    env = [adapter.env_params(lv.grid, cfg) for lv in levels]
    ev = cfg.evaluation
    return {str(g): ceiling.learner_ceilings(
                tables, env, maps, gamma=g, q_dtype=cfg.agent.q_dtype, runs=ev.ceiling_runs,
                random_action_prob=ev.random_action_prob, seed=cfg.seed)
            for g in gammas}


def learner_row(name: str, extra, num_seeds: int, overrides, ceilings: dict) -> dict:
    """One learner's run (baseline and ceiling off) and the ceiling it is held to."""
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        wall = common.run_script(f"num_seeds={num_seeds}", "baseline.enabled=false",
                                 "evaluation.ceiling_runs=0", f"hydra.run.dir={run_dir}",
                                 *overrides, *extra)
        summary = json.loads((run_dir / "summary.json").read_text())
    algorithm = summary["config"]["agent"]["algorithm"]
    gamma = summary["config"]["agent"]["gamma"]
    table = "epsilon_soft" if algorithm in ON_POLICY else "q_star"
    limit = ceilings[str(gamma)][table]
    return {"name": name, "overrides": list(extra), "algorithm": algorithm, "gamma": gamma,
            "num_seeds": num_seeds, "wall_s": wall,
            "composite_success": summary["composite_success"],
            "episodes_to_98": [lv["episodes_to_98"] for lv in summary["levels"]],
            "final_success": [lv["success_curve"][-1][1] for lv in summary["levels"]],
            "ceiling": {"table": table,
                        "levels_monte_carlo": limit["levels"],
                        "composite_monte_carlo": limit["composite"],
                        "levels_exact": limit["exact_levels"],
                        "composite_exact": limit["exact_composite"]},
            "levels": [{k: lv[k] for k in ("level", "episodes", "success_curve")}
                       for lv in summary["levels"]]}


def bench_learners(num_seeds: int = 40, overrides=(), learners: dict = LEARNERS) -> dict:
    """Every learner of `learners` with `num_seeds` seeds (module docstring)."""
    gammas = sorted({0.99 if "agent.gamma=0.99" in o else 0.9 for o in learners.values()})
    ceilings = learner_ceilings(gammas, overrides)
    rows = []
    for name, extra in learners.items():
        row = learner_row(name, extra, num_seeds, overrides, ceilings)
        rows.append(row)
        c = row["composite_success"]
        print(f"{name:28s} composite {c['mean']:.4f} [{c['lower']:.4f}, {c['upper']:.4f}]  "
              f"level 3 to 98 %: {row['episodes_to_98'][-1]}  ceiling (exact) "
              f"{row['ceiling']['composite_exact']:.4f}  ({row['wall_s']:.0f} s)", flush=True)
    best = max(rows, key=lambda r: r["composite_success"]["mean"])
    top = max(ceilings.values(), key=lambda c: c["max_success"]["composite"])
    outcome = {
        "best_learner": best["name"],
        "best_composite_success": best["composite_success"],
        "target": TARGET,
        "target_reached_on_average": best["composite_success"]["mean"] >= TARGET,
        "max_success_any_policy": top["max_success"]["composite"],
        "test_can_reach_target": top["max_success"]["composite"] >= TARGET,
    }
    print(f"best learner: {best['name']} {best['composite_success']['mean']:.4f}; best success "
          f"of any policy under the test {outcome['max_success_any_policy']:.4f}")
    result = {"num_seeds": num_seeds, "overrides": list(overrides), "rows": rows,
              "ceilings": ceilings, "outcome": outcome}
    learners_figure(result)
    return result


def learners_figure(result: dict) -> None:
    """benchmarks/learners.png from a `bench_learners` result (Fig. 6 with the best learner)."""
    from multires_q.reporting import plots

    rows, ceilings, outcome = result["rows"], result["ceilings"], result["outcome"]
    best = next(r for r in rows if r["name"] == outcome["best_learner"])
    g, default = ceilings[str(best["gamma"])], ceilings[str(rows[0]["gamma"])]
    lines = [(default["q_star"]["exact_composite"], (0, (2, 2)),
              f"Q* composite (gamma {rows[0]['gamma']}), exact"),
             (g["q_star"]["exact_composite"], "--", f"Q* composite (gamma {best['gamma']}), exact"),
             (g["epsilon_soft"]["exact_composite"], "-.",
              f"best eps-soft composite (gamma {best['gamma']}), exact"),
             (outcome["max_success_any_policy"], ":", "best of any policy under the test"),
             (TARGET, "-", "99 % (the paper)")]
    plots.plot_learners(rows, {"lines": lines}, common.OUT / "learners.png", best=best["name"])


def main(args) -> dict:
    """`benchmark.py learners [overrides] [--seeds N]`: writes benchmarks/learners.json."""
    started = time.perf_counter()
    result = bench_learners(num_seeds=args.seeds or 40, overrides=args.overrides)
    common.write_result("learners", result, started)
    return result
