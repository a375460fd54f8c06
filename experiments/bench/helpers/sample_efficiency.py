"""Episodes, env steps and learning wall time to 98 % on the default level 3, from zero.

Part of `benchmark.py learning`: the level's real c_l table (panel cache `panel.cache_dir`,
built if absent), the paper's epsilon schedule over 5,000 episodes for every num_envs (then
eps_end), the run's evaluation protocol on (at most ~25) snapshots; the figure
`benchmarks/sample_efficiency.png`.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from bench.helpers import common
from bench.helpers.learner_timing import timed_training

# Budgets per num_envs (level-3-sized grid): a few waves of the largest batches.
EPISODES = {1: 5000, 64: 5000, 4096: 24000, 16384: 48000}


def wall_to_snapshot(outs, per: int, ends, snapshot: int, streaming: bool) -> float:
    """Learning seconds until `snapshot` chunks were done, by batched steps inside its call."""
    import numpy as np

    call, within = divmod(snapshot, per)
    before = ends[call - 1] if call else 0.0
    if call >= len(ends):
        return ends[-1]
    # Loop iterations until every seed ended chunk `within` of the call: drain seeds go chunk
    # by chunk in lockstep, streaming seeds each on their own.
    iters = np.asarray(outs[call].stats.iterations)
    loops = np.cumsum(iters, axis=1).max(axis=0) if streaming else np.cumsum(iters.max(axis=0))
    return before + (ends[call] - before) * (loops[within - 1] if within else 0) / loops[-1]


def sample_efficiency(config, agent, num_seeds: int) -> list[dict]:
    """One row per num_envs of `EPISODES`: episodes, env steps and wall to 98 %, the curve."""
    import jax.numpy as jnp
    import numpy as np

    from multires_q.core import rng
    from multires_q.learning import evaluate, level_env, qlearning
    from multires_q.reporting import run_summary
    from multires_q.settings import adapter
    from multires_q.settings.plant_table import goal_table

    cfg = config
    if not Path(cfg.panel.cache_dir).is_absolute():
        cfg = dataclasses.replace(cfg, panel=dataclasses.replace(
            cfg.panel, cache_dir=str(common.ROOT / cfg.panel.cache_dir)))
    level = adapter.build_levels(cfg, goal_table(cfg))[-1]
    tables = level_env.level_tables(level)
    params = adapter.env_params(level.grid, cfg)
    ev = cfg.evaluation
    efficiency = []
    for n_envs, budget in EPISODES.items():
        lcfg = qlearning.LearnerConfig(num_envs=n_envs, episodes=budget, record_every=200,
                                       q_dtype="float32",
                                       schedule_episodes=cfg.agent.episodes_per_level)
        keys = rng.seed_keys(range(num_seeds))
        _, outs, per, ends = timed_training(tables, params, agent, lcfg, keys, keep_q=True)
        q = jnp.concatenate([o.q for o in outs], axis=1)  # [seeds, chunks, S, A]
        # Every snapshot up to 5,000 episodes, then every 2,000: the same points for all.
        chunk_ends = np.arange(1, lcfg.num_chunks + 1) * lcfg.record_every
        picked = np.flatnonzero((chunk_ends <= 5000) | (chunk_ends % 2000 == 0))
        success = np.asarray(evaluate.success_rate(
            rng.seed_keys(range(1000, 1000 + num_seeds)), tables, q[:, picked], params,
            runs=ev.runs, random_action_prob=ev.random_action_prob))
        curve = run_summary.success_curve((picked + 1) * lcfg.record_every, success)
        to98 = run_summary.episodes_to_target(curve)
        # Transitions matter too: a streaming snapshot also holds the in-flight episodes'.
        cum_steps = np.cumsum(np.concatenate([np.asarray(o.stats.steps, np.int64) for o in outs],
                                             axis=1), axis=1).mean(axis=0)
        steps98 = None if to98 is None else float(cum_steps[to98 // lcfg.record_every - 1])
        wall98 = None if to98 is None else wall_to_snapshot(
            outs, per, ends, to98 // lcfg.record_every, lcfg.streaming)
        efficiency.append({"num_envs": n_envs, "seeds": num_seeds, "budget": lcfg.episodes,
                           "states": int(level.grid.n_vertices),
                           "episodes_to_98": to98, "env_steps_to_98": steps98,
                           "wall_s_to_98": wall98, "env_steps_budget": float(cum_steps[-1]),
                           "learn_s_budget": ends[-1], "curve": curve})
        print(f"sample efficiency (level 3, {level.grid.n_vertices} states) num_envs={n_envs:5d}: "
              f"episodes to 98 % {to98 if to98 is not None else 'not within ' + str(lcfg.episodes)}"
              f" ({'-' if steps98 is None else f'{steps98:,.0f}'} env steps per learner)"
              f", wall {'-' if wall98 is None else f'{wall98:.2f} s'} (budget {lcfg.episodes} "
              f"episodes in {ends[-1]:.2f} s), final success {curve[-1][1]:.3f}", flush=True)
    return efficiency


def figure(efficiency: list[dict], path: Path) -> None:
    """Episodes and learning wall time to 98 % against num_envs (open marker: not reached)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 3.6))
    FigureCanvasAgg(fig)  # no pyplot: the importer's backend stays as it was
    axes = fig.subplots(1, 3)
    n = [e["num_envs"] for e in efficiency]
    for ax, key, budget_key, label in (
            (axes[0], "episodes_to_98", "budget", "completed episodes to 98 %"),
            (axes[1], "env_steps_to_98", "env_steps_budget", "env steps per learner to 98 %"),
            (axes[2], "wall_s_to_98", "learn_s_budget", "learning wall time to 98 % (s)")):
        for x, e in zip(n, efficiency, strict=True):
            reached = e[key] is not None
            y = e[key] if reached else e[budget_key]
            ax.plot(x, y, "o", color="C0", mfc="C0" if reached else "none")
        ys = [e[key] for e in efficiency]
        ax.plot([x for x, y in zip(n, ys, strict=True) if y is not None],
                [y for y in ys if y is not None], "-", color="C0")
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xlabel("num_envs (parallel episodes per table)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    fig.suptitle("Default level 3 from a zero table, 5 seeds: cost to 98 % mean success "
                 "(open marker: not reached within the budget)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
