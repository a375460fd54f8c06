"""The rendered tables of docs/: performance, N-D results and bound, plants, N-D flights.

    python experiments/perf_table.py            # rewrite every table in docs/
    python experiments/perf_table.py --check    # exit 1 if a committed table is stale

`benchmark.py` writes `benchmarks/{panel,learning,run,sweep,ndim,bound}.json` and more. The
performance table (docs/performance.md) has one or more rows per file: what was measured, the
anchor measured in the same run (XFOIL and older code for the panel, the NumPy loop for
learning, the run without loop kernels), and the target with whether it is met. The N-D results
table (docs/results.md) is `ndim.json`'s learning results: states per level, success per level
against Q*, the composite agent and its ceiling; the bound table there is `bound.json`'s
composite agents against the best success any policy has under the test, with where they fail.
The plants tables (docs/plants.md) are `plants.json`'s NeuralFoil-vs-XFOIL differences and
minimum-drag runs; the precision table (docs/results.md) is `precision.json`, and the 4-D
function-approximation table there `function_approximation.json`. The N-D
operational table (docs/operational.md) is `operational_nd.json`'s flights and goal sequences
in 3-D and 4-D. Each table sits in its file between its BEGIN and END markers; nothing else
there is touched. `tests/test_docs.py` checks that the committed tables are this render of the
committed files.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "benchmarks"
PERFORMANCE = ROOT / "docs" / "performance.md"
RESULTS = ROOT / "docs" / "results.md"
BEGIN = "<!-- perf-table:begin (experiments/perf_table.py renders this from benchmarks/) -->"
END = "<!-- perf-table:end -->"
NDIM_BEGIN = ("<!-- ndim-table:begin (experiments/perf_table.py renders this from "
              "benchmarks/ndim.json) -->")
NDIM_END = "<!-- ndim-table:end -->"
BOUND_BEGIN = ("<!-- bound-table:begin (experiments/perf_table.py renders this from "
               "benchmarks/bound.json) -->")
BOUND_END = "<!-- bound-table:end -->"
PLANTS = ROOT / "docs" / "plants.md"
PLANTS_BEGIN = ("<!-- plants-table:begin (experiments/perf_table.py renders this from "
                "benchmarks/plants.json) -->")
PLANTS_END = "<!-- plants-table:end -->"
MIN_DRAG_BEGIN = ("<!-- min-drag-table:begin (experiments/perf_table.py renders this from "
                  "benchmarks/plants.json) -->")
MIN_DRAG_END = "<!-- min-drag-table:end -->"
PRECISION_BEGIN = ("<!-- precision-table:begin (experiments/perf_table.py renders this from "
                   "benchmarks/precision.json) -->")
PRECISION_END = "<!-- precision-table:end -->"
FA_BEGIN = ("<!-- function-approximation-table:begin (experiments/perf_table.py renders this "
            "from benchmarks/function_approximation.json) -->")
FA_END = "<!-- function-approximation-table:end -->"
OPERATIONAL = ROOT / "docs" / "operational.md"
OPERATIONAL_BEGIN = ("<!-- operational-nd-table:begin (experiments/perf_table.py renders this "
                     "from benchmarks/operational_nd.json) -->")
OPERATIONAL_END = "<!-- operational-nd-table:end -->"


def _met(ok: bool) -> str:
    return "**met**" if ok else "**not met**"


def _m(x: float) -> str:
    """Env steps/s in millions."""
    return f"{x / 1e6:.1f} M" if x >= 1e6 else f"{x / 1e6:.2f} M"


def _load(values) -> str:
    lo, hi = min(values), max(values)
    return f"{lo:.1f}" if round(lo, 1) == round(hi, 1) else f"{lo:.1f}–{hi:.1f}"


def panel_rows(p: dict) -> list[list[str]]:
    lv3, grid, t = p["after"]["level3"], p["after"].get("grid"), p["targets"]
    xf = p["xfoil"]
    rows = []
    cold = lv3["cold"]
    anchor = []
    if "airfoils_per_s" in xf:
        anchor.append(f"XFOIL (inviscid, {xf['panels']} panels, {xf['processes']} processes, "
                      f"start-up included): {xf['airfoils_per_s']:,.0f}/s, its c_l within "
                      f"{xf['cl_max_abs_vs_ours']:.1e} of ours; ours "
                      f"{t['xfoil_ratio_level3_cold']['measured']:.1f}× it "
                      f"({cold['airfoils_per_s_process'] / xf['airfoils_per_s']:.1f}× counting "
                      "our whole fresh process)")
    else:
        anchor.append(f"XFOIL skipped: {xf.get('skipped')}")
    if "before" in p:
        b = p["before"]["level3"]["cold"]
        anchor.append(f"older code ({p.get('before_commit') or Path(p['before_code']).name}): "
                      f"{b['airfoils_per_s_table']:,.0f}/s, within "
                      f"{p['before_max_abs']['level3']:.1e}")
    direct = p["after_direct"]["level3"]["cold"]
    anchor.append("every vertex solved (`panel.fit=false`): "
                  f"{direct['airfoils_per_s_table']:,.0f}/s")
    ok = t["level3_cold"]["met"] and t.get("xfoil_ratio_level3_cold", {}).get("met", False)
    rows.append([
        f"panel, level-3 box ({cold['vertices']:,} vertices), fresh process, empty compile "
        "cache",
        f"{cold['airfoils_per_s_table']:,.0f} vertices/s ({cold['table_s']:.2f} s for the "
        f"table, {cold['fit']['solves']} direct solves + the lattice fit; "
        f"{cold['airfoils_per_s_process']:,.0f}/s over the whole process, "
        f"{cold['process_wall_s']:.2f} s)",
        "; ".join(anchor),
        f"≥ 4,000/s and ≥ 18× XFOIL: {_met(ok)}"])
    warm = lv3["cold_process_warm_compile_cache"]
    rows.append(["panel, level-3 box, fresh process, warm compile cache",
                 f"{warm['airfoils_per_s_table']:,.0f} vertices/s ({warm['table_s']:.2f} s)",
                 "every vertex solved: "
                 f"{p['after_direct']['level3']['cold_process_warm_compile_cache']['airfoils_per_s_table']:,.0f}/s",  # noqa: E501
                 f"≥ 4,000/s: {_met(t['level3_cold_process_warm_compile_cache']['met'])}"])
    if grid is not None:
        g, gd = grid["cold"], p["after_direct"]["grid"]["cold"]
        rows.append([f"panel, full grid ({g['vertices']:,} vertices), fresh process, empty "
                     "compile cache",
                     f"{g['airfoils_per_s_table']:,.0f} vertices/s ({g['table_s']:.2f} s); "
                     f"largest \\|fit − direct\\| over the table "
                     f"{p['fit_vs_direct_max_abs']['grid']:.1e}",
                     f"every vertex solved ({p['plan_grid']['workers']} workers): "
                     f"{gd['airfoils_per_s_table']:,.0f}/s ({gd['table_s']:.1f} s)",
                     f"≥ 5,000/s: {_met(t['grid']['met'])}"])
    acc = p["accuracy"]
    rows.append([f"panel accuracy, the paper's (t, m, p, α) box, {acc['points']} points",
                 f"max \\|c_l − reference\\| = {acc['max_abs']:.1e}",
                 f"reference: {acc['reference_panels'][0]}/{acc['reference_panels'][1]} "
                 "panels, Richardson",
                 f"≤ 0.002: {_met(t['accuracy_max_abs']['met'])}"])
    return rows


def learning_rows(d: dict) -> list[list[str]]:
    rows = []
    grids = list(dict.fromkeys(r["grid"] for r in d["rows"]))
    goal = d["goal_env_steps_per_s"]
    for grid in grids:
        jax_rows = [r for r in d["rows"] if r["grid"] == grid and r["impl"] == "jax"]
        loop = next(r for r in d["rows"] if r["grid"] == grid and r["impl"] == "numpy loop")
        envs = " / ".join(f"{r['num_envs']:,}" for r in jax_rows)
        whole = " / ".join(_m(r["env_steps_per_s"]) for r in jax_rows)
        steady = [r for r in jax_rows if r.get("steady_env_steps_per_s")]
        steady_s = ("; steady state " + " / ".join(_m(r["steady_env_steps_per_s"]) for r in steady)
                    + " at " + " / ".join(f"{r['num_envs']:,}" for r in steady)) if steady else ""
        big = [r for r in jax_rows if r["num_envs"] >= 4096]
        best = max(big, key=lambda r: r["env_steps_per_s"])
        ten = [r["num_envs"] for r in jax_rows if r["vs_numpy_loop"] >= 10]
        ok = best["env_steps_per_s"] >= goal
        at_4096 = next((r for r in big if r["num_envs"] == 4096), None)
        note = ""
        if ok and at_4096 is not None and at_4096["env_steps_per_s"] < goal:
            note = f" at {best['num_envs']:,} envs, not at 4,096"
        # benchmark.py's profile: "<grid>, num_envs <n>" -> one batched step's time
        steps = [f"{ms['full_batched_step_ms']:.2f} ms at {int(key.rsplit(' ', 1)[1]):,}"
                 for key, ms in (d.get("profile") or {}).items()
                 if key.startswith(f"{grid}, num_envs ")]
        steps_s = f"; one batched step {' / '.join(steps)} envs" if steps else ""
        rows.append([
            f"learning, {grid}, {jax_rows[0]['states']:,} states, {jax_rows[0]['seeds']} "
            f"seeds, num_envs {envs}",
            f"{whole} env steps/s over the whole level{steady_s}{steps_s} (load average "
            f"{_load([r['load_average'] for r in jax_rows])})",
            f"NumPy loop: {_m(loop['env_steps_per_s'])}/s; ours "
            + " / ".join(f"{r['vs_numpy_loop']:.0f}×" for r in jax_rows),
            f"≥ 20 M at ≥ 4,096 envs: {_met(ok)}{note}; ≥ 10× the loop: "
            + (f"{_met(True)} from {min(ten):,} envs" if ten else _met(False))])
    eff = d.get("sample_efficiency") or []
    if eff:
        rows.append([
            f"sample efficiency, {eff[0]['states']:,} states, {eff[0]['seeds']} seeds, "
            "num_envs " + " / ".join(f"{e['num_envs']:,}" for e in eff),
            "98 % mean success after "
            + " / ".join(f"{e['episodes_to_98']:,}" for e in eff) + " episodes, "
            + " / ".join(f"{e['wall_s_to_98']:.2f}" for e in eff) + " s of learning",
            "`benchmarks/sample_efficiency.png`", "reported beside the throughput"])
    return rows


def run_rows(r: dict) -> list[list[str]]:
    t = r["targets"]

    def job(row):
        s = row["timings_s"]
        return (f"{row['wall_s']:.1f} s wall, {row['cpu_s']:.1f} CPU s (panel "
                f"{s['panel']:.1f} s, learning {s['learning']:.1f} s, evaluation "
                f"{s['evaluation']:.1f} s, overlapping; load average "
                f"{_load(row['load_average_1min'])})")

    anchor = r["warm_no_loop_kernels"]
    rows = [["default run (`python experiments/run.py`), cold: no panel or compile cache",
             job(r["cold"]), f"empty compile cache, panel cache warm: "
             f"{r['cold_compile_warm_panel']['wall_s']:.1f} s",
             f"≤ {t['cold_wall_s']:.0f} s: {_met(r['cold']['wall_s'] <= t['cold_wall_s'])}"],
            ["default run, warm", job(r["warm"]),
             "loop kernels off (the previous learner and evaluation pool; "
             + ("the same numbers" if r["anchor_same_numbers"] else "**other numbers**")
             + f"): {anchor['wall_s']:.1f} s",
             f"≤ {t['warm_wall_s']:.0f} s: {_met(r['warm']['wall_s'] <= t['warm_wall_s'])}"]]
    fast = r.get("warm_fast_baseline")
    if fast:
        overrides = ", ".join(f"`{o}`" for o in fast["overrides"])
        rows.append([f"default run, warm, fast baseline ({overrides})",
                     job(fast), "the default baseline (one episode at a time, loop kernels): "
                     f"{r['warm']['wall_s']:.1f} s", "its 64 environments are a batched scatter"])
    prof = r.get("profile")
    if prof:
        c = prof["compile_s"]
        rows.append(["profile of a warm default run (`run.json` `profile`)",
                     f"{prof['wall_s']:.1f} s wall under the profiler; tracing "
                     f"{c['jaxpr_trace']:.2f} s, lowering {c['jaxpr_to_mlir_module']:.2f} s, "
                     f"compile or cache load {c['backend_compile']:.2f} s over "
                     f"{prof['programs_compiled']} programs",
                     f"{prof['aot_executables']['loads']} programs loaded whole from "
                     f"`multires_q.xla.aot`", "profile first: per stage and thread in the JSON"])
    return rows


def sweep_rows(s: dict) -> list[list[str]]:
    t = s["targets"]
    gib = s["peak_rss_mib"] / 1024
    ok = s["returncode"] == 0 and s["wall_s"] <= t["wall_s"] and gib < t["peak_rss_gib"]
    return [[f"paper sweep (`+sweep=gf_M`), {s['num_seeds']} seeds per job, cold caches",
             f"{s['wall_s']:.0f} s wall, peak RSS {gib:.1f} GiB (load average "
             f"{_load(s['load_average_1min'])})", "results in `benchmarks/sweep/`",
             f"≤ {t['wall_s'] / 60:.0f} min and < {t['peak_rss_gib']:.0f} GiB: {_met(ok)}"]]


def _experiments(d: dict) -> list[dict]:
    """ndim.json's experiments in their file order (three_dof, four_dof)."""
    return list(d["experiments"].values())


