"""Monte Carlo evaluation of learned Q tables, the composite multiresolution agent, V and pi.

Evaluation runs (paper Sec. VI-B): start at a uniformly random non-goal start vertex, act
greedily on Q (argmax ties broken at random) but take a uniformly random action with
probability `random_action_prob` (5 %), and succeed on reaching a pseudo-goal before
leaving the region (or the domain) and before the step cap `EnvParams.max_steps`.

One step of one run (`_run_step`) is vmapped over a pool of slots that work through the
queue of all runs of all snapshots, so `success_rate` of q [seeds, R, S, A] is one jitted
call whose cost follows the total number of steps, not (longest run) x (number of runs).
Each run draws from its own key (`fold_in(run_key, t)` per step), so results depend on
neither the pool size nor the other snapshots or seeds in the batch. A single level is run
as a one-level hierarchy, so both evaluations share one step function.

Composite agent (the paper's star at 15,000 episodes), rules chosen here:
- starts at a uniformly random non-goal vertex of level 0 (coarsest grid, whole domain);
- acts with the level-j policy (same 5 % random actions);
- on reaching a level-j pseudo-goal it switches to level j+1 at `up[j][vertex]` (the same
  point on the finer grid) and checks for a goal again there, chaining up while it is also
  a pseudo-goal; reaching a pseudo-goal of the finest level M-1 is success;
- a step that leaves the region of a finer level (-1) does not move the airfoil but returns
  the agent to level j-1 at `down[j][vertex]` (nearest coarser vertex); if that coarse
  vertex is a level-(j-1) pseudo-goal the agent is promoted again at once (same rule);
- a step that leaves the whole domain (-2) is failure; so is a -1 on level 0 (which has no
  coarser level);
- step cap = the sum of the per-level caps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from multires_q import rng
from multires_q.env import LEAVES_DOMAIN, LEAVES_REGION, EnvParams, LevelTables, start_indices
from multires_q.errors import ConfigError
from multires_q.qlearning import select_action

DEFAULT_POOL = 2048  # evaluation runs stepped side by side (speed only)


class _Hierarchy(NamedTuple):
    """All levels padded to S_max vertices and stacked, so one loop runs any level."""

    neighbors: jax.Array  # int32[M, S_max, A] (padding: LEAVES_DOMAIN)
    goal: jax.Array  # bool[M, S_max]
    up: jax.Array  # int32[M, S_max] level-j vertex -> same point on level j+1 (row M-1 unused)
    down: jax.Array  # int32[M, S_max] level-j vertex -> nearest level j-1 vertex (row 0 unused)


# ----------------------------------------------------------------------------- run engine


class _Pool(NamedTuple):
    """A fixed set of slots working through a queue of runs (carry of the evaluation loop)."""

    run: jax.Array  # int32[P] run id in the slot; == total when the slot is empty
    level: jax.Array  # int32[P]
    vertex: jax.Array  # int32[P]
    t: jax.Array  # int32[P] steps taken by the slot's run
    next_run: jax.Array  # int32[] next run id to hand out
    success: jax.Array  # bool[total] result per run
    steps: jax.Array  # int32[total] length per run
    # The slot's next-step words, `rng.run_step_words(step_key, t)`, computed at the end of the
    # previous iteration: through the carry they are materialised once, instead of XLA
    # duplicating the unrolled hash into each fusion that uses them.
    bits: jax.Array  # uint32[P, 4]


def _run_step(bits, t, level, vertex, q, b, h: _Hierarchy, n_start, cap, eps):
    """One step of one run (rules in the module docstring; M = 1 is a plain level).

    Args:
      bits: this step's words `rng.run_step_words(step_key, t)` (draws from `fold_in(step_key, t)`
        of the run's key), so a run's outcome does not depend on how runs are scheduled.
      t, level, vertex: the run's state; q: [B, M, S_max, A]; b: the run's table index.

    Returns:
      (level, vertex, t, done, success) after the step.
    """
    num_levels, _, num_actions = h.neighbors.shape
    d = rng.draws_from_bits(bits, num_actions, n_start)
    a = select_action(q[b, level, vertex], d.explore_u, d.random_action, d.tie_bits, eps)
    target = h.neighbors[level, vertex, a]
    descend = (target == LEAVES_REGION) & (level > 0)
    fail = (target == LEAVES_DOMAIN) | ((target == LEAVES_REGION) & (level == 0))
    vertex = jnp.where(target >= 0, target, jnp.where(descend, h.down[level, vertex], vertex))
    level = jnp.where(descend, level - 1, level)
    for _ in range(num_levels - 1):  # promote through pseudo-goals, at most M-1 times
        promote = ~fail & (level < num_levels - 1) & h.goal[level, vertex]
        vertex = jnp.where(promote, h.up[level, vertex], vertex)
        level = jnp.where(promote, level + 1, level)
    success = ~fail & (level == num_levels - 1) & h.goal[level, vertex]
    t = t + 1
    return level, vertex, t, fail | success | (t >= cap), success


@partial(jax.jit, static_argnames=("runs", "pool"))
def _pool_rates(keys, q, h: _Hierarchy, start0: jax.Array, cap, eps, runs: int, pool: int):
    """Success fraction and mean length of `runs` runs for each of the B tables q [B, M, S, A].

    Runs are independent (each has its own key), so instead of vmapping a while_loop over
    all B * runs runs (which would step every run until the longest finishes) a pool of
    `pool` slots steps the active runs and refills a slot from the queue when its run ends.
    Results do not depend on `pool`.
    """
    num_tables = keys.shape[0]
    total = num_tables * runs
    slots = min(pool, total)
    start_index, n_start = start_indices(start0)
    run_keys = jax.vmap(lambda k: jax.random.split(k, runs))(keys).reshape(total)
    split = jax.vmap(jax.random.split)(run_keys)  # [total, 2]: start key, step key
    start_keys, step_keys = split[:, 0], split[:, 1]
    start_bits = jax.vmap(lambda k: jax.random.bits(k, (), jnp.uint32))(start_keys)
    start_vertex = start_index[rng.rank_from_bits(start_bits, n_start)]
    step = jax.vmap(_run_step, in_axes=(0, 0, 0, 0, None, 0, None, None, None, None))

    def bits_at(run, t):
        """Words of step t of each slot's run (empty slots: any valid run; unused)."""
        return jax.vmap(rng.run_step_words)(step_keys[jnp.minimum(run, total - 1)], t)

    def body(p: _Pool) -> _Pool:
        active = p.run < total
        rid = jnp.minimum(p.run, total - 1)
        level, vertex, t, done, success = step(
            p.bits, p.t, p.level, p.vertex, q, rid // runs, h, n_start, cap, eps
        )
        done = done & active
        finished = jnp.where(done, p.run, total)  # out of range: dropped
        rank = jnp.cumsum(done, dtype=jnp.int32) - 1
        new_run = p.next_run + rank
        refill = done & (new_run < total)
        fresh = start_vertex[jnp.minimum(new_run, total - 1)]
        zero = jnp.zeros_like(t)
        run = jnp.where(done, jnp.where(refill, new_run, total), p.run).astype(jnp.int32)
        t_end, t = t, jnp.where(done, zero, t)
        return _Pool(
            run=run,
            level=jnp.where(done, zero, level),
            vertex=jnp.where(done, fresh, vertex),
            t=t,
            next_run=p.next_run + rank[-1] + 1,  # + sum(done)
            success=p.success.at[finished].set(success, mode="drop"),
            steps=p.steps.at[finished].set(t_end, mode="drop"),
            bits=bits_at(run, t),
        )

    zeros = jnp.zeros((slots,), jnp.int32)
    init = _Pool(
        run=jnp.arange(slots, dtype=jnp.int32),
        level=zeros,
        vertex=start_vertex[:slots],
        t=zeros,
        next_run=jnp.asarray(slots, jnp.int32),
        success=jnp.zeros((total,), bool),
        steps=jnp.zeros((total,), jnp.int32),
        bits=bits_at(jnp.arange(slots, dtype=jnp.int32), zeros),
    )
    final = jax.lax.while_loop(lambda p: jnp.any(p.run < total), body, init)
    success = final.success.reshape(num_tables, runs)
    steps = final.steps.reshape(num_tables, runs)
    return jnp.mean(success, axis=1, dtype=jnp.float32), jnp.mean(steps, axis=1, dtype=jnp.float32)


