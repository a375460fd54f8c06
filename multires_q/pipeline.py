"""The paper's numerical example end to end: panel tables, levels, learning, evaluation, outputs.

`run_experiment(cfg, run_dir)` is what `experiments/run.py` calls. Each level's result is
checkpointed (atomically) as soon as it is finished, so a rerun in the same directory (or
with `resume=<dir>`) continues from the last finished level; since every random key is
derived from (seed, level), the resumed run is bit-identical to an uninterrupted one.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from multires_q import composite, evaluate, multires, planning, qlearning, stats, training
from multires_q import config as config_mod
from multires_q import env as env_mod
from multires_q.errors import ConfigError
from multires_q.grid import GridLevel, single_resolution_counts
from multires_q.io import save_npz, write_json, write_text
from multires_q.provenance import (
    config_fingerprint,
    prepare_run_dir,
    provenance,
    result_config,
)
from multires_q.rng import Purpose, ceiling_keys, purpose_keys
from multires_q.training import LevelResult, checkpoint_path, load_checkpoint, shard_seeds

log = logging.getLogger("multires_q")

PAPER_TABLE_IV = {"multiresolution": {"states": 8881, "state_action_pairs": 35524},
                  "single_resolution": {"states": 100651, "state_action_pairs": 402604}}
ACTION_NAMES_2D = ("+thickness", "-thickness", "+camber", "-camber")
SUCCESS_TARGET = 0.98
# Levels above this size get no optimal-policy ceiling (value iteration in NumPy).
_CEILING_MAX_STATES = 250_000


def enable_compilation_cache(path: str | None) -> None:
    """Persist XLA executables across runs (a warm rerun then skips most compile time)."""
    if not path:
        return
    import os

    path = str(Path(path).resolve())
    Path(path).mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", path)  # inherited by panel workers
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.1)


# ----------------------------------------------------------------------------- aerodynamics
def make_cl_fn(cfg: config_mod.Config, timings: dict):
    """`cl_fn(points[K, N]) -> cl[K]` over the configured axes, from the (cached) panel table."""
    from multires_q import panel

    a = cfg.airfoil
    fixed = {"thickness": a.thickness, "camber": a.camber,
             "camber_position": a.camber_position, "alpha_deg": a.alpha_deg}
    columns = [a.axes.index(name) if name in a.axes else None for name in config_mod.AXIS_NAMES]
    n_panels = (int(cfg.panel.n_panels) if cfg.panel.n_panels is not None
                else tuple(panel.DEFAULT_PANELS))

    def cl_fn(points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64)
        full = np.empty((len(points), 4))
        for k, (name, col) in enumerate(zip(config_mod.AXIS_NAMES, columns, strict=True)):
            full[:, k] = points[:, col] if col is not None else fixed[name]
        t0 = time.perf_counter()
        if cfg.panel.use_cache:
            from multires_q import cache

            cl = cache.cached_lift_table(full, cache_dir=cfg.panel.cache_dir, n_panels=n_panels)
        else:
            cl = panel.lift_table(full, n_panels=n_panels)
        timings["panel"] = timings.get("panel", 0.0) + time.perf_counter() - t0
        return np.asarray(cl, dtype=np.float64)

    return cl_fn


def seed_list(cfg) -> list[int]:
    """The seeds of this job: seed, seed+1, ..., seed+num_seeds-1."""
    return [cfg.seed + i for i in range(cfg.num_seeds)]


def train_and_evaluate(tables, env_params, cfg, seeds, *, episodes: int, train_tag: int,
                       eval_tag: int, level: int, keep_snapshots: bool, desc: str,
                       num_envs: int, q_init=None, bar_position: int = 0) -> LevelResult:
    """Train `num_seeds` learners on one grid and Monte Carlo evaluate every snapshot."""
    ag = cfg.agent
    lcfg = qlearning.LearnerConfig(num_envs=num_envs, episodes=episodes,
                                   record_every=ag.record_every, q_dtype=ag.q_dtype)
    aparams = qlearning.AgentParams(learning_rate=ag.learning_rate, gamma=ag.gamma,
                                    eps_start=ag.eps_start, eps_end=ag.eps_end)
    if q_init is None and ag.q_init != 0:
        q_init = jnp.full(tables.neighbors.shape, ag.q_init, lcfg.q_dtype)
    return training.train_and_evaluate(
        tables, env_params, aparams, lcfg,
        training.EvalSettings(cfg.evaluation.runs, cfg.evaluation.random_action_prob),
        train_keys=purpose_keys(seeds, train_tag, level),
        eval_keys=purpose_keys(seeds, eval_tag, level), q_init=q_init,
        keep_snapshots=keep_snapshots,
        progress=training.Progress(desc, cfg.progress, bar_position))


def _save_checkpoint(path, result, fingerprint, cfg, keys):
    training.save_checkpoint(path, result, fingerprint, result_config(cfg), keys)


def step_cap(grid: GridLevel, cfg) -> int:
    """Step cap (truncation) = step_cap_factor x the grid's diameter in steps."""
    return max(1, int(round(cfg.env.step_cap_factor * sum(n - 1 for n in grid.shape))))