def ndim_rows(d: dict) -> list[list[str]]:
    """The N-D experiments' cost: wall time and memory of a cold run (their learning results
    are the N-D results table, `ndim_results_rows`)."""
    rows = []
    for e in _experiments(d):
        t, s = e["targets"], e["timings_s"]
        gib = e["peak_tree_rss_mib"] / 1024
        checks = [(f"< {t['wall_max_s'] / 60:.0f} min", e["wall_s"] <= t["wall_max_s"])]
        if "peak_rss_max_gib" in t:
            checks.append((f"< {t['peak_rss_max_gib']:.0f} GiB", gib < t["peak_rss_max_gib"]))
        rows.append([
            f"`experiment={e['experiment']}`, cold (fresh panel cache, no compile cache), "
            f"{e['config']['num_seeds']} seeds",
            f"{e['wall_s']:.0f} s wall (panel {s['panel']:.1f} s, learning {s['learning']:.1f} s, "
            f"evaluation {s['evaluation']:.1f} s); peak memory {gib:.2f} GiB (process tree); "
            f"load average {e['load_average_1min_end']:.1f} at the end",
            "results in docs/results.md",
            ", ".join(c for c, _ in checks) + ": " + _met(all(ok for _, ok in checks))])
    return rows


RENDERERS = (("panel", panel_rows), ("learning", learning_rows), ("run", run_rows),
             ("sweep", sweep_rows), ("ndim", ndim_rows))