def _single_level_hierarchy(tables: LevelTables) -> _Hierarchy:
    """A plain level as a one-level hierarchy (a -1 step is then a failure, like -2)."""
    zeros = jnp.zeros((1, tables.goal.shape[0]), jnp.int32)
    return _Hierarchy(tables.neighbors[None], tables.goal[None], zeros, zeros)


def _check_runs(runs, random_action_prob, pool=DEFAULT_POOL):
    """Eager validation of the Monte Carlo settings."""
    if not isinstance(pool, (int, np.integer)) or pool < 1:
        raise ConfigError(f"pool must be a positive integer, got {pool!r}")
    if not isinstance(runs, (int, np.integer)) or runs < 1:
        raise ConfigError(f"runs must be a positive integer, got {runs!r}")
    if not 0.0 <= float(random_action_prob) <= 1.0:
        raise ConfigError(f"random_action_prob must be in [0, 1], got {random_action_prob!r}")


def _per_snapshot_keys(keys: jax.Array, lead: tuple[int, ...]) -> jax.Array:
    """One key per snapshot, flattened [prod(lead)]: keys [k...] each split over lead[len(k):]."""
    keys = jnp.asarray(keys)
    if tuple(keys.shape) != tuple(lead[: keys.ndim]):
        raise ConfigError(f"keys of shape {keys.shape} must match the leading axes {lead} of q")
    rest = math.prod(lead[keys.ndim:])
    per = jax.vmap(lambda k: jax.random.split(k, rest))(keys.reshape(-1))
    return per.reshape(-1)


