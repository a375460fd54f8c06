"""The rendered tables of docs/: performance, N-D results and bound, plants, N-D flights.

    python experiments/perf_table.py            # rewrite every table in docs/
    python experiments/perf_table.py --check    # exit 1 if a committed table is stale

`benchmark.py` writes `benchmarks/*.json`; each table of `TABLES` names the doc it sits in,
the JSON files it reads (`Part`: one file, or one entry of it, and the function of the loaded
dict that gives its rows), its columns and their alignment. `render` loads the files, writes
the header and the rows, and for a file (or entry) that is absent one "not measured" row. The
performance table (docs/performance.md) has one or more rows per file: what was measured, the
anchor measured in the same run (XFOIL and older code for the panel, the NumPy loop for
learning, the run without loop kernels), and the target with whether it is met. The N-D results
table (docs/results.md) is `ndim.json`'s learning results; the bound table there is
`bound.json`'s composite agents against the best success any policy has under the test. The
plants tables (docs/plants.md) are `plants.json`'s NeuralFoil-vs-XFOIL differences and
minimum-drag runs; the precision table (docs/results.md) is `precision.json`, and the 4-D
function-approximation table there `function_approximation.json`. The N-D operational table
(docs/operational.md) is `operational_nd.json`'s flights and goal sequences in 3-D and 4-D.
Each table sits in its file between the markers its name gives (`Table.begin`, `Table.end`);
nothing else there is touched. `tests/test_docs.py` checks that the committed tables are this
render of the committed files.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "benchmarks"
DOCS = ROOT / "docs"

Rows = list[list[str]]


class NotMeasured(Exception):
    """A part's JSON is there but holds no measurement; the message says why."""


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



def plants_note(v: dict) -> str:
    """The plants table's conditions and both tools' throughput, below it."""
    nf, xf = v["neuralfoil"], v["xfoil"]
    return (f"Re {v['reynolds']:.0e}, Mach {v['mach']:g}, NeuralFoil `{v['model_size']}` against "
            f"XFOIL (`ITER {v['xfoil_iter']}`, {v['xfoil_panels']}). Throughput: NeuralFoil "
            f"{nf['points_per_s']:,.0f} points/s (warm; its first call, imports included, "
            f"{nf['first_call_s']:.1f} s), XFOIL {xf['points_per_s']:,.1f} points/s "
            f"({xf['parallel']} processes at a time, {xf['processes']} in all, start-up "
            f"included; {xf['timed_out_jobs']} timed out): {v['speed_ratio']:,.0f}×.")


def viscous_rows(v: dict) -> Rows:
    """`plants_rows`, or not measured where XFOIL was skipped (its reason)."""
    if "all" not in v:
        raise NotMeasured(v.get("xfoil", {}).get("skipped") or "")
    return plants_rows(v)


def min_drag_rows(v: dict) -> Rows:
    """One row per minimum-drag experiment: the minimum, where the agent ends, its success."""
    rows = []
    for name, r in v.items():
        if not isinstance(r, dict) or "reference" not in r:  # machine, benchmark_s
            continue
        ref = r["reference"]
        where = ", ".join(f"{k} {x:.3g}" for k, x in ref["at"].items())
        face = "; on the face " + ", ".join(ref["on_faces"]) if ref["on_faces"] else "; inside"
        ceiling = "" if r["ceiling"] is None else f" ({r['ceiling']['mean']:.3f})"
        rows.append([f"`{name}`", ", ".join(r["axes"]), f"{ref['minimum']:.5f} ({where}{face})",
                     " / ".join(f"{s['mean']:.5f}" for s in r["seeds"]),
                     f"{r['worst_mean_excess'] * 100:.2f} %",
                     " / ".join(f"{c:.3f}" for c in r["composite"]["per_seed"]),
                     f"{r['composite']['mean']:.3f}{ceiling}", f"{r['states']:,}",
                     f"{r['wall_s_cold']:.0f} s"])
    return rows