def _fraction(x: float) -> str:
    return f"{x:.2g}" if x >= 1e-3 else f"{x:.1e}"


def ndim_results_rows(d: dict) -> list[list[str]]:
    """One row per N-D experiment: states, success per level against Q*, composite agent."""
    rows = []
    for e in _experiments(d):
        levels, t = e["levels"], e["targets"]
        comp, ceil = e["composite_success"], e["composite_ceiling"]
        checks = [(f"composite ≥ {t['composite_min']:g}", comp["mean"] >= t["composite_min"])]
        if "states_max" in t:
            checks.append((f"< {t['states_max']:,} states", e["states"] < t["states_max"]))
        rows.append([
            f"`{e['experiment']}`",
            " + ".join(f"{lv['states']:,}" for lv in levels) + f" ({e['states']:,})",
            f"{e['single_resolution_states_eq10']:,}",
            _fraction(e["state_action_pairs_fraction_of_single"]),
            " / ".join(f"{lv['episodes_to_98']:,}" if lv["episodes_to_98"] is not None else "–"
                       for lv in levels) + f" (of {levels[0]['episodes']:,})",
            " / ".join(f"{lv['final_success']:.3f} ({lv['optimal_policy_success']:.3f})"
                       for lv in levels),
            f"**{comp['mean']:.3f}** [{comp['lower']:.3f}, {comp['upper']:.3f}]",
            f"{ceil['mean']:.3f}",
            ", ".join(c for c, _ in checks) + ": " + _met(all(ok for _, ok in checks))])
    return rows


