"""The paper's numerical example end to end, in the order of its procedure.

`run_experiment(cfg, run_dir)` is what `experiments/run.py` calls: validate the config, build
the hierarchy (Sections III-IV), train every level by Q-learning (Eq. 1, Sec. VI) with the
single-resolution baseline beside them, measure the composite agent, the optimal policies'
score and the exact bound on success, say whether each level converged (one warning line per
level that did not), then write the summary, figures and tables. Each level's result is
checkpointed (atomically) as soon as it is finished, so a rerun in the same directory (or with
`resume=<dir>`) continues from the last finished level; since every random key is derived
from (seed, purpose, level), the resumed run is bit-identical to an uninterrupted one (its
`timings_s` are its own: the checkpointed levels' seconds are in `timings_s_resumed`).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import TYPE_CHECKING

import jax.numpy as jnp
import numpy as np

from multires_q.core import interrupt
from multires_q.core.io import write_json
from multires_q.core.rng import Purpose, purpose_keys
from multires_q.discretization import crosslevel
from multires_q.drivers import ceiling, training
from multires_q.drivers.training import LevelResult, shard_seeds
from multires_q.experiment import flights, optimum, single_resolution
from multires_q.experiment.provenance import (
    config_fingerprint,
    prepare_run_dir,
    provenance,
    result_config,
)
from multires_q.learning import composite
from multires_q.learning.level_env import level_tables
from multires_q.reporting import convergence, outputs, run_summary
from multires_q.settings import adapter, limits, schema
from multires_q.settings.plant_table import goal_fn, plant_table
from multires_q.settings.validation import validate

if TYPE_CHECKING:
    from collections.abc import Sequence

    import jax

    from multires_q.discretization.crosslevel import LevelMaps
    from multires_q.discretization.hierarchy import Level
    from multires_q.learning.level_env import EnvParams, LevelTables
    from multires_q.plants.base import OutputFn, Plant

log = logging.getLogger("multires_q")


def run_experiment(cfg: schema.Config, run_dir: Path, plant: Plant | None = None) -> dict:
    """Run (or continue) one experiment in `run_dir`; return the summary (also summary.json).

    `plant`: what the hierarchy morphs (default: the plant `cfg.plant` configures).
    """
    return run(cfg, run_dir, plant)[0]


def run(cfg: schema.Config, run_dir: Path, plant: Plant | None = None
        ) -> tuple[dict, list[Level], list[np.ndarray]]:
    """`run_experiment`, also returning the levels and each level's final Q [seeds, S, A]."""
    t_start = time.perf_counter()
    validate(cfg)
    guard = limits.check_start(cfg)  # sizes and memory, before any work (limits.SizeGuard)
    log.info("limits: %s states per level, memory %.3g GiB (%s); estimated so far %.3g GiB",
             f"{guard.max_states:,}", guard.memory.gib, guard.memory.source,
             guard.estimate()["total"])
    run_dir = prepare_run_dir(cfg, run_dir)
    fingerprint, seeds = config_fingerprint(cfg), adapter.seeds(cfg)
    table = plant_table(cfg, plant)  # the config against the plant, before any table
    lift = goal_fn(cfg, table)

    # 1. Discretization: every level's c_l table, pseudo-goals and region (Sections III-IV).
    with interrupt.phase("the c_l tables"):
        levels = adapter.build_levels(cfg, lift, check_size=guard)
    maps = crosslevel.level_maps(levels)
    write_json(run_dir / "run_config.json",  # the directory now belongs to this config
               {"fingerprint": fingerprint, "config": result_config(cfg)})
    for lv in levels:
        log.info("level %d: h = (%s), box %s, %s states, %d pseudo-goals (band ±%.6g)",
                 lv.level, limits.fmt_numbers(lv.grid.h),
                 limits.fmt_box(lv.grid.lower, lv.grid.upper), f"{lv.n_states:,}",
                 int(lv.pseudo_goals.sum()), lv.goal_band)
    # 2. The single-resolution baseline, beside the levels (it needs none of their results).
    base_job = single_resolution.start(cfg, run_dir, fingerprint, seeds, levels, lift)
    try:
        tables = [level_tables(lv) for lv in levels] if cfg.learner == "hierarchy" else []
        env_params = [adapter.env_params(lv.grid, cfg) for lv in levels]
        # 3. Q-learning level by level, each level checkpointed when finished.
        results = train_levels(cfg, run_dir, fingerprint, seeds, levels, tables, env_params,
                               maps) if cfg.learner == "hierarchy" else []
        # 4. The composite agent (the paper's star) and the optimal-policy ceiling.
        t0 = time.perf_counter()
        with interrupt.phase("the Monte Carlo test of the composite agent"):
            comp = composite_summary(cfg, seeds, tables, results, maps, env_params)
        optimal = None
        if results and not cfg.evaluation.ceiling_runs:
            optimal = ceiling.skipped("evaluation.ceiling_runs=0", None, None)
        elif results:
            ev = cfg.evaluation
            with interrupt.phase("the Monte Carlo test of the optimal policies"):
                optimal = ceiling.optimal_policy_success(
                    levels, tables, env_params, maps, gamma=cfg.agent.gamma,
                    q_dtype=cfg.agent.q_dtype, runs=ev.ceiling_runs,
                    random_action_prob=ev.random_action_prob, seed=cfg.seed,
                    progress=cfg.progress)
        bound = None
        if results:  # exact, and an upper bound on every table's success (Q*'s included)
            with interrupt.phase("the exact bound on success"):
                bound = ceiling.max_success_bounds(tables, env_params, maps,
                                                   cfg.evaluation.random_action_prob)
        best = None
        if results and cfg.evaluation.optimum:
            with interrupt.phase("the optimum of the goal set"):
                best = optimum.evaluate(cfg, table, levels, tables, results, maps, env_params)
        other_eval_s = time.perf_counter() - t0
        # 5. The operational stage: the composite agent flown through the morphing dynamics.
        with interrupt.phase("the operational stage"):
            flight = operational_stage(cfg, seeds, levels, maps, results, env_params, lift)
        with interrupt.phase("the figures and tables"):
            outputs.write_level_outputs(run_dir, cfg, levels, results, [
                initial_q(cfg, j, tables, results, maps) for j in range(len(results))])
            if flight is not None:  # needs no baseline: drawn while it may still train
                outputs.write_flight_outputs(run_dir, cfg, levels, flight)
    except BaseException:  # an error or a stop (interrupt.Interrupted): the baseline's thread
        if base_job is not None:  # stops at its own safe point; its checkpoint, if finished,
            base_job.join()  # is kept for a rerun: nothing is lost
        raise
    with interrupt.phase("the single-resolution baseline"):
        base = None if base_job is None else base_job.result()

    # 6. Summary, Table IV, Fig. 6, Q tables; summary.json last (its presence = complete).
    doc = run_summary.build_summary(
        cfg, fingerprint=fingerprint, seeds=seeds, levels=levels, level_params=env_params,
        results=results, base=base,
        base_learner=adapter.learner_settings(cfg, baseline=True).config,
        composite=comp, optimal=optimal, provenance=provenance(), resources=guard.report(),
        timings_s=run_summary.timings(table.seconds, results, base, other_eval_s),
        max_success=bound)
    for line in convergence.warning_lines(doc["convergence"]) if doc["convergence"] else []:
        log.warning(line)
    with interrupt.phase("the figures and tables"):
        outputs.write_outputs(run_dir, doc, levels, results, base, maps, cfg.figures)
    if flight is not None:
        doc["operational"] = flight.summary
    doc["plant"] = table.plant.describe()
    if best is not None:
        doc["optimum"] = best
    doc["timings_s"]["total"] = time.perf_counter() - t_start
    doc["complete"] = True
    write_json(run_dir / "summary.json", doc)
    log.info("done in %.1f s: composite success %s; states %d (single resolution %d); %s",
             doc["timings_s"]["total"], None if comp is None else f"{comp['mean']:.3f}",
             doc["multiresolution"]["states"], doc["single_resolution"]["states"], run_dir)
    return doc, list(levels), [np.asarray(r.q_final) for r in results]


