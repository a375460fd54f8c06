"""A goal sequence: one hierarchy per lift requirement, flown one after the other.

`run_goal_sequence(cfg, run_dir)` is what `experiments/run.py experiment=paper_sequence` runs
(`operational.goals` set): it checks every goal against the c_l range the domain reaches
(level-1 vertices) and builds every goal's hierarchy before any learning, trains one
hierarchy per distinct goal (in sequence: levels 2..M have goal-dependent boxes, so their
tables do not stack into one vmapped batch), then flies a batch of starts through the whole
sequence. Segment k flies goal k's composite agent for `dwell_s[k]` seconds from where
segment k-1 left each airfoil (shape and actuator state); its shape is mapped to the level
and vertex it belongs to (`crosslevel.locate`, `flight.locate_starts`), which the actuator
first settles onto. Reported: per-segment settling (the final band around that segment's
goal), and the success of the whole sequence (settled at the end of every segment).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from typing import TYPE_CHECKING

import jax
import numpy as np

from multires_q.core.errors import ConfigError
from multires_q.core.io import write_json
from multires_q.core.rng import Purpose, purpose_keys
from multires_q.discretization import crosslevel
from multires_q.discretization.grid import GridLevel
from multires_q.experiment import flights, pipeline
from multires_q.experiment.provenance import (
    config_fingerprint,
    prepare_run_dir,
    provenance,
    result_config,
)
from multires_q.learning.level_env import level_tables
from multires_q.operational import flight, summary
from multires_q.reporting import outputs
from multires_q.settings import adapter, limits, schema
from multires_q.settings.plant_table import goal_fn, goal_table
from multires_q.settings.validation import validate

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence
    from pathlib import Path

    from multires_q.discretization.crosslevel import LevelMaps
    from multires_q.discretization.hierarchy import Level
    from multires_q.drivers.training import LevelResult
    from multires_q.learning.level_env import EnvParams, LevelTables

log = logging.getLogger("multires_q")


def goal_config(cfg: schema.Config, goal: float) -> schema.Config:
    """The run's config with the learning goal g set to `goal` (and no goal sequence)."""
    op = dataclasses.replace(cfg.operational, goals=None, dwell_s=None)
    return dataclasses.replace(cfg, goal=dataclasses.replace(cfg.goal, value=float(goal)),
                               operational=op)


def check_goals_reachable(cfg: schema.Config,
                          cl_fn: Callable[[np.ndarray], np.ndarray]) -> tuple[float, float]:
    """Every goal within the c_l range of the level-1 vertices, else a ConfigError naming it."""
    a = cfg.airfoil
    grid = GridLevel(tuple(a.lower), tuple(a.upper), tuple(cfg.discretization.h))
    cl = np.asarray(cl_fn(grid.vertices()))
    lo, hi = float(cl.min()), float(cl.max())
    for k, g in enumerate(cfg.operational.goals):
        if not lo <= g <= hi:
            raise ConfigError(
                f"operational.goals[{k}]={g} is outside the {cfg.goal.output} range "
                f"[{lo:.4g}, {hi:.4g}] the domain reaches (level-1 vertices of the "
                f"{'/'.join(a.axes)} box {list(a.lower)} to {list(a.upper)})")
    return lo, hi


def dwell_times(cfg: schema.Config) -> list[float]:
    """Seconds per goal: `operational.dwell_s`, or `horizon_s` each."""
    op = cfg.operational
    return list(op.dwell_s) if op.dwell_s is not None else [op.horizon_s] * len(op.goals)