def precision_rows(v: dict) -> Rows:
    """The precision experiment's one row: band, panels, table error, size, success."""
    check, comp, ceiling = v["table_vs_reference"], v["composite"], v["ceiling"]
    q_star = "-" if ceiling is None else f"{ceiling['mean']:.3f}"
    return [[f"±{v['final_band']:.1e}", " / ".join(map(str, v["n_panels"])),
             f"{check['max_abs']:.1e} ({check['points']} states)",
             f"{v['states']:,} / {v['state_action_pairs']:,}",
             " / ".join(f"{c:.3f}" for c in comp["per_seed"]),
             f"{comp['mean']:.3f} ({q_star})", f"{v['wall_s_cold']:.0f} s"]]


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



def function_approximation_rows(d: dict) -> Rows:
    """The 4-D hierarchy, DQN and PPO: success, transitions, plant evaluations, failures."""
    rows = []
    for r in d["rows"]:
        s = r["success"]
        ceiling = "" if not r.get("ceiling") else f" (Q* {r['ceiling']['mean']:.3f})"
        rows.append([r["agent"], " / ".join(f"{c:.3f}" for c in s["per_seed"]),
                     f"{s['mean']:.3f} [{s['lower']:.3f}, {min(s['upper'], 1.0):.3f}]{ceiling}",
                     f"{r['transitions_per_seed']:,.0f}", f"{r['plant_evaluations']:,}",
                     f"{r['learning_s']:.0f} s / {r['wall_s']:.0f} s", _failures(r["failures"])])
    return rows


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



class Part(NamedTuple):
    """One JSON file of a table (`key`: one entry of it) and its rows (`note`: text below)."""

    source: str
    rows: Callable[[dict], Rows]
    key: str | None = None
    note: Callable[[dict], str] | None = None


@dataclass(frozen=True)
class Table:
    """A rendered table: its name (which gives its markers), doc, columns and parts.

    `align` has one letter per column: "l" (left, `---`) or "r" (right, `---:`).
    """

    name: str
    doc: Path
    columns: tuple[str, ...]
    align: str
    parts: tuple[Part, ...]

    def __post_init__(self):
        if len(self.align) != len(self.columns) or set(self.align) - {"l", "r"}:
            raise ValueError(f"table {self.name}: align {self.align!r} is not one l or r per "
                             f"column of {len(self.columns)}")

    @property
    def begin(self) -> str:
        sources = {part.source for part in self.parts}
        source = sources.pop() if len(sources) == 1 else ""
        return (f"<!-- {self.name}-table:begin (experiments/perf_table.py renders this from "
                f"benchmarks/{source}) -->")

    @property
    def end(self) -> str:
        return f"<!-- {self.name}-table:end -->"


