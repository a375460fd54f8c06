"""The 4-D hierarchy against DQN and PPO on the continuous task (`function_approximation.json`).

1. `experiment=four_dof` (the hierarchy), its composite success, transitions and states.
2. The tuning sweeps of DQN (`dqn.sweep_*`) and PPO (`ppo.sweep_*`) on the tuning seeds
   (100, 101; never the reported ones) at `TUNE_FRACTION` of the budget, 200 runs per snapshot.
3. The best setting of each on the reported seeds 0-4 (`experiment=four_dof_dqn`,
   `four_dof_ppo` with the winning values as overrides): the same goal, final band, step cap,
   goal reward and Monte Carlo test (1,000 runs, 5 % random actions) as the hierarchy, with
   about its transitions per seed, and where each one's failed runs end (a face of the box or
   the step cap).

"Plant evaluations" count the vertices whose c_l the plant gave: the hierarchy's states (one
table per level) and the function approximators' coarse lattice (cubic-interpolated, within
4.3e-6 of the plant). Every run is a fresh process; wall times include table, compile and test.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from bench.helpers import common

TUNE_FRACTION = 4  # the sweeps train 1/4 of the reported budget
TUNE_SEEDS = [100, 101]
EXPERIMENTS = {"dqn": "four_dof_dqn", "ppo": "four_dof_ppo"}
SWEEPS = {"dqn": {"learning_rate": [3e-4, 1e-3], "reward_scale": [10.0, 100.0],
                  "gamma": [0.99], "hidden": [[64, 64]], "train_every": [1]},
          "ppo": {"learning_rate": [3e-4, 1e-3], "ent_coef": [0.0, 0.01],
                  "gamma": [0.99], "hidden": [[64, 64]]}}
WINNER_KEYS = {"dqn": ("learning_rate", "reward_scale", "gamma", "hidden", "train_every"),
               "ppo": ("learning_rate", "ent_coef", "gamma", "hidden")}


def _override(key: str, value) -> str:
    return f"{key}={json.dumps(value)}" if isinstance(value, list) else f"{key}={value}"


def tune(agent: str, cache: str, overrides: list[str]) -> dict:
    """The agent's sweep on the tuning seeds at 1/TUNE_FRACTION of its budget."""
    from multires_q.core.precision import float64
    from multires_q.experiment import function_approximation

    base = common.typed_config([f"experiment={EXPERIMENTS[agent]}", *overrides])
    q = getattr(base, agent)
    total = q.total_steps // TUNE_FRACTION
    unit = q.num_envs * q.chunks * (q.num_steps if agent == "ppo" else 1)
    total = max(unit, total - total % unit)
    sweep = [_override(f"{agent}.tuning.{k}", v) for k, v in SWEEPS[agent].items()]
    cfg = common.typed_config([f"experiment={EXPERIMENTS[agent]}", f"panel.cache_dir={cache}",
                               f"{agent}.total_steps={total}",
                               f"{agent}.tuning.seeds={json.dumps(TUNE_SEEDS)}", *sweep,
                               *overrides])
    t0 = time.perf_counter()
    with float64():
        rows = (function_approximation.sweep if agent == "dqn"
                else function_approximation.ppo_sweep)(
            cfg, snapshots_every=1)
    return {"seeds": TUNE_SEEDS, "total_steps": total, "runs": q.tuning.runs, "rows": rows,
            "wall_s": time.perf_counter() - t0}


def reported(experiment: str, tmp: Path, cache: str, overrides: list[str]) -> dict:
    """One experiment in a fresh process: its summary and wall time."""
    run_dir = tmp / experiment
    wall = common.run_script(f"experiment={experiment}", f"hydra.run.dir={run_dir}",
                             f"panel.cache_dir={cache}", "figures=false", *overrides)
    return {"summary": json.loads((run_dir / "summary.json").read_text()), "wall_s": wall}


def hierarchy_row(run: dict) -> dict:
    s = run["summary"]
    comp = s["composite_success"]
    ceiling = (s.get("optimal_policy") or {}).get("composite")
    return {"agent": "multiresolution Q-learning (4-D hierarchy, 3 levels)",
            "success": {k: comp[k] for k in ("mean", "lower", "upper", "per_seed")},
            "ceiling": ceiling,
            "transitions_per_seed": sum(lv["env_steps_curve"][-1] for lv in s["levels"]),
            "plant_evaluations": s["multiresolution"]["states"],
            "learning_s": s["timings_s"]["learning"], "wall_s": run["wall_s"],
            "failures": hierarchy_failures(comp["per_seed"])}


def hierarchy_failures(per_seed: list[float]) -> dict | str:
    """The hierarchy's exact failure map under the test (`benchmarks/bound.json`, Q-learning on
    the same config and seeds), if its Monte Carlo success per seed is this run's."""
    path = common.OUT / "bound.json"
    if not path.exists():
        return "not measured (no bound.json)"
    q = json.loads(path.read_text())["experiments"]["four_dof"]["learners"]["q_learning"]
    if [round(x, 6) for x in q["composite_monte_carlo"]["per_seed"]] != [
            round(x, 6) for x in per_seed]:
        return "bound.json holds other agents: run benchmark.py bound"
    f = q["failures"]
    return {"exact": True, "failure": f["failure"], "step_cap": f["cap"],
            "step_cap_by_level": f["cap_by_level"], "left_domain": f["leave_random"]
            + f["leave_greedy"], "left_domain_by_level": f["leave_by_level"],
            "left_domain_random": f["leave_random"], "source": "benchmarks/bound.json"}


def agent_row(agent: str, run: dict, tuning: dict) -> dict:
    s = run["summary"]
    a = s[agent]
    final = a["final_success"]
    curve = a["success_curve_transitions"]
    return {"agent": {"dqn": "DQN (continuous shape)", "ppo": "PPO (continuous shape)"}[agent],
            "setting": {k: tuning["rows"][0][k] for k in WINNER_KEYS[agent]},
            "success": {k: final[k] for k in ("mean", "lower", "upper", "per_seed")},
            "curve": curve, "transitions_per_seed": curve[-1][0],
            "plant_evaluations": a["plant_evaluations"], "table_shape": a["table_shape"],
            "learning_s": a["timings_s"]["train"], "timings_s": a["timings_s"],
            "wall_s": run["wall_s"], "failures": a["failures"]}


def main(args) -> dict:
    """`benchmark.py function_approximation`: writes benchmarks/function_approximation.json."""
    started = time.perf_counter()
    overrides = list(args.overrides)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        cache = str(tmp / "tables")
        hier = reported("four_dof", tmp, cache, overrides)
        rows, tuning = [hierarchy_row(hier)], {}
        for agent in ("dqn", "ppo"):
            tuning[agent] = tune(agent, cache, overrides)
            best = tuning[agent]["rows"][0]
            picks = [_override(f"{agent}.{k}", best[k]) for k in WINNER_KEYS[agent]]
            rows.append(agent_row(agent, reported(EXPERIMENTS[agent], tmp, cache,
                                                  [*picks, *overrides]), tuning[agent]))
            print(json.dumps(rows[-1]["success"]), rows[-1]["setting"], flush=True)
    result = {"rows": rows, "tuning": tuning, "overrides": overrides,
              "command": "python experiments/benchmark.py function_approximation"}
    print(json.dumps(rows, indent=1, default=str)[:4000])
    common.write_result("function_approximation", result, started)
    return result