def render(bench_dir: Path = BENCHMARKS) -> str:
    """The performance table (with its markers) from the JSON files present in bench_dir."""
    lines = [BEGIN, "| benchmark | measured | anchor, same run | target |", "|---|---|---|---|"]
    for name, rows_of in RENDERERS:
        path = Path(bench_dir) / f"{name}.json"
        if not path.exists():
            lines.append(f"| {name} | not measured (no `{path.name}`) | | |")
            continue
        for row in rows_of(json.loads(path.read_text())):
            lines.append("| " + " | ".join(row) + " |")
    lines.append(END)
    return "\n".join(lines)


def render_ndim(bench_dir: Path = BENCHMARKS) -> str:
    """The N-D results table (with its markers) from bench_dir/ndim.json."""
    path = Path(bench_dir) / "ndim.json"
    header = ("| experiment | states per level (distinct total) | single resolution, Eq. 10 | "
              "state-action pairs kept | episodes to 98 % per level | final success per level "
              "(Q*) | composite, 95 % interval | composite with Q* | targets |")
    lines = [NDIM_BEGIN, header, "|---|---|---:|---:|---|---|---|---:|---|"]
    if not path.exists():
        lines.append(f"| not measured (no `{path.name}`) |" + " |" * 8)
    else:
        lines += ["| " + " | ".join(row) + " |"
                  for row in ndim_results_rows(json.loads(path.read_text()))]
    lines.append(NDIM_END)
    return "\n".join(lines)