def success_rate_batched(
    keys: jax.Array,
    tables: LevelTables,
    q: jax.Array,
    params: EnvParams,
    runs: int = 500,
    random_action_prob: float = 0.05,
    return_steps: bool = False,
    pool: int = DEFAULT_POOL,
):
    """`success_rate` with one key per leading batch element (e.g. per seed).

    keys [seeds] (typed) and q [seeds, ..., S, A]: seed i's snapshots are evaluated with
    runs drawn from `keys[i]` only, so its numbers do not depend on the other seeds.

    Returns:
      float32[seeds, ...] success fraction (and mean steps if asked).
    """
    _check_runs(runs, random_action_prob, pool)
    q = jnp.asarray(q)
    if q.shape[-2:] != tuple(tables.neighbors.shape):
        raise ConfigError(f"q must end in {tuple(tables.neighbors.shape)}, got {q.shape}")
    lead = q.shape[:-2]
    flat_keys = _per_snapshot_keys(keys, lead)
    rate, steps = _pool_rates(
        flat_keys, q.reshape(-1, 1, *q.shape[-2:]), _single_level_hierarchy(tables), tables,
        jnp.asarray(params.max_steps, jnp.int32), jnp.float32(random_action_prob), int(runs),
        int(pool),
    )
    rate, steps = rate.reshape(lead), steps.reshape(lead)
    return (rate, steps) if return_steps else rate