def env_params_for(grid: GridLevel, cfg) -> env_mod.EnvParams:
    """The environment parameters of one grid: goal, boundary penalty and its step cap."""
    return env_mod.EnvParams(goal=cfg.goal.value, boundary_penalty=cfg.env.boundary_penalty,
                             max_steps=step_cap(grid, cfg))


# ----------------------------------------------------------------------------- summaries
def success_curve(episodes, success) -> list[list[float]]:
    """[[episodes, mean, lower, upper], ...] over seeds (see stats.summarize_over_seeds)."""
    mean, lower, upper = stats.summarize_over_seeds(np.asarray(success))
    return [[int(e), float(m), float(lo), float(hi)]
            for e, m, lo, hi in zip(episodes, mean, lower, upper, strict=True)]


def episodes_to_target(curve, target: float = SUCCESS_TARGET):
    """First recorded episode count whose mean success reaches `target`, or None."""
    for e, m, _, _ in curve:
        if m >= target:
            return int(e)
    return None


def steps_curve(result: LevelResult) -> list[float]:
    """Mean (over seeds) cumulative environment transitions of one learner at each snapshot."""
    return [float(v) for v in np.cumsum(result.chunk_steps, axis=1).mean(axis=0)]


def steps_to_target(curve, steps, target: float = SUCCESS_TARGET):
    """Mean environment transitions per learner when the mean success first reaches target."""
    for (_, m, _, _), n in zip(curve, steps, strict=True):
        if m >= target:
            return n
    return None


def baseline_num_envs(cfg) -> int:
    """Parallel environments of the single-resolution learner (default: num_envs)."""
    return cfg.baseline.num_envs if cfg.baseline.num_envs is not None else cfg.num_envs


def _clean(values) -> list[float]:
    """Floats rounded to 12 significant digits (0.5 * 0.2**2 prints as 0.02, not 0.0200...04)."""
    return [float(f"{v:.12g}") for v in values]


def _counts_dict(c) -> dict:
    return {"states": int(c.states), "state_action_pairs": int(c.state_actions)}


def table_iv(summary: dict) -> tuple[str, str]:
    """Table IV (states and state-action pairs) as Markdown and CSV, ours next to the paper's."""
    rows = [("Multiresolution (this run)", summary["multiresolution"]),
            ("Multiresolution (paper)", PAPER_TABLE_IV["multiresolution"]),
            ("Single-resolution (this run)", summary["single_resolution"]),
            ("Single-resolution (paper)", PAPER_TABLE_IV["single_resolution"])]
    rows += [(f"  level {lv['level']} (h = {', '.join(f'{h:g}' for h in lv['spacing'])})",
              lv) for lv in summary["levels"]]
    md = ["| | States | State-Action Pairs |", "|---|---:|---:|"]
    md += [f"| {name} | {r['states']:,} | {r['state_action_pairs']:,} |" for name, r in rows]
    csv = ["row,states,state_action_pairs"]
    csv += [f"\"{name.strip()}\",{r['states']},{r['state_action_pairs']}" for name, r in rows]
    return "\n".join(md) + "\n", "\n".join(csv) + "\n"