def _pct(x: float) -> str:
    return f"{100 * x:.2f} %"


def _failure_cells(f: dict) -> list[str]:
    """Failure split (faces at random / greedily / step cap) and the share from face starts."""
    on_face = sum(v["share_of_failure"] for k, v in f["by_start_faces"].items() if k != "0")
    return [f"{_pct(f['leave_random'])} / {_pct(f['leave_greedy'])} / {_pct(f['cap'])}",
            f"{100 * on_face:.0f} %"]


def bound_rows(d: dict) -> list[list[str]]:
    """Per experiment: each learner (Monte Carlo and exact), Q*, best eps-soft, best policy."""
    rows = []
    for name, e in d["experiments"].items():
        for learner, r in e["learners"].items():
            mc, ex = r["composite_monte_carlo"], r["composite_exact"]
            rows.append([f"`{name}`", f"{learner} (`{' '.join(r['overrides']) or 'default'}`)",
                         f"{_pct(mc['mean'])} [{_pct(mc['lower'])}, {_pct(mc['upper'])}]",
                         f"**{_pct(ex['mean'])}** ({_pct(min(ex['per_seed']))}–"
                         f"{_pct(max(ex['per_seed']))})",
                         " / ".join(_pct(x) for x in r["levels_exact_mean"]),
                         *_failure_cells(r["failures"])])
        q, soft, best = e["q_star"], e["epsilon_soft"], e["max_success"]
        rows.append([f"`{name}`", "Q*, γ 0.9 (γ 0.99)", "–",
                     f"{_pct(q['0.9']['composite'])} ({_pct(q['0.99']['composite'])})",
                     " / ".join(_pct(x) for x in q["0.9"]["levels"]),
                     *_failure_cells(q["0.9"]["failures"])])
        st = soft["settings"]
        rows.append([f"`{name}`", f"best ε-soft table, γ {st['gamma']}, boundary penalty "
                     f"{st['boundary_penalty']:g}", "–", _pct(soft["composite"]),
                     " / ".join(_pct(x) for x in soft["levels"]), "", ""])
        rows.append([f"`{name}`", "best of any policy under the test (`bounds.max_success`)", "–",
                     f"**{_pct(best['composite'])}**", " / ".join(_pct(x) for x in best["levels"]),
                     *_failure_cells(best["failures"])])
        if "faces_bound" in e and e["faces_bound"]["valid"]:
            rows.append([f"`{name}`", "any policy, from the faces each start lies on alone "
                         "(∏ⱼ (1 − j ε/2N), j = 1 … k faces)", "–",
                         f"≤ {100 * e['faces_bound']['bound']:.3f} %", "", "", ""])
    return rows


def render_bound(bench_dir: Path = BENCHMARKS) -> str:
    """The N-D bound table (with its markers) from bench_dir/bound.json."""
    path = Path(bench_dir) / "bound.json"
    header = ("| experiment | policy | composite, Monte Carlo (95 % interval) | composite, exact "
              "(seed range) | each level alone, exact | failure: off a face at random / "
              "greedily / step cap | failure from starts on a face |")
    lines = [BOUND_BEGIN, header, "|---|---|---|---|---|---|---:|"]
    if not path.exists():
        lines.append(f"| not measured (no `{path.name}`) |" + " |" * 6)
    else:
        lines += ["| " + " | ".join(row) + " |" for row in bound_rows(json.loads(path.read_text()))]
    lines.append(BOUND_END)
    return "\n".join(lines)


def _max_median(stats: dict, digits: str = ".4f") -> str:
    return f"{stats['max_abs']:{digits}} / {stats['median_abs']:{digits}}"


