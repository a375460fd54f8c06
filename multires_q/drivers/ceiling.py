"""The optimal-policy ceiling: the Monte Carlo test applied to Q* of every level.

Q-learning converges to Q* (`planning.optimal_q`), so the same test on Q* (random starts,
`random_action_prob` random actions, step caps), per level and for the composite agent, is
where the learned success curves go with more episodes: a ceiling set by the random actions
and the boundaries, not by learning. It is a limit, not a strict bound (a partly learned
table can happen to be safer than Q*). The bound is `max_success_bounds`: the most any policy
can score under the test, by value iteration over the steps left (`bounds.max_success`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import jax.numpy as jnp
import numpy as np

from multires_q.core import rng, stats
from multires_q.learning import bounds, composite, evaluate, planning
from multires_q.learning.level_env import pad_tables

if TYPE_CHECKING:
    import jax

    from multires_q.discretization.crosslevel import LevelMaps
    from multires_q.discretization.hierarchy import Level
    from multires_q.learning.level_env import EnvParams, LevelTables

log = logging.getLogger("multires_q")

# Levels above this size get no ceiling (value iteration runs in NumPy on the host).
CEILING_MAX_STATES = 250_000
# The exact bound (`max_success_bounds`) is skipped past this many (state, action, step)
# updates of its value iteration, summed over the levels and the composite test: it runs in
# NumPy on the host, about 1e8 of them a second.
MAX_SUCCESS_MAX_WORK = 3_000_000_000
PROGRESS_DELAY_S = 3.0  # the bar appears once the ceiling has run this long


def skipped(reason: str, states: int | None, limit: int | None) -> dict:
    """`optimal_policy` of a run without a ceiling: {"skipped": {reason, states, limit}}."""
    return {"skipped": {"reason": reason, "states": states, "limit": limit}}


def optimal_policy_success(levels: Sequence[Level], tables: Sequence[LevelTables],
                           params: Sequence[EnvParams], maps: LevelMaps, *, gamma: float,
                           q_dtype: str, runs: int, random_action_prob: float, seed: int,
                           progress: bool = False) -> dict | None:
    """Monte Carlo success of Q* per level and for the composite agent, `runs` runs each.

    With `progress`, a bar over its steps (value iteration and Monte Carlo test per level, then
    the composite agent) appears once it has run for `PROGRESS_DELAY_S` seconds.

    Returns:
      {"runs", "levels": [success per level], "composite": {mean, lower, upper}}, or
      {"skipped": {reason, states, limit}} when a level has more than CEILING_MAX_STATES states.
    """
    largest = max(lv.n_states for lv in levels)
    if largest > CEILING_MAX_STATES:
        log.warning("optimal-policy ceiling skipped: a level has %s states > %s (value "
                    "iteration runs on the host)", f"{largest:,}", f"{CEILING_MAX_STATES:,}")
        return skipped("a level has more states than value iteration on the host handles",
                       largest, CEILING_MAX_STATES)
    from tqdm import tqdm

    with tqdm(total=2 * len(levels) + 1, desc="ceiling", unit="step", disable=not progress,
              delay=PROGRESS_DELAY_S, leave=False, dynamic_ncols=True) as bar:
        qs = []
        for t, p in zip(tables, params, strict=True):
            qs.append(jnp.asarray(planning.optimal_q(t, p, gamma), q_dtype))
            bar.update()
        return tables_success(tables, qs, params, maps, runs=runs,
                              random_action_prob=random_action_prob, seed=seed, name="optimal",
                              on_step=bar.update)


def tables_success(tables: Sequence[LevelTables], qs: Sequence[jax.Array],
                   params: Sequence[EnvParams], maps: LevelMaps, *, runs: int,
                   random_action_prob: float, seed: int, name: str,
                   on_step: Callable[[], object] | None = None) -> dict:
    """The ceiling's Monte Carlo test (its keys) of one table per level, and of the composite.

    `on_step()` is called after each level's test and after the composite's (a progress bar).

    Args:
      tables: M levels; qs: M tables [S_j, A]; params: M `EnvParams`; maps: the hierarchy's.

    Returns:
      {"runs", "levels": [success per level], "composite": {mean, lower, upper}}.
    """
    on_step = on_step or (lambda: None)
    keys = rng.ceiling_keys(seed, len(tables))
    size = max(t.goal.shape[0] for t in tables)  # padded to one shape: one compiled test
    rates = []  # every test dispatched before any is read: they run side by side
    for j, (t, q, p) in enumerate(zip(tables, qs, params, strict=True)):
        q = jnp.pad(jnp.asarray(q), ((0, size - q.shape[0]), (0, 0)))  # rows never reached
        rates.append(evaluate.success_rate(
            keys[j][None], pad_tables(t, size), q[None, None], p, runs=runs,
            random_action_prob=random_action_prob))
    comp = composite.composite_success(
        keys[-1][None], tables, [q[None] for q in qs], maps.up, maps.down, params,
        runs=runs, random_action_prob=random_action_prob)
    per_level = []
    for rate in rates:
        per_level.append(float(np.asarray(rate)[0, 0]))
        on_step()
    comp = float(np.asarray(comp)[0])
    on_step()
    lower, upper = stats.binomial_interval(comp, runs)
    log.info("%s policies: level success %s, composite %.4f (%d runs)", name,
             ", ".join(f"{x:.4f}" for x in per_level), comp, runs)
    return {"runs": runs, "levels": per_level,
            "composite": {"mean": comp, "lower": lower, "upper": upper}}


def learner_ceilings(tables: Sequence[LevelTables], params: Sequence[EnvParams],
                     maps: LevelMaps, *, gamma: float, q_dtype: str, runs: int,
                     random_action_prob: float, seed: int) -> dict:
    """Every learner's limit under the test, per level and for the composite agent.

    - `q_learning`: Q*; `sarsa`/`expected_sarsa`: the best epsilon-soft table at the test's
      epsilon (`bounds.soft_optimal_q`). For each: the Monte Carlo test with the ceiling's
      keys (`runs` runs, binomial interval) and the exact probability (`bounds.policy_success`).
    - `max_success`: the most any policy can reach under the test (`bounds.max_success`).

    Returns:
      {"runs", "epsilon", "q_star": {...}, "epsilon_soft": {...}, "max_success": {...}}.
    """
    eps = float(random_action_prob)
    caps = [int(p.max_steps) for p in params]
    out = {"runs": runs, "epsilon": eps}
    h_all = evaluate.stack_hierarchy(tables, maps.up[:-1], maps.down[1:])
    composite_model = bounds.failure_model(h_all)
    level_models = [bounds.failure_model(evaluate.stack_hierarchy([t], [], [])) for t in tables]
    starts = [np.asarray(t.start) for t in tables]
    for name, make in (("q_star", lambda t, p: planning.optimal_q(t, p, gamma)),
                       ("epsilon_soft", lambda t, p: bounds.soft_optimal_q(t, p, gamma, eps))):
        qs = [jnp.asarray(make(t, p), q_dtype) for t, p in zip(tables, params, strict=True)]
        mc = tables_success(tables, qs, params, maps, runs=runs, random_action_prob=eps,
                            seed=seed, name=name)
        size = composite_model.size
        stacked = np.stack([np.pad(np.asarray(q), ((0, size - q.shape[0]), (0, 0))) for q in qs])
        mc["exact_levels"] = [bounds.policy_success(m, np.asarray(q), s, eps, c)
                              for m, q, s, c in zip(level_models, qs, starts, caps, strict=True)]
        mc["exact_composite"] = bounds.policy_success(composite_model, stacked, starts[0], eps,
                                                      sum(caps))
        out[name] = mc
    out["max_success"] = max_success_bounds(tables, params, maps, eps, max_work=None)
    log.info("best success of any policy under the test: levels %s, composite %.4f",
             ", ".join(f"{x:.4f}" for x in out["max_success"]["levels"]),
             out["max_success"]["composite"])
    return out


def max_success_bounds(tables: Sequence[LevelTables], params: Sequence[EnvParams],
                       maps: LevelMaps, epsilon: float, *,
                       max_work: int | None = MAX_SUCCESS_MAX_WORK) -> dict:
    """The most any policy can score under the test (`bounds.max_success`), exactly.

    An upper bound on every learned table's success, the Q* policy's included (whose Monte
    Carlo score is `optimal_policy_success`, a limit of Q-learning, not a bound).

    Returns:
      {"levels": [bound per level], "composite": the composite test's bound}, or
      {"skipped": {reason, work, limit}} past `max_work` updates of the value iteration.
    """
    caps = [int(p.max_steps) for p in params]
    size, actions = max(t.goal.shape[0] for t in tables), tables[0].neighbors.shape[1]
    work = actions * (sum(t.goal.shape[0] * c for t, c in zip(tables, caps, strict=True))
                      + len(tables) * size * sum(caps))
    if max_work is not None and work > max_work:
        log.warning("exact success bound skipped: %s value-iteration updates > %s", f"{work:,}",
                    f"{max_work:,}")
        return {"skipped": {"reason": "its value iteration (on the host) would take too long",
                            "work": work, "limit": max_work}}
    starts = [np.asarray(t.start) for t in tables]
    levels = [bounds.max_success(bounds.failure_model(evaluate.stack_hierarchy([t], [], [])), s,
                                 epsilon, c) for t, s, c in zip(tables, starts, caps, strict=True)]
    whole = bounds.failure_model(evaluate.stack_hierarchy(tables, maps.up[:-1], maps.down[1:]))
    return {"levels": levels, "composite": bounds.max_success(whole, starts[0], epsilon,
                                                              sum(caps))}