# ----------------------------------------------------------------------------- main
def _level_tables(level: multires.Level) -> env_mod.LevelTables:
    cl = np.where(level.region, level.cl, 0.0)  # NaN outside the region is never read
    return env_mod.make_tables(cl, level.pseudo_goals, level.region, level.neighbors())


def _baseline_grid(cfg, levels) -> GridLevel | None:
    """The finest spacing over the whole domain, if it divides the domain (else count only)."""
    a = cfg.airfoil
    try:
        return GridLevel(tuple(a.lower), tuple(a.upper), levels[-1].grid.h)
    except ConfigError as err:
        log.warning("single-resolution grid not trainable (%s); reporting its count only", err)
        return None


def build_levels(cfg: config_mod.Config, cl_fn=None) -> list[multires.Level]:
    """The configured hierarchy (Sections III-IV): every level's c_l table, pseudo-goals, region.

    `cl_fn` defaults to the cached panel table of `make_cl_fn`. A bad setting raises a
    ConfigError naming the config settings, before any learning.
    """
    a, d = cfg.airfoil, cfg.discretization
    bands = config_mod.level_bands(cfg)
    cl_fn = cl_fn if cl_fn is not None else make_cl_fn(cfg, {})
    try:
        return multires.build_hierarchy(
            tuple(a.lower), tuple(a.upper), tuple(d.h), d.g_f, d.M, cfg.goal.value,
            bands=bands, cl_fn=cl_fn, rule=d.rule)
    except ConfigError as err:  # name the config settings behind the function's arguments
        raise ConfigError(
            f"{err} [settings: discretization.h={list(d.h)}, discretization.g_f={d.g_f}, "
            f"discretization.M={d.M}, goal.value={cfg.goal.value}, goal.band/discretization."
            f"bands -> bands={[float(f'{b:.6g}') for b in bands]}]") from None


class _Background:
    """Run `fn(*args)` on a daemon thread (or inline); `result()` returns or re-raises."""

    def __init__(self, fn, *args, concurrent: bool = True):
        self._value = self._error = None
        if not concurrent:
            self._run(fn, args)
            self._thread = None
            return
        self._thread = threading.Thread(target=self._run, args=(fn, args), daemon=True,
                                        name=f"multires_q-{fn.__name__}")
        self._thread.start()

    def _run(self, fn, args):
        try:
            self._value = fn(*args)
        except BaseException as err:  # noqa: BLE001  re-raised in the caller's thread
            self._error = err

    def join(self) -> None:
        if self._thread is not None:
            self._thread.join()

    def result(self):
        self.join()
        if self._error is not None:
            raise self._error
        return self._value


def optimal_policy_success(cfg, levels, tables, params, maps) -> dict | None:
    """Monte Carlo success of Q* (`planning.optimal_q`) per level and for the composite agent.

    The same evaluation as the learned tables (random starts, `random_action_prob` random
    actions, step caps) with `evaluation.ceiling_runs` runs: the ceiling of the success
    curves, set by the random actions and the boundaries, not by learning.
    """
    if any(lv.n_states > _CEILING_MAX_STATES for lv in levels):
        log.info("optimal-policy ceiling skipped: a level has more than %d states",
                 _CEILING_MAX_STATES)
        return None
    ev = cfg.evaluation
    qs = [jnp.asarray(planning.optimal_q(t, p, cfg.agent.gamma), cfg.agent.q_dtype)
          for t, p in zip(tables, params, strict=True)]
    keys = ceiling_keys(cfg.seed, len(levels))
    per_level = [
        float(np.asarray(evaluate.success_rate(
            keys[j][None], t, q[None, None], p, runs=ev.ceiling_runs,
            random_action_prob=ev.random_action_prob))[0, 0])
        for j, (t, q, p) in enumerate(zip(tables, qs, params, strict=True))
    ]
    comp = float(np.asarray(composite.composite_success(
        keys[-1][None], tables, [q[None] for q in qs], list(maps.up[:-1]), list(maps.down[1:]),
        params, runs=ev.ceiling_runs, random_action_prob=ev.random_action_prob))[0])
    half = 1.96 * np.sqrt(comp * (1 - comp) / ev.ceiling_runs)  # binomial, normal approx.
    log.info("optimal policies: level success %s, composite %.4f (%d runs)",
             ", ".join(f"{x:.4f}" for x in per_level), comp, ev.ceiling_runs)
    return {"runs": ev.ceiling_runs, "levels": per_level,
            "composite": {"mean": comp, "lower": max(0.0, comp - half),
                          "upper": min(1.0, comp + half)}}