def plants_rows(v: dict) -> list[list[str]]:
    """NeuralFoil - XFOIL per box and over all points; then NeuralFoil's stated accuracy."""
    names = {"thickness_camber": "t 10–18 %, m 0–5 %, p 0.4, α 0° (the paper's 2-D box)",
             "camber_alpha": "t 12 %, m 0–5 %, p 0.4, α −2…4°"}
    rows = []
    for name, c in [*v["boxes_compared"].items(), ("all", v["all"])]:
        rel = c["c_d_relative"]
        rows.append([names.get(name, name), f"{c['points']:,} ({c['not_converged']})",
                     _max_median(c["c_l"]), _max_median(c["c_d"], ".5f"),
                     f"{rel['max'] * 100:.1f} % / {rel['median'] * 100:.1f} %",
                     _max_median(c["c_m"]),
                     f"{c['c_l']['mean_abs']:.4f} / {c['ln_c_d']['mean_abs']:.3f} / "
                     f"{c['c_m']['mean_abs']:.4f}"])
    s = v["stated_mae_vs_xfoil"]
    rows.append([f"NeuralFoil's stated accuracy (`{v['model_size']}`, its test set)", "", "", "",
                 "", "", f"{s['c_l']:.3f} / {s['ln_c_d']:.3f} / {s['c_m']:.3f}"])
    return rows


def render_plants(bench_dir: Path = BENCHMARKS) -> str:
    """The NeuralFoil-vs-XFOIL table (with its markers) from bench_dir/plants.json."""
    path = Path(bench_dir) / "plants.json"
    header = ("| box | points (XFOIL not converged) | c_l max / median \\|Δ\\| | "
              "c_d max / median \\|Δ\\| | c_d relative max / median | "
              "c_m max / median \\|Δ\\| | mean \\|Δ\\| c_l / ln c_d / c_m |")
    lines = [PLANTS_BEGIN, header, "|---|---:|---:|---:|---:|---:|---:|"]
    v = json.loads(path.read_text()).get("viscous_vs_xfoil") if path.exists() else None
    if v is None or "all" not in v:
        why = (v or {}).get("xfoil", {}).get("skipped") or f"no `viscous_vs_xfoil` in `{path.name}`"
        lines.append(f"| not measured ({why}) |" + " |" * 6)
    else:
        lines += ["| " + " | ".join(row) + " |" for row in plants_rows(v)]
        nf, xf = v["neuralfoil"], v["xfoil"]
        lines += ["", f"Re {v['reynolds']:.0e}, Mach {v['mach']:g}, NeuralFoil `{v['model_size']}`"
                  f" against XFOIL (`ITER {v['xfoil_iter']}`, {v['xfoil_panels']}). Throughput: "
                  f"NeuralFoil {nf['points_per_s']:,.0f} points/s (warm; its first call, imports "
                  f"included, {nf['first_call_s']:.1f} s), XFOIL {xf['points_per_s']:,.1f} "
                  f"points/s ({xf['parallel']} processes at a time, {xf['processes']} in all, "
                  f"start-up included; {xf['timed_out_jobs']} timed out): "
                  f"{v['speed_ratio']:,.0f}×."]
    lines.append(PLANTS_END)
    return "\n".join(lines)


def render_min_drag(bench_dir: Path = BENCHMARKS) -> str:
    """The minimum-drag table (with its markers) from bench_dir/plants.json's `min_drag`."""
    path = Path(bench_dir) / "plants.json"
    header = ("| experiment | state | c_d min over the goal set (where) | c_d where the agent "
              "ends, per seed | excess, worst seed | composite success per seed | mean "
              "(Q* ceiling) | states | cold run |")
    lines = [MIN_DRAG_BEGIN, header, "|---|---|---|---|---:|---|---|---:|---:|"]
    v = json.loads(path.read_text()).get("min_drag") if path.exists() else None
    if not v:
        lines.append(f"| not measured (no `min_drag` in `{path.name}`) |" + " |" * 8)
    for name, r in (v or {}).items():
        if not isinstance(r, dict) or "reference" not in r:  # machine, benchmark_s
            continue
        ref = r["reference"]
        where = ", ".join(f"{k} {x:.3g}" for k, x in ref["at"].items())
        face = "; on the face " + ", ".join(ref["on_faces"]) if ref["on_faces"] else "; inside"
        ends = " / ".join(f"{s['mean']:.5f}" for s in r["seeds"])
        comp = " / ".join(f"{c:.3f}" for c in r["composite"]["per_seed"])
        ceiling = "" if r["ceiling"] is None else f" ({r['ceiling']['mean']:.3f})"
        lines.append(f"| `{name}` | {', '.join(r['axes'])} | {ref['minimum']:.5f} ({where}{face}) "
                     f"| {ends} | {r['worst_mean_excess'] * 100:.2f} % | {comp} | "
                     f"{r['composite']['mean']:.3f}{ceiling} | {r['states']:,} | "
                     f"{r['wall_s_cold']:.0f} s |")
    lines.append(MIN_DRAG_END)
    return "\n".join(lines)