def success_rate(
    key: jax.Array,
    tables: LevelTables,
    q: jax.Array,
    params: EnvParams,
    runs: int = 500,
    random_action_prob: float = 0.05,
    return_steps: bool = False,
    pool: int = DEFAULT_POOL,
):
    """Monte Carlo success rate of every Q snapshot, all runs and snapshots in one jitted call.

    Args:
      key: PRNG key; each snapshot gets its own independent runs.
      tables: the level.
      q: [..., S, A] snapshots (e.g. [seeds, R, S, A]).
      params: `EnvParams`; `max_steps` is the step cap of a run.
      runs: Monte Carlo runs per snapshot.
      random_action_prob: probability of a uniformly random action at each step.
      return_steps: also return the mean run length.
      pool: runs stepped at once (speed only; results do not depend on it).

    Returns:
      float32[...] success fraction per snapshot (and float32[...] mean steps if asked).
    """
    return success_rate_batched(
        key, tables, q, params, runs, random_action_prob, return_steps, pool
    )


# ----------------------------------------------------------------------------- composite


def _pad_rows(x: np.ndarray | jax.Array, size: int, fill) -> jax.Array:
    """Pad axis -1 (for 1-D) or the vertex axis of [..., S, A] to `size`."""
    x = jnp.asarray(x)
    return jnp.pad(x, [(0, 0)] * (x.ndim - 1) + [(0, size - x.shape[-1])], constant_values=fill)


def _stack_q(qs: Sequence[jax.Array], size: int) -> jax.Array:
    """Pad each [..., S_j, A] table to S_max rows and stack at axis -3: [..., M, S_max, A]."""
    padded = [
        jnp.pad(jnp.asarray(q), [(0, 0)] * (q.ndim - 2) + [(0, size - q.shape[-2]), (0, 0)])
        for q in qs
    ]
    return jnp.stack(padded, axis=-3)


def composite_success_batched(
    keys: jax.Array,
    levels: Sequence[LevelTables],
    qs: Sequence[jax.Array],
    up: Sequence[np.ndarray],
    down: Sequence[np.ndarray],
    params: EnvParams | Sequence[EnvParams],
    runs: int = 500,
    random_action_prob: float = 0.05,
    return_steps: bool = False,
    pool: int = DEFAULT_POOL,
):
    """Monte Carlo success rate of the composite multiresolution agent (rules: module doc).

    Args:
      keys: typed PRNG keys matching the leading axes of the q tables (e.g. [seeds]), or
        fewer axes (then each is split over the remaining ones); a single key for
        `composite_success`.
      levels: M `LevelTables`, coarsest (level 0, whole domain) first.
      qs: M tables [..., S_j, A] with the same leading axes (e.g. [seeds]).
      up: M-1 arrays int32[S_j]: level-j vertex -> index of the same point on level j+1
        (only read at level-j pseudo-goals; other entries may be -1). M arrays (as in
        `multires.LevelMaps`, last one unused) are accepted too.
      down: M-1 arrays int32[S_j] for j = 1..M-1: level-j vertex -> nearest level j-1 vertex.
        M arrays (first one unused) are accepted too.
      params: per-level `EnvParams` (the cap is the sum of their `max_steps`), or one
        `EnvParams` whose `max_steps` is the total cap.
      runs, random_action_prob, return_steps: as in `success_rate`.

    Returns:
      float32[...] success fraction per set of tables (and mean steps if asked).
    """
    _check_runs(runs, random_action_prob, pool)
    num_levels = len(levels)
    if num_levels < 1 or len(qs) != num_levels:
        raise ConfigError(f"need one q per level: {len(qs)} q tables for {num_levels} levels")
    # Accept M maps each (multires.LevelMaps: up[M-1] and down[0] unused) or M-1 maps each.
    up = [np.asarray(u) for u in up][: num_levels - 1]
    down = [np.asarray(d) for d in down][-(num_levels - 1):] if num_levels > 1 else []
    if len(up) != num_levels - 1 or len(down) != num_levels - 1:
        raise ConfigError(
            f"up and down must hold M-1 = {num_levels - 1} (or M) maps, got {len(up)} and "
            f"{len(down)}"
        )
    lead = jnp.shape(qs[0])[:-2]
    for j, (lv, q) in enumerate(zip(levels, qs, strict=True)):
        expected = (*lead, *lv.neighbors.shape)
        if tuple(jnp.shape(q)) != expected:
            raise ConfigError(f"qs[{j}] has shape {jnp.shape(q)}, expected {expected}")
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
    if isinstance(params, EnvParams):
        cap = int(params.max_steps)
    else:
        if len(params) != num_levels:
            raise ConfigError(f"params: {len(params)} EnvParams for {num_levels} levels")
        cap = int(sum(int(p.max_steps) for p in params))

    size = max(lv.goal.shape[0] for lv in levels)
    zeros = np.zeros(size, np.int32)
    h = _Hierarchy(
        neighbors=jnp.stack([
            jnp.pad(lv.neighbors, [(0, size - lv.neighbors.shape[0]), (0, 0)],
                    constant_values=LEAVES_DOMAIN)
            for lv in levels
        ]),
        goal=jnp.stack([_pad_rows(lv.goal, size, False) for lv in levels]),
        # -1 (unused) entries become 0: they are only gathered under a mask that drops them.
        up=jnp.stack([_pad_rows(np.maximum(u, 0).astype(np.int32), size, 0) for u in up] + [zeros]),
        down=jnp.stack([zeros] + [_pad_rows(d.astype(np.int32), size, 0) for d in down]),
    )
    q = _stack_q(qs, size)
    rate, steps = _pool_rates(
        _per_snapshot_keys(keys, lead), q.reshape(-1, *q.shape[-3:]), h, levels[0],
        jnp.int32(cap), jnp.float32(random_action_prob), int(runs), int(pool),
    )
    rate, steps = rate.reshape(lead), steps.reshape(lead)
    return (rate, steps) if return_steps else rate