def _run_baseline(cfg, run_dir, fingerprint, seeds, base_grid, cl_fn, band) -> LevelResult:
    """Train and evaluate the single-resolution baseline (or load its checkpoint)."""
    a = cfg.airfoil
    path = checkpoint_path(run_dir, "single_resolution")
    base_res = load_checkpoint(path, fingerprint)
    if base_res is None:
        region = np.ones(base_grid.n_vertices, dtype=bool)
        base_cl = cl_fn(base_grid.vertices())
        base_goal = multires.pseudo_goals(base_cl, cfg.goal.value, band, region)
        if not base_goal.any():
            raise ConfigError(f"single-resolution grid: goal band ±{band:g} holds no "
                              f"vertex at h = {base_grid.h}")
        nb = base_grid.neighbors(region, tuple(a.lower), tuple(a.upper))
        tables = env_mod.make_tables(base_cl, base_goal, region, nb)
        env_params = env_params_for(base_grid, cfg)
        base_res = train_and_evaluate(
            tables, env_params, cfg, seeds, episodes=config_mod.baseline_episodes(cfg),
            train_tag=Purpose.BASELINE_TRAIN, eval_tag=Purpose.BASELINE_EVAL, level=0,
            keep_snapshots=cfg.baseline.save_snapshots, desc="single resolution",
            num_envs=baseline_num_envs(cfg), bar_position=1)
        _save_checkpoint(path, base_res, fingerprint, cfg,
                         purpose_keys(seeds, Purpose.BASELINE_TRAIN, 0))
    log.info("single resolution: final success %.3f after %d episodes",
             float(base_res.success[:, -1].mean()), int(base_res.episodes[-1]))
    return base_res