def render_precision(bench_dir: Path = BENCHMARKS) -> str:
    """The precision experiment's row (with its markers) from bench_dir/precision.json."""
    path = Path(bench_dir) / "precision.json"
    lines = [PRECISION_BEGIN,
             "| final band | panels | c_l vs converged reference (worst of the checked states) "
             "| states / state-action pairs | composite success per seed | mean (Q* ceiling) | "
             "cold run |", "|---:|---|---:|---:|---|---|---:|"]
    if not path.exists():
        lines.append("| not measured (no `precision.json`) |" + " |" * 6)
    else:
        v = json.loads(path.read_text())
        check, comp, ceiling = v["table_vs_reference"], v["composite"], v["ceiling"]
        q_star = "-" if ceiling is None else f"{ceiling['mean']:.3f}"
        lines.append(
            f"| ±{v['final_band']:.1e} | {' / '.join(map(str, v['n_panels']))} | "
            f"{check['max_abs']:.1e} ({check['points']} states) | {v['states']:,} / "
            f"{v['state_action_pairs']:,} | "
            + " / ".join(f"{c:.3f}" for c in comp["per_seed"])
            + f" | {comp['mean']:.3f} ({q_star}) | {v['wall_s_cold']:.0f} s |")
    lines.append(PRECISION_END)
    return "\n".join(lines)


def _failures(f: dict | str) -> str:
    """Where a test's failed runs ended: the step cap and the faces left through, most first."""
    if isinstance(f, str):
        return f
    if f.get("exact"):  # the hierarchy's: probabilities of the exact absorbing chain
        cap = max(range(len(f["step_cap_by_level"])), key=lambda j: f["step_cap_by_level"][j])
        out = max(range(len(f["left_domain_by_level"])),
                  key=lambda j: f["left_domain_by_level"][j])
        return (f"exactly {f['failure']:.2%}: step cap {f['step_cap']:.2%} (mostly level "
                f"{cap + 1}), out of the box {f['left_domain']:.2%} (random steps "
                f"{f['left_domain_random']:.2%}, mostly level {out + 1})")
    faces = sorted(f["left_domain_faces"].items(), key=lambda kv: -kv[1])
    parts = [f"{n} {face}" for face, n in faces[:3]]
    if len(faces) > 3:
        parts.append(f"{sum(n for _, n in faces[3:])} other faces")
    return (f"{f['runs'] - f['success']} of {f['runs']:,}: step cap {f['step_cap']}, out of "
            f"the box {f['left_domain']} ({', '.join(parts) or 'none'})")


def render_function_approximation(bench_dir: Path = BENCHMARKS) -> str:
    """The 4-D hierarchy, DQN and PPO rows (with markers) from function_approximation.json."""
    path = Path(bench_dir) / "function_approximation.json"
    lines = [FA_BEGIN,
             "| agent | success per seed | mean [95 % CI] | transitions per seed | plant "
             "evaluations | learning / whole run | where the test's runs fail (seeds 0-4) |",
             "|---|---|---|---:|---:|---:|---|"]
    if not path.exists():
        lines.append("| not measured (no `function_approximation.json`) |" + " |" * 6)
    else:
        for r in json.loads(path.read_text())["rows"]:
            s = r["success"]
            ceiling = "" if not r.get("ceiling") else f" (Q* {r['ceiling']['mean']:.3f})"
            lines.append(
                f"| {r['agent']} | " + " / ".join(f"{c:.3f}" for c in s["per_seed"])
                + f" | {s['mean']:.3f} [{s['lower']:.3f}, {min(s['upper'], 1.0):.3f}]{ceiling} | "
                f"{r['transitions_per_seed']:,.0f} | {r['plant_evaluations']:,} | "
                f"{r['learning_s']:.0f} s / {r['wall_s']:.0f} s | {_failures(r['failures'])} |")
    lines.append(FA_END)
    return "\n".join(lines)


def _times(r: dict) -> str:
    t = (r["settling_median_s"], r["settling_p90_s"], r["settling_max_s"])
    return " / ".join("–" if x is None else f"{x:.1f}" for x in t)


def _cl(x: float | None) -> str:
    return "–" if x is None else f"{x:.1e}"