def composite_success(
    key: jax.Array,
    levels: Sequence[LevelTables],
    qs: Sequence[jax.Array],
    up: Sequence[np.ndarray],
    down: Sequence[np.ndarray],
    params: EnvParams | Sequence[EnvParams],
    runs: int = 500,
    random_action_prob: float = 0.05,
    return_steps: bool = False,
    pool: int = DEFAULT_POOL,
):
    """Composite success with one key split over all leading axes (see the batched form)."""
    return composite_success_batched(
        key, levels, qs, up, down, params, runs, random_action_prob, return_steps, pool
    )


# ----------------------------------------------------------------------------- V and pi


def optimal_q(tables: LevelTables, params: EnvParams, gamma: float, *, tol: float = 1e-12,
              max_iter: int = 100_000) -> np.ndarray:
    """Q* of one level: the fixed point of the Eq. 1 target, by value iteration (float64).

    The level is deterministic, so Q*(s, a) = r + gamma max_a' Q*(s', a'), with no bootstrap
    where the step ends the episode (a pseudo-goal, or a step out of the region: reward
    `boundary_penalty`, state stays). Q-learning converges to this table, so the Monte Carlo
    success of Q* is where the learned success curves go under the evaluation's random
    actions (a limit, not a strict bound: a partly learned table can be safer). Without a
    step cap (it truncates, it is not part of the MDP).

    Returns:
      float64[S, A].
    """
    if not 0 <= gamma < 1:
        raise ConfigError(f"gamma must lie in [0, 1), got {gamma}")
    cl = np.asarray(tables.cl, np.float64)
    nb = np.asarray(tables.neighbors)
    goal = np.asarray(tables.goal, bool)
    blocked = nb < 0
    nxt = np.where(blocked, np.arange(cl.shape[0])[:, None], nb)
    g = float(params.goal)
    reward = np.where(blocked, float(params.boundary_penalty),
                      np.abs(g - cl)[:, None] - np.abs(g - cl[nxt]))  # Eq. 13
    bootstrap = ~(blocked | goal[nxt])
    q = np.where(bootstrap, 0.0, reward)
    for _ in range(max_iter):
        new = reward + gamma * np.where(bootstrap, q.max(axis=1)[nxt], 0.0)
        if np.max(np.abs(new - q), initial=0.0) <= tol:
            return new
        q = new
    raise FloatingPointError(f"value iteration did not converge in {max_iter} sweeps")


