"""Learner: env steps/s, num_envs 1..16384, against a NumPy loop; episodes to 98 %.

Throughput: num_envs in `ENVS` x `num_seeds` seeds on a level-3-sized grid (8,421 states)
and on the 100,651-state grid, with a cheap linear c_l landscape in place of the panel
table, and the plain NumPy loop (`multires_q.testing.reference`) as the same-run anchor; at
>= 4,096 environments the ms of one batched step and of each of its pieces
(`learner_timing.step_pieces_ms`). Sample efficiency: `bench.helpers.sample_efficiency`.
"""

from __future__ import annotations

import os
import time

from bench.helpers import common, sample_efficiency
from bench.helpers.learner_timing import step_pieces_ms, timed_training

ENVS = (1, 64, 4096, 16384)
# Episodes per throughput row. The level's last wave drains (long episodes finish with few
# environments active), so the short-episode grid gets more waves per row.
EPISODES = {"level 3 size (401 x 21)": {1: 1000, 64: 2000, 4096: 32000, 16384: 131200},
            "single resolution (401 x 251)": {1: 1000, 64: 2000, 4096: 8000, 16384: 32000}}
# name -> (shape, lower, upper, goal band) of the synthetic level.
LEVELS = {"level 3 size (401 x 21)": ((401, 21), (10.0, 1.3), (18.0, 1.7), 0.002),
          "single resolution (401 x 251)": ((401, 251), (10.0, 0.0), (18.0, 5.0), 0.002)}
THROUGHPUT_GOAL = 20e6  # env steps/s at >= 4,096 environments
PASSES = 2  # each throughput row: the faster of two passes over the level
REFERENCE_EPISODES = 200  # of the NumPy loop, per grid


def synthetic_level(shape, lower, upper, band):
    """A box level with the panel method's c_l landscape replaced by a cheap linear fit."""
    import numpy as np

    from multires_q.discretization.grid import GridLevel
    from multires_q.learning import level_env

    h = tuple((u - lo) / (n - 1) for lo, u, n in zip(lower, upper, shape, strict=True))
    grid = GridLevel(lower, upper, h)
    pts = grid.vertices()
    cl = 0.115 * pts[:, 1] + 0.002 * (pts[:, 0] - 14.0)  # close to the panel table near g=0.2
    goal = np.abs(cl - 0.2) <= band
    region = np.ones(grid.n_vertices, bool)
    nb = grid.neighbors(region, (10.0, 0.0), (18.0, 5.0))
    return grid, level_env.make_tables(cl, goal, region, nb)


def numpy_row(name, grid, tables, params, agent) -> dict:
    """The NumPy loop's rate on this grid: the anchor of every JAX row."""
    from multires_q.testing.reference import train_reference

    t0 = time.perf_counter()
    ref = train_reference(tables, params, agent, episodes=REFERENCE_EPISODES,
                          record_every=REFERENCE_EPISODES, seed=0)
    dt = time.perf_counter() - t0
    return {"grid": name, "states": grid.n_vertices, "impl": "numpy loop", "num_envs": 1,
            "seeds": 1, "episodes": REFERENCE_EPISODES, "env_steps": int(ref.env_steps),
            "seconds": dt, "env_steps_per_s": ref.env_steps / dt}


def jax_row(name, grid, cfg, num_seeds, outs, ends, numpy_rate) -> dict:
    """One JAX throughput row from its timed calls (`timed_training`)."""
    import numpy as np

    n_envs = cfg.num_envs
    call_steps = [int(np.asarray(o.stats.steps, np.int64).sum()) for o in outs]
    # Batched steps of a call: the seed that took the most (each moves from chunk to chunk
    # on its own, and every loop iteration steps each running seed once).
    call_iters = [int(np.asarray(o.stats.iterations).sum(axis=1).max()) for o in outs]
    steps, iters = sum(call_steps), sum(call_iters)
    # Steady state: the timed calls that end before the level's last wave drains (every
    # environment keeps restarting until `episodes - num_envs` episodes completed);
    # streaming only: the drain regime idles environments in every chunk.
    call_s = np.diff([0.0, *ends])
    per_call = cfg.episodes // len(ends)
    busy = [i for i in range(len(ends))
            if cfg.streaming and (i + 1) * per_call <= cfg.episodes - n_envs]
    steady = (sum(call_steps[i] for i in busy) / sum(call_s[i] for i in busy)
              if busy else None)
    return {"grid": name, "states": grid.n_vertices, "impl": "jax",
            "num_envs": n_envs, "regime": "streaming" if cfg.streaming else "drain",
            "seeds": num_seeds, "episodes": cfg.episodes, "env_steps": steps,
            "batched_steps": iters, "seconds": ends[-1],
            # env steps / (batched steps x seeds x num_envs): busy environments
            "active_fraction": steps / (iters * num_seeds * n_envs),
            "env_steps_per_s": steps / ends[-1], "vs_numpy_loop": steps / ends[-1] / numpy_rate,
            "steady_calls": len(busy), "timed_calls": len(ends),
            "steady_env_steps_per_s": steady, "passes": PASSES,
            "load_average": os.getloadavg()[0]}