def run_goal_sequence(cfg: schema.Config, run_dir: Path) -> dict:
    """Learn one hierarchy per distinct goal, fly the sequence, write summary and figure."""
    t_start = time.perf_counter()
    validate(cfg)
    if not cfg.operational.goals:
        raise ConfigError("operational.goals must list the goal sequence, got "
                          f"{cfg.operational.goals!r}")
    goals, dwell = [float(g) for g in cfg.operational.goals], dwell_times(cfg)
    distinct = list(dict.fromkeys(goals))
    cfgs = {g: goal_config(cfg, g) for g in distinct}
    # Sizes and memory of every goal's hierarchy, before any work (as `pipeline` does).
    guards = {g: limits.check_start(cfgs[g]) for g in distinct}
    run_dir = prepare_run_dir(cfg, run_dir)
    fingerprint, seeds, lift = config_fingerprint(cfg), adapter.seeds(cfg), goal_table(cfg)
    reach = check_goals_reachable(cfg, lift)
    # Every hierarchy first, so an empty band of any goal fails before any learning.
    hier = {g: adapter.build_levels(cfgs[g], lift, check_size=guards[g]) for g in distinct}
    write_json(run_dir / "run_config.json", {"fingerprint": fingerprint,
                                             "config": result_config(cfg)})
    learned = {}
    for k, g in enumerate(distinct):
        levels = hier[g]
        maps = crosslevel.level_maps(levels)
        tables = [level_tables(lv) for lv in levels]
        env_params = [adapter.env_params(lv.grid, cfgs[g]) for lv in levels]
        sub = run_dir / f"goal_{k + 1}"
        sub.mkdir(exist_ok=True)
        results = pipeline.train_levels(cfgs[g], sub, config_fingerprint(cfgs[g]), seeds, levels,
                                        tables, env_params, maps)
        comp = pipeline.composite_summary(cfgs[g], seeds, tables, results, maps, env_params)
        learned[g] = (levels, maps, tables, env_params, results, comp)
        log.info("goal %g: composite success %.3f", g, comp["mean"])
    t_fly = time.perf_counter()
    segs, report = fly_sequence(cfg, seeds, goals, dwell, learned)
    fly_s = time.perf_counter() - t_fly
    outputs.write_flight_outputs(run_dir, cfg, hier[goals[0]], report, name="goal_sequence")
    settled = np.stack([s.settled for s in segs])  # [K, B, R]
    whole = settled.all(axis=0)
    agent = np.stack([np.asarray(s.final.success) for s in segs]).all(axis=0)
    direct = goal_fn(cfg, lift.table, direct=True)  # the plant itself checks the table c_l
    doc = {
        "complete": False, "config_fingerprint": fingerprint, "name": cfg.name,
        "goals": goals, "dwell_s": dwell, "reachable_cl": list(reach), "seeds": list(seeds),
        "composite_success": {str(g): learned[g][5] for g in distinct},
        "sequence": {
            "runs_per_seed": int(whole.shape[1]),
            "success": summary.fraction_stats(whole.mean(axis=1)),
            "success_pooled": float(whole.mean()),
            # the epsilon = 0 agent reached a finest pseudo-goal in every segment
            "agent_success": summary.fraction_stats(agent.mean(axis=1)),
            "segments": [{"goal": g, "dwell_s": d, "final_band": learned[g][0][-1].goal_band,
                          **summary.summarize_flights(s),
                          "cl_table_vs_panel": flights.check_cl(s, cfg, direct)}
                         for g, d, s in zip(goals, dwell, segs, strict=True)],
        },
        "timings_s": {"panel": lift.table.seconds, "flights": fly_s},
        "config": schema.to_dict(cfg), "provenance": provenance(),
    }
    doc["timings_s"]["total"] = time.perf_counter() - t_start
    doc["complete"] = True
    write_json(run_dir / "summary.json", doc)
    log.info("goal sequence %s: whole-sequence success %.3f, per-segment settled %s; %.1f s; %s",
             goals, doc["sequence"]["success_pooled"],
             [round(s["success_pooled"], 3) for s in doc["sequence"]["segments"]],
             doc["timings_s"]["total"], run_dir)
    return doc


def fly_sequence(
    cfg: schema.Config,
    seeds: Sequence[int],
    goals: Sequence[float],
    dwell: Sequence[float],
    learned: dict[float, tuple[Sequence[Level], LevelMaps, Sequence[LevelTables],
                               Sequence[EnvParams], Sequence[LevelResult], dict | None]],
) -> tuple[list[summary.Flights], flights.FlightReport]:
    """Fly every segment from the end of the previous one; (Flights per segment, FlightReport).

    Args:
      goals, dwell: the goal g and the seconds of each segment, [K] each.
      learned: {goal: (levels, maps, tables, env_params, final results, composite success)}.

    Returns:
      (one Flights per segment, leaves [seeds, operational.starts, ...]; the FlightReport
      of the plotted flights, the segments end to end).
    """
    op = cfg.operational
    segs = []
    state = None
    for k, (g, d) in enumerate(zip(goals, dwell, strict=True)):
        levels, maps, tables, env_params, results, _ = learned[g]
        ft = flight.flight_tables(levels, maps)
        keys = purpose_keys(seeds, Purpose.OPERATIONAL, k + 1)
        fresh, step_keys, n_start = flight.start_states(ft, tables[0], keys, op.starts,
                                                        op.actuator)
        if state is None:
            state = fresh
        else:  # where the previous segment left each airfoil, on this goal's hierarchy
            x = np.asarray(state.act.x).reshape(-1, state.act.x.shape[-1])
            level, vertex = flight.locate_starts(levels, ft, x)
            shape = state.level.shape
            state = flight.continue_states(ft, state, level.reshape(shape),
                                           vertex.reshape(shape))
        config, params = adapter.flight_settings(cfg, env_params, n_start, duration_s=d)
        q = flight.stack_q([r.q_final for r in results])
        f = summary.fly_from(ft, q, step_keys, state, params, config, g, levels[-1].goal_band)
        segs.append(f)
        state = f.final
    n = min(op.plot_runs, op.starts)
    offsets = np.cumsum([0.0, *[s.times[-1] for s in segs[:-1]]])
    times = np.concatenate([s.times + o for s, o in zip(segs, offsets, strict=True)])
    cat = [np.concatenate([np.asarray(getattr(s.history, name)[0, :n]) for s in segs], axis=1)
           for name in ("x", "cmd", "cl")]
    goal_t = np.concatenate([np.full(len(s.times), g) for s, g in zip(segs, goals, strict=True)])
    band = learned[goals[0]][0][-1].goal_band
    report = flights.FlightReport({}, times, *cat, goal_t, band, tuple(offsets[1:]))
    jax.block_until_ready(state)
    return segs, report
