"""The composite multiresolution agent: every level's policy, handed off between levels.

The paper's star (Fig. 6, after 15,000 episodes) measures the agent that uses all M learned
tables together. The paper does not spell out how it moves between levels; the rules here:
- it starts at a uniformly random non-goal vertex of level 1 (index 0, the coarsest grid,
  whole domain), like a single-level run on that level;
- on level j it acts with level j's Q, with the same 5 % random actions as a single level
  (`multires_q.learning.evaluate`);
- on reaching a level-j pseudo-goal it switches to level j+1 at `up[j][vertex]` (the same
  point on the finer grid: pseudo-goals of level j lie inside level j+1's region by
  construction) and checks for a goal again there, chaining up while the new vertex is a
  pseudo-goal too; reaching a pseudo-goal of the finest level is success;
- a step whose target leaves the region of a finer level (-1) is not taken; instead the
  agent hands off to level j-1 at `down[j][vertex]`, the level-(j-1) region vertex nearest
  its current vertex: the airfoil snaps to that coarser vertex, which moves it by up to half
  a coarse spacing per axis. If that vertex is a level-(j-1) pseudo-goal the agent is
  promoted again at once (same rule);
- a step that leaves the whole domain (-2) is failure; so is a -1 on level 1, which has no
  coarser level;
- the step cap is the sum of the per-level caps.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from multires_q.core.errors import ConfigError
from multires_q.learning import evaluate
from multires_q.learning.level_env import EnvParams, LevelTables


def _stack_q(qs: Sequence[jax.Array], size: int) -> jax.Array:
    """Pad each [..., S_j, A] table to S_max rows and stack at axis -3: [..., M, S_max, A]."""
    padded = [
        jnp.pad(jnp.asarray(q), [(0, 0)] * (q.ndim - 2) + [(0, size - q.shape[-2]), (0, 0)])
        for q in qs
    ]
    return jnp.stack(padded, axis=-3)


def _check_maps(levels, up, down) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """M-1 up maps and M-1 down maps (M each, as `crosslevel.LevelMaps` holds them, are
    accepted)."""
    num_levels = len(levels)
    up = [np.asarray(u) for u in up][: num_levels - 1]
    down = [np.asarray(d) for d in down][-(num_levels - 1):] if num_levels > 1 else []
    if len(up) != num_levels - 1 or len(down) != num_levels - 1:
        raise ConfigError(
            f"up and down must hold M-1 = {num_levels - 1} (or M) maps, got {len(up)} and "
            f"{len(down)}"
        )
    for j in range(num_levels - 1):
        if np.shape(up[j]) != (levels[j].goal.shape[0],):
            raise ConfigError(f"up[{j}] must have shape ({levels[j].goal.shape[0]},)")
        at_goals = up[j][np.asarray(levels[j].goal)]
        if at_goals.size and (at_goals.min() < 0 or at_goals.max() >= levels[j + 1].goal.shape[0]):
            raise ConfigError(f"up[{j}] must map every level-{j} pseudo-goal into level {j + 1}")
        if down[j].size and (down[j].min() < 0 or down[j].max() >= levels[j].goal.shape[0]):
            raise ConfigError(f"down[{j}] (level {j + 1}) must map into level {j}")
        if np.shape(down[j]) != (levels[j + 1].goal.shape[0],):
            raise ConfigError(
                f"down[{j}] (level {j + 1}) must have shape ({levels[j + 1].goal.shape[0]},)"
            )
    return up, down


def composite_success(
    keys: jax.Array,
    levels: Sequence[LevelTables],
    qs: Sequence[jax.Array],
    up: Sequence[np.ndarray],
    down: Sequence[np.ndarray],
    params: EnvParams | Sequence[EnvParams],
    runs: int = 500,
    random_action_prob: float = 0.05,
    return_steps: bool = False,
    pool: int = evaluate.DEFAULT_POOL,
) -> jax.Array | tuple[jax.Array, jax.Array]:
    """Monte Carlo success rate of the composite multiresolution agent (rules: module doc).

    Args:
      keys: typed PRNG keys matching the leading axes of the q tables (e.g. [seeds]), or
        fewer axes (then each is split over the remaining ones; a single key for one set).
      levels: M `LevelTables`, coarsest (level 0, whole domain) first.
      qs: M tables [..., S_j, A] with the same leading axes (e.g. [seeds]).
      up: M-1 arrays int32[S_j]: level-j vertex -> index of the same point on level j+1
        (only read at level-j pseudo-goals; other entries may be -1). M arrays (as in
        `crosslevel.LevelMaps`, last one unused) are accepted too.
      down: M-1 arrays int32[S_j] for j = 1..M-1: level-j vertex -> nearest level j-1 vertex.
        M arrays (first one unused) are accepted too.
      params: per-level `EnvParams` (the cap is the sum of their `max_steps`), or one
        `EnvParams` whose `max_steps` is the total cap.
      runs, random_action_prob, return_steps, pool: as in `evaluate.success_rate`.

    Returns:
      float32[...] success fraction per set of tables (and mean steps if asked).
    """
    evaluate.check_runs(runs, random_action_prob, pool)
    num_levels = len(levels)
    if num_levels < 1 or len(qs) != num_levels:
        raise ConfigError(f"need one q per level: {len(qs)} q tables for {num_levels} levels")
    lead = jnp.shape(qs[0])[:-2]
    for j, (lv, q) in enumerate(zip(levels, qs, strict=True)):
        expected = (*lead, *lv.neighbors.shape)
        if tuple(jnp.shape(q)) != expected:
            raise ConfigError(f"qs[{j}] has shape {jnp.shape(q)}, expected {expected}")
    up, down = _check_maps(levels, up, down)
    if isinstance(params, EnvParams):
        cap = int(params.max_steps)
    else:
        if len(params) != num_levels:
            raise ConfigError(f"params: {len(params)} EnvParams for {num_levels} levels")
        cap = int(sum(int(p.max_steps) for p in params))
    h = evaluate.stack_hierarchy(levels, up, down)
    size = h.goal.shape[1]
    q = _stack_q(qs, size)
    rate, steps = evaluate.rates(
        evaluate.per_snapshot_keys(keys, lead), q.reshape(-1, *q.shape[-3:]), h, levels[0],
        jnp.int32(cap), jnp.float32(random_action_prob), int(runs), int(pool),
    )
    rate, steps = rate.reshape(lead), steps.reshape(lead)
    return (rate, steps) if return_steps else rate