def run_experiment(cfg: config_mod.Config, run_dir) -> dict:
    """Run (or continue) one experiment in `run_dir`; return the summary (also summary.json)."""
    from multires_q import plots

    t_start = time.perf_counter()
    config_mod.validate(cfg)
    run_dir = prepare_run_dir(cfg, run_dir)
    enable_compilation_cache(cfg.compile_cache_dir)
    fingerprint = config_fingerprint(cfg)
    seeds = seed_list(cfg)
    timings = {"panel": 0.0, "learning": 0.0, "evaluation": 0.0}
    a = cfg.airfoil
    bands = config_mod.level_bands(cfg)

    # 1. Discretization: every level's panel table, pseudo-goals and region (Sections III-IV).
    cl_fn = make_cl_fn(cfg, timings)
    levels = build_levels(cfg, cl_fn)
    maps = multires.level_maps(levels)
    # The directory now belongs to this config (written only once every check has passed).
    write_json(run_dir / "run_config.json", {"fingerprint": fingerprint,
                                             "config": result_config(cfg)})
    counts = multires.hierarchy_counts(levels)
    single_counts = single_resolution_counts(tuple(a.lower), tuple(a.upper), levels[-1].grid.h)
    base_grid = _baseline_grid(cfg, levels) if cfg.baseline.enabled else None
    if base_grid is not None and base_grid.n_vertices > cfg.baseline.max_states:
        log.warning("single-resolution grid has %d states > baseline.max_states = %d: "
                    "reporting its count only", base_grid.n_vertices, cfg.baseline.max_states)
        base_grid = None
    for lv in levels:
        log.info("level %d: h = %s, box [%s, %s], %d states, %d pseudo-goals (band ±%g)",
                 lv.level, lv.grid.h, lv.grid.lower, lv.grid.upper, lv.n_states,
                 int(lv.pseudo_goals.sum()), lv.goal_band)

    # The single-resolution baseline does not depend on the levels: it trains beside them on a
    # second thread (JAX releases the GIL while it computes, and XLA:CPU runs each of these
    # programs on one core), so on 2 cores the levels add little to the run's wall time.
    # Its timings then overlap the levels': timings_s.total is the wall time.
    baseline = None
    if base_grid is not None:
        baseline = _Background(
            _run_baseline, cfg, run_dir, fingerprint, seeds, base_grid, cl_fn, bands[-1],
            concurrent=cfg.baseline.concurrent and cfg.multiresolution)

    try:
        # 2. Learning, level by level, each level checkpointed when finished.
        results: list[LevelResult] = []
        prev_q = None
        # Built once: used by training (levels not in a checkpoint) and by the composite agent.
        all_tables = [_level_tables(lv) for lv in levels] if cfg.multiresolution else []
        level_params = [env_params_for(lv.grid, cfg) for lv in levels]
        if cfg.multiresolution:
            for j, lv in enumerate(levels):
                path = checkpoint_path(run_dir, f"level_{lv.level}")
                res = load_checkpoint(path, fingerprint)
                if res is not None:
                    log.info("level %d: loaded from checkpoint %s", lv.level, path)
                else:
                    tables, env_params = all_tables[j], level_params[j]
                    q_init = None
                    if cfg.agent.init_from_coarser and prev_q is not None:
                        q_init = qlearning.init_from_coarser(jnp.asarray(prev_q),
                                                             jnp.asarray(maps.down[j]))
                    res = train_and_evaluate(
                        tables, env_params, cfg, seeds, episodes=cfg.agent.episodes_per_level,
                        train_tag=Purpose.TRAIN, eval_tag=Purpose.EVAL, level=lv.level,
                        keep_snapshots=lv.grid.n_vertices <= cfg.agent.snapshot_max_states,
                        desc=f"level {lv.level}/{len(levels)}", num_envs=cfg.num_envs,
                        q_init=q_init)
                    _save_checkpoint(path, res, fingerprint, cfg,
                                     purpose_keys(seeds, Purpose.TRAIN, lv.level))
                curve = success_curve(res.episodes, res.success)
                log.info("level %d: final success %.3f, 98%% reached at %s episodes, "
                         "learn %.1f s, eval %.1f s", lv.level, curve[-1][1],
                         episodes_to_target(curve), res.learn_s, res.eval_s)
                results.append(res)
                prev_q = res.q_final

        # 3. Composite multiresolution agent, value function and policy (Fig. 7).
        t0 = time.perf_counter()
        comp_summary = None
        if results:
            comp = composite.composite_success(
                shard_seeds(purpose_keys(seeds, Purpose.COMPOSITE, 0)), all_tables,
                shard_seeds([jnp.asarray(r.q_final) for r in results]),
                list(maps.up[:-1]), list(maps.down[1:]),
                level_params, runs=cfg.evaluation.runs,
                random_action_prob=cfg.evaluation.random_action_prob)
            mean, lower, upper = stats.summarize_over_seeds(np.asarray(comp)[:, None])
            comp_summary = {"mean": float(mean[0]), "lower": float(lower[0]),
                            "upper": float(upper[0]),
                            "per_seed": [float(c) for c in np.asarray(comp)]}
        optimal = None
        if results and cfg.evaluation.ceiling_runs:
            optimal = optimal_policy_success(cfg, levels, all_tables, level_params, maps)
        timings["evaluation"] += time.perf_counter() - t0
        _write_level_outputs(run_dir, cfg, levels, results, maps, plots)
    except Exception:
        if baseline is not None:  # its checkpoint is kept for a rerun: nothing is lost
            baseline.join()
        raise

    # 4. The single-resolution baseline (same total episode budget), then the outputs.
    base_res = None if baseline is None else baseline.result()
    timings["learning"] += sum(r.learn_s for r in results) + (base_res.learn_s if base_res else 0)
    timings["evaluation"] += sum(r.eval_s for r in results) + (base_res.eval_s if base_res else 0)
    env_steps = sum(r.env_steps for r in results) + (base_res.env_steps if base_res else 0)
    level_rows = []
    for j, lv in enumerate(levels):
        row = {"level": lv.level, "spacing": _clean(lv.grid.h), "lower": _clean(lv.grid.lower),
               "upper": _clean(lv.grid.upper), "goal_band": _clean([lv.goal_band])[0],
               "states": lv.n_states, "state_action_pairs": lv.n_states * lv.grid.n_actions,
               "pseudo_goals": int(lv.pseudo_goals.sum()), "step_cap": step_cap(lv.grid, cfg),
               "episodes": cfg.agent.episodes_per_level if results else 0,
               "success_curve": [], "episodes_to_98": None,
               "optimal_policy_success": optimal["levels"][j] if optimal else None}
        if results:
            row["success_curve"] = success_curve(results[j].episodes, results[j].success)
            row["episodes_to_98"] = episodes_to_target(row["success_curve"])
            row["env_steps"] = results[j].env_steps
            row["env_steps_curve"] = steps_curve(results[j])
            row["env_steps_to_98"] = steps_to_target(row["success_curve"], row["env_steps_curve"])
        level_rows.append(row)
    multi = _counts_dict(counts)
    if all(lv.region.all() for lv in levels):
        multi["states_eq8"] = int(multires.hierarchy_counts_formula(levels).states)
    multi["paper"] = PAPER_TABLE_IV["multiresolution"]
    multi["fraction_of_single"] = counts.states / single_counts.states
    single = _counts_dict(single_counts)
    single["paper"] = PAPER_TABLE_IV["single_resolution"]
    single["trained"] = base_res is not None
    if base_res is not None:
        single["episodes"] = int(base_res.episodes[-1])
        single["success_curve"] = success_curve(base_res.episodes, base_res.success)
        single["episodes_to_98"] = episodes_to_target(single["success_curve"])
        single["env_steps"] = base_res.env_steps
        single["env_steps_curve"] = steps_curve(base_res)
        single["env_steps_to_98"] = steps_to_target(single["success_curve"],
                                                    single["env_steps_curve"])
        single["num_envs"] = baseline_num_envs(cfg)
    timings["levels_learning"] = [r.learn_s for r in results]
    timings["levels_evaluation"] = [r.eval_s for r in results]
    if base_res is not None:
        timings["single_resolution_learning"] = base_res.learn_s
    timings["total"] = time.perf_counter() - t_start
    summary = {
        "complete": False, "config_fingerprint": fingerprint, "name": cfg.name,
        "goal": cfg.goal.value, "final_goal_band": bands[-1], "levels": level_rows,
        "composite_success": comp_summary, "optimal_policy": optimal,
        "multiresolution": multi, "single_resolution": single,
        "timings_s": timings,
        # With the baseline beside the levels their timings overlap (total is the wall time).
        "baseline_concurrent": bool(base_res is not None and cfg.baseline.concurrent
                                    and cfg.multiresolution),
        "throughput": {
            "env_steps": env_steps,
            "env_steps_per_s": env_steps / timings["learning"] if timings["learning"] else None},
        "seeds": seeds, "config": config_mod.to_dict(cfg), "provenance": provenance(),
    }
    _write_outputs(run_dir, summary, levels, results, base_res, maps, plots)
    summary["timings_s"]["total"] = time.perf_counter() - t_start
    summary["complete"] = True
    write_json(run_dir / "summary.json", summary)  # last: its presence means "complete"
    log.info("done in %.1f s: composite success %s; states %d (single resolution %d); %s",
             summary["timings_s"]["total"], None if comp_summary is None else
             f"{comp_summary['mean']:.3f}", counts.states, single_counts.states, run_dir)
    return summary


