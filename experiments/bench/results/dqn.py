"""DQN baseline vs the multiresolution agent: its sweep, its best setting, the comparison.

1. The tuning sweep (`dqn.tuning`, on the tuning seeds `dqn.tuning.seeds`).
2. The best setting on the reported seeds (`seed`, `num_seeds`: 0-4), every snapshot tested
   with the paper's Monte Carlo test (`evaluation.runs` runs, 5 % random actions).
3. The multiresolution agent's numbers from the default run's summary.json (`--summary`, or a
   fresh default run), and the figure `benchmarks/dqn.png`: success against environment
   transitions and against learning wall time.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

from bench.helpers import common


def default_run_summary(cache_dir: str) -> tuple[dict, str]:
    """summary.json of a fresh default run (panel tables from `cache_dir`)."""
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "default"
        common.run_script(f"hydra.run.dir={run_dir}", f"panel.cache_dir={cache_dir}")
        return json.loads((run_dir / "summary.json").read_text()), "fresh default run"


def multires_curves(s: dict) -> dict:
    """The tabular agents' curves from a default-run summary: levels end to end (each level's
    snapshots at the cumulative transitions and learning seconds of the levels before it;
    within a level, seconds pro rata to episodes), the composite agent's final success, and
    the single-resolution baseline (the DQN's exact task: finest grid, final band)."""
    t = s["timings_s"]
    offset_n, offset_s, levels = 0.0, 0.0, []
    for lv, learn_s in zip(s["levels"], t["levels_learning"], strict=True):
        episodes = lv["success_curve"][-1][0]
        levels.append({"level": lv["level"], "goal_band": lv["goal_band"],
                       "transitions": [offset_n + n for n in lv["env_steps_curve"]],
                       "seconds": [offset_s + learn_s * c[0] / episodes
                                   for c in lv["success_curve"]],
                       "success": [c[1:] for c in lv["success_curve"]]})
        offset_n += lv["env_steps_curve"][-1]
        offset_s += learn_s
    single = s["single_resolution"]
    out = {"levels": levels, "composite_success": s["composite_success"],
           "transitions_total": offset_n, "learning_s_total": offset_s,
           "level3_transitions_to_98": None}
    last = levels[-1]
    for n, (m, _, _) in zip(last["transitions"], last["success"], strict=True):
        if m >= 0.98:
            out["level3_transitions_to_98"] = n
            break
    if single.get("trained"):
        episodes = single["success_curve"][-1][0]
        out["single_resolution"] = {
            "transitions": single["env_steps_curve"],
            "seconds": [t["single_resolution_learning"] * c[0] / episodes
                        for c in single["success_curve"]],
            "success": [c[1:] for c in single["success_curve"]],
            "final_success": single["success_curve"][-1][1:],
            "transitions_to_98": single["env_steps_to_98"],
            "learning_s": t["single_resolution_learning"]}
    return out


def figure(path: Path, dqn_doc: dict, multi: dict) -> None:
    """Success vs transitions and vs learning wall time: DQN, levels, composite, single grid."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2), dpi=110)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    curve = dqn_doc["success_curve_transitions"]
    dqn_n = [c[0] for c in curve]
    t = dqn_doc["timings_s"]
    dqn_s = [(t["compile"] + t["train"] * n / dqn_n[-1]) for n in dqn_n]
    comp = multi["composite_success"]
    for ax, key, dqn_x, label in ((axes[0], "transitions", dqn_n,
                                   "environment transitions per learner"),
                                  (axes[1], "seconds", dqn_s,
                                   "learning wall time, 5 seeds batched [s] (log)")):
        ax.plot(dqn_x, [c[1] for c in curve], "C3o-", ms=3, label="DQN (continuous shape)")
        ax.fill_between(dqn_x, [c[2] for c in curve], [c[3] for c in curve], color="C3",
                        alpha=0.2)
        if key == "seconds":  # the same curve without the one-off compile
            ax.plot([t["train"] * n / dqn_n[-1] for n in dqn_n], [c[1] for c in curve],
                    "C3:", label="DQN, train time only (no compile)")
        for j, lv in enumerate(multi["levels"]):
            ax.plot(lv[key], [m for m, _, _ in lv["success"]], f"C{j}-",
                    label=f"multires level {lv['level']} (band ±{lv['goal_band']:g})")
        x_end = multi["transitions_total"] if key == "transitions" else multi["learning_s_total"]
        ax.errorbar([x_end], [comp["mean"]], yerr=[[comp["mean"] - comp["lower"]],
                    [comp["upper"] - comp["mean"]]], fmt="k*", ms=10, capsize=3,
                    label="multires composite agent (final)")
        if "single_resolution" in multi:
            sr = multi["single_resolution"]
            ax.plot(sr[key], [m for m, _, _ in sr["success"]], "0.5", ls="--",
                    label="tabular, single resolution (same task)")
        ax.set_xscale("log")
        ax.set_xlabel(label)
        ax.set_ylabel("Monte Carlo success (500 runs, 5 % random actions)")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="lower right")
    axes[1].legend(fontsize=7, loc="lower right")
    axes[0].set_title("success vs experience", fontsize=9)
    axes[1].set_title("success vs wall time (this machine; DQN: compile + train)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)


def table(dqn_doc: dict, multi: dict) -> list[dict]:
    """Final success with its 95 % interval, transitions to 98 % and learning time."""
    f = dqn_doc["final_success"]
    comp = multi["composite_success"]
    t = dqn_doc["timings_s"]
    n = dqn_doc["success_curve_transitions"][-1][0]
    rows = [{"agent": "multiresolution (composite, Q-learning)",
             "final_success": [comp["mean"], comp["lower"], comp["upper"]],
             "transitions": multi["transitions_total"],
             "transitions_to_98": multi["level3_transitions_to_98"],
             "learning_s": multi["learning_s_total"]},
            {"agent": "DQN, continuous shape (best of sweep)",
             "final_success": [f["mean"], f["lower"], f["upper"]], "transitions": n,
             "transitions_to_98": dqn_doc["transitions_to_98"],
             "learning_s": t["compile"] + t["train"]}]
    if "single_resolution" in multi:
        sr = multi["single_resolution"]
        rows.append({"agent": "single-resolution tabular Q-learning",
                     "final_success": sr["final_success"], "transitions": sr["transitions"][-1],
                     "transitions_to_98": sr["transitions_to_98"],
                     "learning_s": sr["learning_s"]})
    return rows


def bench_dqn(cfg, summary_path: str | None, out_dir: Path = common.OUT) -> dict:
    """Sweep, final run, comparison; writes `out_dir/dqn.png` and returns the JSON document."""
    import jax

    from multires_q.experiment import function_approximation
    from multires_q.settings import adapter

    t0 = time.perf_counter()
    rows = function_approximation.sweep(cfg)
    sweep_s = time.perf_counter() - t0
    best = rows[0]
    print(f"sweep ({len(rows)} settings, {sweep_s:.0f} s): best {best}")
    chosen = {k: best[k] for k in ("hidden", "train_every", "learning_rate", "reward_scale",
                                   "gamma")}
    env, env_params = function_approximation.build_env(cfg)
    tc, p = function_approximation.settings(cfg.dqn, **chosen)
    seeds = adapter.seeds(cfg)
    res = function_approximation.train_and_test(env, env_params, tc, p, seeds, cfg.evaluation.runs,
                                                cfg.evaluation.random_action_prob)
    dqn_doc = function_approximation.result_fields(res, tc, seeds)
    if summary_path:
        summary, source = json.loads(Path(summary_path).read_text()), summary_path
    else:
        summary, source = default_run_summary(cfg.panel.cache_dir)
    multi = multires_curves(summary)
    figure(out_dir / "dqn.png", dqn_doc, multi)
    rows_out = table(dqn_doc, multi)
    for r in rows_out:
        m, lo, hi = r["final_success"]
        print(f"{r['agent']:45s} {m:.4f} [{lo:.4f}, {hi:.4f}]  transitions {r['transitions']:,.0f}"
              f"  to 98 %: {r['transitions_to_98']}  learning {r['learning_s']:.1f} s")
    return {"best_setting": chosen,
            "sweep": {"seeds": list(cfg.dqn.tuning.seeds), "runs": cfg.dqn.tuning.runs,
                      "criterion": "mean success over every 4th snapshot and the last",
                      "wall_s": sweep_s, "settings": rows},
            "dqn": dqn_doc, "multiresolution": multi, "table": rows_out,
            "multiresolution_source": source,
            "multiresolution_commit": summary.get("provenance", {}).get("git_commit"),
            "command": " ".join(["python", *sys.argv]),
            "devices": [str(d) for d in jax.devices()]}


def main(args) -> dict:
    """`benchmark.py dqn [overrides] [--summary PATH]`: writes benchmarks/dqn.json and dqn.png."""
    started = time.perf_counter()
    result = bench_dqn(common.typed_config(args.overrides), args.summary)
    common.write_result("dqn", result, started)
    return result