def _row(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _part_lines(table: Table, part: Part, bench_dir: Path) -> list[str]:
    """A part's rows (and note), or one "not measured" row naming what is missing."""
    path = bench_dir / part.source
    data = json.loads(path.read_text()) if path.exists() else None
    if data is not None and part.key is not None:
        data = data.get(part.key) or None
    why = f"no `{part.key}` in `{part.source}`" if part.key else f"no `{part.source}`"
    try:
        if data is None:
            raise NotMeasured(why)
        lines = [_row(row) for row in part.rows(data)]
    except NotMeasured as missing:
        lead = [f"not measured ({missing or why})"]
        if len(table.parts) > 1:  # say which of the table's files
            lead.insert(0, Path(part.source).stem)
        return [_row(lead) + " |" * (len(table.columns) - len(lead))]
    return lines + (["", part.note(data)] if part.note else [])


def render(table: Table, bench_dir: Path = BENCHMARKS) -> str:
    """table with its markers, from the JSON files in bench_dir."""
    align = "|" + "|".join("---:" if a == "r" else "---" for a in table.align) + "|"
    lines = [table.begin, _row(list(table.columns)), align]
    for part in table.parts:
        lines += _part_lines(table, part, Path(bench_dir))
    return "\n".join([*lines, table.end])


ABS_DELTA = "\\|Δ\\|"  # |Δ| in a Markdown table cell
TABLES = {table.name: table for table in (
    Table("perf", DOCS / "performance.md",
          ("benchmark", "measured", "anchor, same run", "target"), "llll",
          (Part("panel.json", panel_rows), Part("learning.json", learning_rows),
           Part("run.json", run_rows), Part("sweep.json", sweep_rows),
           Part("ndim.json", ndim_rows))),
    Table("ndim", DOCS / "results.md",
          ("experiment", "states per level (distinct total)", "single resolution, Eq. 10",
           "state-action pairs kept", "episodes to 98 % per level",
           "final success per level (Q*)", "composite, 95 % interval", "composite with Q*",
           "targets"), "llrrlllrl", (Part("ndim.json", ndim_results_rows),)),
    Table("bound", DOCS / "results.md",
          ("experiment", "policy", "composite, Monte Carlo (95 % interval)",
           "composite, exact (seed range)", "each level alone, exact",
           "failure: off a face at random / greedily / step cap",
           "failure from starts on a face"), "llllllr", (Part("bound.json", bound_rows),)),
    Table("plants", DOCS / "plants.md",
          ("box", "points (XFOIL not converged)", f"c_l max / median {ABS_DELTA}",
           f"c_d max / median {ABS_DELTA}", "c_d relative max / median",
           f"c_m max / median {ABS_DELTA}",
           f"mean {ABS_DELTA} c_l / ln c_d / c_m"), "lrrrrrr",
          (Part("plants.json", viscous_rows, "viscous_vs_xfoil", plants_note),)),
    Table("min-drag", DOCS / "plants.md",
          ("experiment", "state", "c_d min over the goal set (where)",
           "c_d where the agent ends, per seed", "excess, worst seed",
           "composite success per seed", "mean (Q* ceiling)", "states", "cold run"),
          "llllrllrr", (Part("plants.json", min_drag_rows, "min_drag"),)),
    Table("precision", DOCS / "results.md",
          ("final band", "panels", "c_l vs converged reference (worst of the checked states)",
           "states / state-action pairs", "composite success per seed", "mean (Q* ceiling)",
           "cold run"), "rlrrllr", (Part("precision.json", precision_rows),)),
    Table("function-approximation", DOCS / "results.md",
          ("agent", "success per seed", "mean [95 % CI]", "transitions per seed",
           "plant evaluations", "learning / whole run",
           "where the test's runs fail (seeds 0-4)"), "lllrrrl",
          (Part("function_approximation.json", function_approximation_rows),)),
    Table("operational-nd", DOCS / "operational.md",
          ("run", "tabu / c_l", "goals (dwell)", "settled (ε = 0 agent)",
           "settling median / p90 / max (s)", "table-vs-plant c_l max"), "lllllr",
          (Part("operational_nd.json", operational_nd_rows),)),
)}


def updated(text: str, table: Table, rendered: str) -> str:
    """text with its table between table's markers replaced by rendered."""
    start, stop = text.find(table.begin), text.find(table.end)
    if start < 0 or stop < start:
        raise ValueError(f"no table markers ({table.begin!r} ... {table.end!r})")
    return text[:start] + rendered + text[stop + len(table.end):]


def stale(bench_dir: Path = BENCHMARKS) -> list[Table]:
    """The tables whose committed text differs from their render of bench_dir."""
    return [t for t in TABLES.values()
            if updated(text := t.doc.read_text(), t, render(t, bench_dir)) != text]


def write(table: Table, bench_dir: Path = BENCHMARKS) -> str:
    """Put table's render into its doc, if it differs from the one there; the render."""
    rendered = render(table, bench_dir)
    text = table.doc.read_text()
    new = updated(text, table, rendered)
    if new != text:
        table.doc.write_text(new)
        print(f"rewrote the {table.name} table in {table.doc}")
    return rendered


def main(argv=None) -> int:
    """Render every table into docs/, or with --check only compare them."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="exit 1 if a table is stale")
    args = parser.parse_args(argv)
    if args.check:
        tables = stale()
        for table in tables:
            print(f"{table.doc}'s {table.name} table is stale: "
                  "run python experiments/perf_table.py")
        return 1 if tables else 0
    for table in TABLES.values():
        write(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