def _write_level_outputs(run_dir, cfg, levels, results, maps, plots):
    """The outputs that need only the levels (written while the baseline may still train)."""
    lv1 = levels[0]
    pts = lv1.grid.vertices()
    header = ",".join(cfg.airfoil.axes) + ",cl"
    rows = [",".join(f"{v:.6g}" for v in p) + f",{c:.8f}" for p, c in zip(pts, lv1.cl, strict=True)]
    write_text(run_dir / "cl_level1.csv", header + "\n" + "\n".join(rows) + "\n")
    if levels[0].grid.ndim == 2:
        plots.plot_levels(levels, run_dir / "levels.png", labels=_labels(cfg))
        x, y, cl = _display_grid(cfg, levels)
        plots.plot_cl_map(x, y, cl, cfg.goal.value, run_dir / "cl_map.png", labels=_labels(cfg))
        if results:
            value, policy = _value_policy_grid(levels, results, x, y)
            plots.plot_value_policy(x, y, value, policy, cl, cfg.goal.value,
                                    run_dir / "fig7_value_policy.png", labels=_labels(cfg),
                                    action_names=list(ACTION_NAMES_2D))


def _write_outputs(run_dir, summary, levels, results, base_res, maps, plots):
    """Table IV, Fig. 6 and the Q tables (each file written atomically)."""
    md, csv = table_iv(summary)
    write_text(run_dir / "table4.md", md)
    write_text(run_dir / "table4.csv", csv)
    plots.plot_success(summary, run_dir / "fig6_success.png")
    arrays = {}
    for lv, res in zip(levels, results, strict=False):
        arrays[f"level{lv.level}_q"] = res.q_final
        if res.snapshots is not None:
            arrays[f"level{lv.level}_snapshots"] = res.snapshots
        arrays[f"level{lv.level}_episodes"] = res.episodes
        arrays[f"level{lv.level}_success"] = res.success
        arrays[f"level{lv.level}_region"] = lv.region
        arrays[f"level{lv.level}_pseudo_goals"] = lv.pseudo_goals
        arrays[f"level{lv.level}_up"] = maps.up[lv.level - 1]
        arrays[f"level{lv.level}_down"] = maps.down[lv.level - 1]
    if base_res is not None:
        arrays["single_q"] = base_res.q_final
        arrays["single_success"] = base_res.success
        arrays["single_episodes"] = base_res.episodes
        if base_res.snapshots is not None:
            arrays["single_snapshots"] = base_res.snapshots
    if arrays:
        save_npz(run_dir / "q_tables.npz", config_json=np.str_(json.dumps(summary["config"])),
                 seeds=np.asarray(summary["seeds"]), **arrays)