def operational_nd_rows(d: dict) -> list[list[str]]:
    """One row per four_dof flight batch, per sequence and per segment of it."""
    rows = []
    for name, r in d.items():
        if not isinstance(r, dict) or "tabu" not in r:  # targets, machine, benchmark_s
            continue
        how = f"{r['tabu']} / {r['cl_interpolation']}"
        if "segments" not in r:
            rows.append([f"`{name}`", how, "", f"{r['settled']:.3f} ({r['agent_success']:.3f})",
                         _times(r), _cl(r["cl_table_vs_panel_max_abs"])])
            continue
        seeds = " / ".join(f"{x:.3f}" for x in r["success_per_seed"])
        target = ""
        if name == "four_dof_sequence":
            ok = r["success"] >= d["targets"]["four_dof_sequence_success"]
            target = f"; ≥ {d['targets']['four_dof_sequence_success']:.2f}: {_met(ok)}"
        rows.append([f"`{name}`", how, " → ".join(f"{g:g}" for g in r["goals"]),
                     f"**{r['success']:.3f}** ({r['agent_success']:.3f}); seeds {seeds}{target}",
                     "", ""])
        for k, (g, dwell, s) in enumerate(zip(r["goals"], r["dwell_s"], r["segments"],
                                              strict=True)):
            rows.append(["", "", f"segment {k + 1}: {g:g}, {dwell:g} s",
                         f"{s['settled']:.3f} ({s['agent_success']:.3f})", _times(s),
                         _cl(s["cl_table_vs_panel_max_abs"])])
    return rows


def render_operational_nd(bench_dir: Path = BENCHMARKS) -> str:
    """The N-D operational table (with its markers) from bench_dir/operational_nd.json."""
    path = Path(bench_dir) / "operational_nd.json"
    header = ("| run | tabu / c_l | goals (dwell) | settled (ε = 0 agent) | settling median / "
              "p90 / max (s) | table-vs-plant c_l max |")
    lines = [OPERATIONAL_BEGIN, header, "|---|---|---|---|---|---:|"]
    if not path.exists():
        lines.append(f"| not measured (no `{path.name}`) |" + " |" * 5)
    else:
        lines += ["| " + " | ".join(row) + " |"
                  for row in operational_nd_rows(json.loads(path.read_text()))]
    lines.append(OPERATIONAL_END)
    return "\n".join(lines)


class Table(NamedTuple):
    """A rendered table: the file it lives in, its markers and its renderer."""

    path: Path
    begin: str
    end: str
    render: Callable[[Path], str]


TABLES = (Table(PERFORMANCE, BEGIN, END, render), Table(RESULTS, NDIM_BEGIN, NDIM_END, render_ndim),
          Table(RESULTS, BOUND_BEGIN, BOUND_END, render_bound),
          Table(PLANTS, PLANTS_BEGIN, PLANTS_END, render_plants),
          Table(PLANTS, MIN_DRAG_BEGIN, MIN_DRAG_END, render_min_drag),
          Table(RESULTS, PRECISION_BEGIN, PRECISION_END, render_precision),
          Table(RESULTS, FA_BEGIN, FA_END, render_function_approximation),
          Table(OPERATIONAL, OPERATIONAL_BEGIN, OPERATIONAL_END, render_operational_nd))


def updated(text: str, table: str, begin: str = BEGIN, end: str = END) -> str:
    """text with its table between the markers replaced by table."""
    start, stop = text.find(begin), text.find(end)
    if start < 0 or stop < start:
        raise ValueError(f"no table markers ({begin!r} ... {end!r})")
    return text[:start] + table + text[stop + len(end):]


def stale(bench_dir: Path = BENCHMARKS) -> list[Path]:
    """The files whose committed table differs from the render of bench_dir."""
    return [t.path for t in TABLES
            if updated(text := t.path.read_text(), t.render(bench_dir), t.begin, t.end) != text]


def main(argv=None) -> int:
    """Render every table into docs/, or with --check only compare them."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="exit 1 if a table is stale")
    args = parser.parse_args(argv)
    if args.check:
        paths = stale()
        for path in paths:
            print(f"{path}'s table is stale: run python experiments/perf_table.py")
        return 1 if paths else 0
    write(render())
    for target in TABLES[1:]:
        _write(target, target.render(BENCHMARKS))
    return 0


def write(table: str) -> None:
    """Put `table` (a `render`) into docs/performance.md, if it differs from the one there."""
    _write(TABLES[0], table)


def _write(target: Table, table: str) -> None:
    text = target.path.read_text()
    new = updated(text, table, target.begin, target.end)
    if new != text:
        target.path.write_text(new)
        print(f"rewrote the table in {target.path}")


if __name__ == "__main__":
    sys.exit(main())