def train_levels(cfg: schema.Config, run_dir: Path, fingerprint: str, seeds: Sequence[int],
                 levels: Sequence[Level], tables: Sequence[LevelTables],
                 env_params: Sequence[EnvParams], maps: LevelMaps) -> list[LevelResult]:
    """Train and evaluate every level in order, or load it from its checkpoint."""
    results: list[LevelResult] = []
    settings = adapter.learner_settings(cfg)
    for j, lv in enumerate(levels):
        path = training.checkpoint_path(run_dir, f"level_{lv.level}")
        res = training.load_checkpoint(path, fingerprint)
        if res is not None:
            log.info("level %d: loaded from checkpoint %s", lv.level, path)
        else:
            with interrupt.phase(f"learning level {lv.level}"):
                q_init = initial_q(cfg, j, tables, results, maps)
                train_keys = purpose_keys(seeds, Purpose.TRAIN, lv.level)
                res = training.train_and_evaluate(
                    tables[j], env_params[j], settings.agent, settings.config,
                    adapter.eval_settings(cfg), train_keys=train_keys,
                    eval_keys=purpose_keys(seeds, Purpose.EVAL, lv.level), q_init=q_init,
                    keep_snapshots=lv.n_states <= cfg.agent.snapshot_max_states,
                    progress=training.Progress(f"level {lv.level}/{len(levels)}", cfg.progress),
                    pad_states=training.shared_size([t.goal.shape[0] for t in tables]))
                training.save_checkpoint(path, res, fingerprint, result_config(cfg), train_keys)
        curve = run_summary.success_curve(res.episodes, res.success)
        log.info("level %d: final success %.3f, 98%% reached at %s episodes, "
                 "learn %.1f s, eval %.1f s", lv.level, curve[-1][1],
                 run_summary.episodes_to_target(curve), res.learn_s, res.eval_s)
        results.append(res)
    return results


