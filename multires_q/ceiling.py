"""The optimal-policy ceiling: the Monte Carlo test applied to Q* of every level.

Q-learning converges to Q* (`planning.optimal_q`), so the same test on Q* (random starts,
`random_action_prob` random actions, step caps), per level and for the composite agent, is
where the learned success curves go with more episodes: a ceiling set by the random actions
and the boundaries, not by learning. It is a limit, not a strict bound (a partly learned
table can happen to be safer than Q*).
"""

from __future__ import annotations

import logging

import jax.numpy as jnp
import numpy as np

from multires_q import composite, evaluate, planning, rng, stats

log = logging.getLogger("multires_q")

# Levels above this size get no ceiling (value iteration runs in NumPy on the host).
CEILING_MAX_STATES = 250_000


def optimal_policy_success(levels, tables, params, maps, *, gamma: float, q_dtype: str,
                           runs: int, random_action_prob: float, seed: int) -> dict | None:
    """Monte Carlo success of Q* per level and for the composite agent, `runs` runs each.

    Returns:
      {"runs", "levels": [success per level], "composite": {mean, lower, upper}}, or None
      when a level has more than CEILING_MAX_STATES states.
    """
    if any(lv.n_states > CEILING_MAX_STATES for lv in levels):
        log.info("optimal-policy ceiling skipped: a level has more than %d states",
                 CEILING_MAX_STATES)
        return None
    qs = [jnp.asarray(planning.optimal_q(t, p, gamma), q_dtype)
          for t, p in zip(tables, params, strict=True)]
    keys = rng.ceiling_keys(seed, len(levels))
    per_level = [
        float(np.asarray(evaluate.success_rate(
            keys[j][None], t, q[None, None], p, runs=runs,
            random_action_prob=random_action_prob))[0, 0])
        for j, (t, q, p) in enumerate(zip(tables, qs, params, strict=True))
    ]
    comp = float(np.asarray(composite.composite_success(
        keys[-1][None], tables, [q[None] for q in qs], maps.up, maps.down, params,
        runs=runs, random_action_prob=random_action_prob))[0])
    lower, upper = stats.binomial_interval(comp, runs)
    log.info("optimal policies: level success %s, composite %.4f (%d runs)",
             ", ".join(f"{x:.4f}" for x in per_level), comp, runs)
    return {"runs": runs, "levels": per_level,
            "composite": {"mean": comp, "lower": lower, "upper": upper}}