def throughput(agent, num_seeds: int) -> tuple[list[dict], dict]:
    """(rows, profile): every grid of `LEVELS` by the NumPy loop and at every num_envs."""
    from multires_q.core import rng
    from multires_q.learning import level_env, qlearning

    rows, profile = [], {}
    for name, spec in LEVELS.items():
        grid, tables = synthetic_level(*spec)
        params = level_env.EnvParams(goal=0.2, boundary_penalty=0.0,
                                     max_steps=level_env.step_cap(grid.shape, 3.0))
        anchor = numpy_row(name, grid, tables, params, agent)
        rows.append(anchor)
        for n_envs in ENVS:
            cfg = qlearning.LearnerConfig(num_envs=n_envs, episodes=EPISODES[name][n_envs],
                                          record_every=200, q_dtype="float32")
            keys = rng.seed_keys(range(num_seeds))
            _, outs, _, ends = timed_training(tables, params, agent, cfg, keys, passes=PASSES)
            row = jax_row(name, grid, cfg, num_seeds, outs, ends, anchor["env_steps_per_s"])
            rows.append(row)
            if n_envs >= 4096:
                profile[f"{name}, num_envs {n_envs}"] = {
                    "full_batched_step_ms": 1e3 * ends[-1] / row["batched_steps"],
                    "pieces_ms": step_pieces_ms(tables, n_envs, num_seeds)}
    return rows, profile


def report(rows: list[dict], profile: dict) -> tuple[float, float]:
    """Print every row, the goal and the profile; (best, best steady) rate at >= 4,096."""
    for r in rows:
        extra = f"  {r['vs_numpy_loop']:5.1f}x numpy" if "vs_numpy_loop" in r else ""
        if r.get("steady_env_steps_per_s"):
            extra += (f"  steady {r['steady_env_steps_per_s']:>12,.0f}/s "
                      f"({r['steady_calls']}/{r['timed_calls']} calls before the drain)")
        if "load_average" in r:
            extra += f"  load {r['load_average']:.1f}"
        print(f"{r['grid']:32s} {r['impl']:10s} num_envs={r['num_envs']:5d} seeds={r['seeds']} "
              f"{r['env_steps']:>11,d} steps {r['seconds']:7.2f} s "
              f"{r['env_steps_per_s']:>12,.0f} env steps/s{extra}")
    big = [r for r in rows if r["impl"] == "jax" and r["num_envs"] >= 4096]
    best = max(r["env_steps_per_s"] for r in big)
    best_steady = max((r["steady_env_steps_per_s"] or 0.0) for r in big)
    print(f"goal >= {THROUGHPUT_GOAL / 1e6:.0f} M env steps/s at >= 4,096 envs: best "
          f"{best / 1e6:.2f} M over whole levels, {best_steady / 1e6:.2f} M in steady state "
          f"({'met' if best >= THROUGHPUT_GOAL else 'NOT met'})")
    for where, prof in profile.items():
        print(f"profile {where}: one batched step {prof['full_batched_step_ms']:.2f} ms; " +
              "; ".join(f"{k} {v:.2f} ms" for k, v in prof["pieces_ms"].items()))
    return best, best_steady


def bench_learning(num_seeds: int = 5) -> dict:
    """Throughput rows with their profile, the goal, and the sample efficiency (module doc)."""
    from multires_q.settings import adapter
    from multires_q.settings.schema import Config

    config = Config()
    agent = adapter.learner_settings(config).agent  # the paper's Eq. 1 parameters
    rows, profile = throughput(agent, num_seeds)
    best, best_steady = report(rows, profile)
    efficiency = sample_efficiency.sample_efficiency(config, agent, num_seeds)
    sample_efficiency.figure(efficiency, common.OUT / "sample_efficiency.png")
    return {"rows": rows, "profile": profile, "goal_env_steps_per_s": THROUGHPUT_GOAL,
            "best_env_steps_per_s_at_4096_plus": best,
            "best_steady_env_steps_per_s_at_4096_plus": best_steady,
            "sample_efficiency": efficiency}


def main(args) -> dict:
    """`benchmark.py learning [--seeds N]`: writes benchmarks/learning.json."""
    started = time.perf_counter()
    result = bench_learning(num_seeds=args.seeds or 5)
    common.write_result("learning", result, started)
    return result