def initial_q(cfg: schema.Config, j: int, tables: Sequence[LevelTables],
              results: Sequence[LevelResult], maps: LevelMaps) -> jax.Array | None:
    """Level j's initial table (`adapter.initial_q`), given the levels before it in `results`."""
    coarse = results[j - 1].q_final if j else None
    return adapter.initial_q(tables[j], cfg, coarse, maps.down[j])


def composite_summary(cfg: schema.Config, seeds: Sequence[int], tables: Sequence[LevelTables],
                      results: Sequence[LevelResult], maps: LevelMaps,
                      env_params: Sequence[EnvParams]) -> dict | None:
    """Monte Carlo success of the composite agent per seed, with its interval over seeds."""
    if not results:
        return None
    rate = composite.composite_success(
        shard_seeds(purpose_keys(seeds, Purpose.COMPOSITE, 0)), tables,
        shard_seeds([jnp.asarray(r.q_final) for r in results]), maps.up, maps.down, env_params,
        runs=cfg.evaluation.runs, random_action_prob=cfg.evaluation.random_action_prob)
    return run_summary.seed_interval(np.asarray(rate))


def operational_stage(cfg: schema.Config, seeds: Sequence[int], levels: Sequence[Level],
                      maps: LevelMaps, results: Sequence[LevelResult],
                      env_params: Sequence[EnvParams],
                      lift: OutputFn) -> flights.FlightReport | None:
    """The operational evaluation (`flights.evaluate`), timed; None when off or nothing learned."""
    if not (results and cfg.operational.enabled):
        return None
    t0 = time.perf_counter()
    # The c_l check's panel solves go through the table cache like every other table (keyed by
    # the exact points and panel settings, so a hit is the solver's own answer): a warm run
    # then traces and compiles no panel solver, about 1 s of its critical path. `direct`: the
    # solver itself, never the lattice fit, whatever `panel.fit` says.
    report = flights.evaluate(cfg, seeds, levels, maps, results, env_params,
                              goal_fn(cfg, lift.table, direct=True))
    report.summary["seconds"] = time.perf_counter() - t0
    s = report.summary
    median = s["settling_time_s"]["median"]  # None when no flight settled
    log.info("operational: %d flights, settled in the final band %.3f, settling time median "
             "%s s, table-vs-panel c_l %s (%.1f s)", s["seeds"] * s["runs_per_seed"],
             s["success_pooled"], None if median is None else f"{median:.3g}",
             None if s["cl_table_vs_panel"] is None else
             f"{s['cl_table_vs_panel']['max_abs']:.2g}", s["seconds"])
    return report