def _labels(cfg):
    units = {"thickness": "thickness (% chord)", "camber": "camber (% chord)",
             "camber_position": "max-camber position (x/c)", "alpha_deg": "alpha (deg)"}
    return tuple(units[name] for name in cfg.airfoil.axes)


def _display_grid(cfg, levels):
    """A plotting grid over the whole domain at the finest spacing (capped at ~400 x 400)."""
    a = cfg.airfoil
    axes = []
    for i in range(2):
        n = int(round((a.upper[i] - a.lower[i]) / levels[-1].grid.h[i])) + 1
        axes.append(np.linspace(a.lower[i], a.upper[i], min(n, 401)))
    x, y = axes
    pts = np.stack(np.meshgrid(x, y, indexing="ij"), axis=-1).reshape(-1, 2)
    level_idx, vertex_idx = multires.locate(levels, pts)
    cl = np.empty(len(pts))
    for j, lv in enumerate(levels):
        sel = level_idx == j
        cl[sel] = lv.cl[vertex_idx[sel]]
    return x, y, cl.reshape(len(x), len(y))


def _value_policy_grid(levels, results, x, y):
    """V (Eq. 14) and greedy policy (Eq. 15) of seed 0, each point from its finest level."""
    pts = np.stack(np.meshgrid(x, y, indexing="ij"), axis=-1).reshape(-1, 2)
    level_idx, vertex_idx = multires.locate(levels, pts)
    value = np.full(len(pts), np.nan)
    policy = np.full(len(pts), np.nan)
    for j, res in enumerate(results):
        sel = level_idx == j
        q = res.q_final[0][vertex_idx[sel]]
        value[sel] = q.max(axis=-1)
        pol = q.argmax(axis=-1).astype(float)
        pol[np.all(q == 0, axis=-1)] = np.nan  # never updated: no policy to show
        policy[sel] = pol
    shape = (len(x), len(y))
    return value.reshape(shape), policy.reshape(shape)