def value_and_policy(q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """V(s) = max_a Q(s, a) (Eq. 14) and the greedy action (Eq. 15; ties -> lowest index).

    Args:
      q: [..., S, A].

    Returns:
      (V [..., S], pi int32[..., S]).
    """
    q = jnp.asarray(q)
    return jnp.max(q, axis=-1), jnp.argmax(q, axis=-1).astype(jnp.int32)


def assemble_value_policy(
    qs: Sequence[jax.Array], level_idx: np.ndarray, vertex_idx: np.ndarray
) -> tuple[jax.Array, jax.Array]:
    """V and pi on arbitrary points, point k read from level `level_idx[k]`, vertex `vertex_idx[k]`.

    The caller picks, per plotted point, the finest level covering it and its vertex there.

    Args:
      qs: M tables [S_j, A].
      level_idx, vertex_idx: int[K].

    Returns:
      (V [K], pi int32[K]); pi indexes the actions of the point's own level.
    """
    level_idx = np.asarray(level_idx)
    vertex_idx = np.asarray(vertex_idx)
    if level_idx.shape != vertex_idx.shape:
        raise ConfigError(f"level_idx {level_idx.shape} and vertex_idx {vertex_idx.shape} differ")
    if level_idx.size and (level_idx.min() < 0 or level_idx.max() >= len(qs)):
        raise ConfigError(
            f"level_idx must be in [0, {len(qs)}), got [{level_idx.min()}, {level_idx.max()}]"
        )
    sizes = np.array([jnp.shape(q)[-2] for q in qs])
    if vertex_idx.size and (vertex_idx.min() < 0 or np.any(vertex_idx >= sizes[level_idx])):
        raise ConfigError("vertex_idx out of range for its level")
    v, pi = value_and_policy(_stack_q(qs, int(sizes.max())))
    return v[level_idx, vertex_idx], pi[level_idx, vertex_idx]


# ----------------------------------------------------------------------------- seeds


# Two-sided 95 % Student-t quantiles t_{0.975, df}, df = 1..30 (beyond: normal 1.96).
_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179,
         2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064,
         2.060, 2.056, 2.052, 2.048, 2.045, 2.042)


def summarize_over_seeds(success, method: str = "t"):
    """Mean and 95 % band over seeds (axis 0) of success rates [seeds, R].

    method "t": mean +- t_{0.975, n-1} * sd / sqrt(n) (sample sd, ddof=1), a 95 % Student-t
    interval for the mean over seeds, clipped to [0, 1]; one seed gives a zero-width band.
    method "minmax": the band is the min and max over seeds.

    Returns:
      (mean, lower, upper) NumPy float64 arrays of shape [R].
    """
    x = np.asarray(success, dtype=np.float64)
    if x.ndim < 1 or x.shape[0] < 1:
        raise ConfigError(f"success must have a leading seed axis, got shape {x.shape}")
    mean = x.mean(axis=0)
    if method == "minmax":
        return mean, x.min(axis=0), x.max(axis=0)
    if method != "t":
        raise ConfigError(f"method must be 't' or 'minmax', got {method!r}")
    n = x.shape[0]
    if n == 1:
        return mean, mean.copy(), mean.copy()
    t = _T975[n - 2] if n - 1 <= len(_T975) else 1.96
    half = t * x.std(axis=0, ddof=1) / math.sqrt(n)
    return mean, np.clip(mean - half, 0.0, 1.0), np.clip(mean + half, 0.0, 1.0)
