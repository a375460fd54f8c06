"""Monte Carlo evaluation of Q tables: the paper's test of a learned policy (Sec. VI-B).

A run starts at a uniformly random start vertex (in the region, not a pseudo-goal), acts
greedily on Q (argmax ties broken at random), but with probability `random_action_prob`
(the paper's 5 %) takes an action drawn uniformly over all 2N actions, the greedy one
included ("The agent retains a 5% probability of choosing a random action", Sec. VI-B);
it succeeds on reaching a pseudo-goal and fails on a step out of the region or the domain,
or at the step cap `EnvParams.max_steps` (the paper's agent that "gets lost").

The engine runs hierarchies: one step of one run (`run_step`) moves through a stack of
levels with the composite agent's hand-off rules (`multires_q.learning.composite`), and a single
level is the one-level case. The step is vmapped over a pool of slots that work through
the queue of all runs of all snapshots (`pool_rates`), so `success_rate` of q
[seeds, R, S, A] is one jitted call whose cost follows the total number of steps, not
(longest run) x (number of runs). Each run draws from its own key (`fold_in(run_key, t)` per
step), so results depend on neither the pool size nor the other snapshots or seeds. On
XLA:CPU with loop kernels on (`multires_q.xla.kernels`), `serial_rates` runs the same runs one
after another inside one native loop instead, about 1.3-3x faster per step, with the same bits.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from multires_q.core import rng
from multires_q.core.errors import ConfigError
from multires_q.discretization.grid import LEAVES_DOMAIN, LEAVES_REGION
from multires_q.learning.learner import select_action
from multires_q.learning.level_env import EnvParams, LevelTables, start_indices
from multires_q.xla import aot, kernels

DEFAULT_POOL = 2048  # evaluation runs stepped side by side (speed only)


class Hierarchy(NamedTuple):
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


def run_step(
    bits: jax.Array,
    t: jax.Array,
    level: jax.Array,
    vertex: jax.Array,
    q: jax.Array,
    b: int | jax.Array,
    h: Hierarchy,
    n_start: int | jax.Array,
    cap: int | jax.Array,
    eps: float | jax.Array,
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array, jax.Array]:
    """One step of one run through the levels (rules: `composite`; M = 1: a level).

    Args:
      bits: this step's words uint32[4], `rng.run_step_words(step_key, t)` (draws from
        `fold_in(step_key, t)` of the run's key), so a run's outcome does not depend on how
        runs are scheduled.
      t, level, vertex: the run's state, int32[]; q: [B, M, S_max, A]; b: the run's table
        index; n_start, cap, eps: scalars.

    Returns:
      (level, vertex, t, done, success) after the step, each [].
    """
    num_actions = h.neighbors.shape[2]
    d = rng.draws_from_bits(bits, num_actions, n_start)
    a = select_action(q[b, level, vertex], d.explore_u, d.random_action, d.tie_bits, eps)
    level, vertex, fail, success = apply_action(h, level, vertex, a)
    t = t + 1
    return level, vertex, t, fail | success | (t >= cap), success


def apply_action(h: Hierarchy, level: jax.Array, vertex: jax.Array,
                 a: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Where action `a` takes the composite agent from (level, vertex), hand-offs included.

    Returns:
      (level, vertex, fail, success) after the move, each []: a step out of the region
      descends to the coarser level (out of level 1's box it fails), a pseudo-goal of a
      non-final level promotes, a finest-level pseudo-goal is success.
    """
    num_levels = h.neighbors.shape[0]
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
    return level, vertex, fail, success


def run_streams(keys: jax.Array, runs: int,
                start0: LevelTables) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Each run's start vertex and step key: `runs` runs per key, in key-major order.

    Run r of key k starts at a uniformly random start vertex of `start0` and draws step t
    from `fold_in(step_key, t)`; the operational stage (`multires_q.operational.flight`) flies the
    same runs, so its starts and decisions match this Monte Carlo run for run.

    Args:
      keys: typed PRNG keys [K].

    Returns:
      (start_vertex int32[K * runs], step_keys [K * runs], n_start int32[]).
    """
    total = keys.shape[0] * runs
    start_index, n_start = start_indices(start0)
    run_keys = jax.vmap(lambda k: jax.random.split(k, runs))(keys).reshape(total)
    split = jax.vmap(jax.random.split)(run_keys)  # [total, 2]: start key, step key
    start_keys, step_keys = split[:, 0], split[:, 1]
    start_bits = jax.vmap(lambda k: jax.random.bits(k, (), jnp.uint32))(start_keys)
    return start_index[rng.rank_from_bits(start_bits, n_start)], step_keys, n_start


@aot.jit(static_argnames=("runs", "pool"))
def pool_rates(keys: jax.Array, q: jax.Array, h: Hierarchy, start0: LevelTables, cap: jax.Array,
               eps: jax.Array, runs: int, pool: int) -> tuple[jax.Array, jax.Array]:
    """Success fraction and mean length of `runs` runs for each of the B tables q [B, M, S, A].

    Runs are independent (each has its own key), so instead of vmapping a while_loop over
    all B * runs runs (which would step every run until the longest finishes) a pool of
    `pool` slots steps the active runs and refills a slot from the queue when its run ends.
    Results do not depend on `pool`. (One function of about 60 lines: the loop body closes
    over the run queue built here, its keys and start vertices.)

    Args:
      keys: typed PRNG keys [B], one per table; start0: level 1 (its starts); cap: int32[]
        step cap; eps: float32[] random-action probability.

    Returns:
      (success fraction float32[B], mean length float32[B]).
    """
    num_tables = keys.shape[0]
    total = num_tables * runs
    slots = min(pool, total)
    start_vertex, step_keys, n_start = run_streams(keys, runs, start0)
    step = jax.vmap(run_step, in_axes=(0, 0, 0, 0, None, 0, None, None, None, None))

    def bits_at(run: jax.Array, t: jax.Array) -> jax.Array:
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


@aot.jit(static_argnames=("runs",))
def serial_rates(keys: jax.Array, q: jax.Array, h: Hierarchy, start0: LevelTables,
                 cap: jax.Array, eps: jax.Array, runs: int) -> tuple[jax.Array, jax.Array]:
    """`pool_rates` one run after another: a loop with no scatter, so XLA:CPU can compile it
    into one kernel (`multires_q.xla.kernels`), where a step costs about a third of a pool step.

    Each run replays the same keys and steps as in the pool, and the means reduce the same
    per-run arrays, so both engines return the same bits.
    """
    num_tables = keys.shape[0]
    total = num_tables * runs
    start_vertex, step_keys, n_start = run_streams(keys, runs, start0)

    def one_run(r: jax.Array,
                results: tuple[jax.Array, jax.Array]) -> tuple[jax.Array, jax.Array]:
        success_all, steps_all = results
        key = step_keys[r]

        def body(c: tuple[jax.Array, ...]) -> tuple[jax.Array, ...]:
            level, vertex, t, _, _ = c
            return run_step(rng.run_step_words(key, t), t, level, vertex, q, r // runs, h,
                            n_start, cap, eps)

        zero, no = jnp.int32(0), jnp.bool_(False)
        _, _, t, _, success = jax.lax.while_loop(lambda c: ~c[3], body,
                                                 (zero, start_vertex[r], zero, no, no))
        return (jax.lax.dynamic_update_slice(success_all, success[None], (r,)),
                jax.lax.dynamic_update_slice(steps_all, t[None], (r,)))

    success, steps = jax.lax.fori_loop(
        0, total, one_run, (jnp.zeros((total,), bool), jnp.zeros((total,), jnp.int32)))
    success = success.reshape(num_tables, runs)
    steps = steps.reshape(num_tables, runs)
    return jnp.mean(success, axis=1, dtype=jnp.float32), jnp.mean(steps, axis=1, dtype=jnp.float32)


def rates(keys: jax.Array, q: jax.Array, h: Hierarchy, start0: LevelTables, cap: jax.Array,
          eps: jax.Array, runs: int, pool: int) -> tuple[jax.Array, jax.Array]:
    """Success fraction and mean length per table: `serial_rates` where loop kernels are on
    (`kernels.loop_kernels()`, XLA:CPU), else the `pool_rates` pool. Same bits either way."""
    if kernels.loop_kernels():
        return serial_rates(keys, q, h, start0, cap, eps, runs)
    return pool_rates(keys, q, h, start0, cap, eps, runs, pool)


def _pad_rows(x: np.ndarray | jax.Array, size: int, fill) -> jax.Array:
    """Pad axis -1 (for 1-D) or the vertex axis of [..., S, A] to `size`."""
    x = jnp.asarray(x)
    return jnp.pad(x, [(0, 0)] * (x.ndim - 1) + [(0, size - x.shape[-1])], constant_values=fill)


def stack_hierarchy(levels: Sequence[LevelTables], up: Sequence[np.ndarray],
                    down: Sequence[np.ndarray]) -> Hierarchy:
    """Pad the M levels to S_max vertices and stack them with their M-1 up and down maps.

    A single level is `stack_hierarchy([tables], [], [])`: a -1 step is then a failure, like -2.

    Args:
      levels: M `LevelTables`, coarsest first.
      up: M-1 arrays int[S_j], j = 0..M-2: vertex -> same point on level j+1 (-1: unused).
      down: M-1 arrays int[S_j], j = 1..M-1: vertex -> nearest level j-1 vertex.
    """
    size = max(lv.goal.shape[0] for lv in levels)
    zeros = np.zeros(size, np.int32)
    return Hierarchy(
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


def check_runs(runs: int, random_action_prob: float, pool: int = DEFAULT_POOL) -> None:
    """Eager validation of the Monte Carlo settings."""
    if not isinstance(pool, (int, np.integer)) or pool < 1:
        raise ConfigError(f"pool must be a positive integer, got {pool!r}")
    if not isinstance(runs, (int, np.integer)) or runs < 1:
        raise ConfigError(f"runs must be a positive integer, got {runs!r}")
    if not 0.0 <= float(random_action_prob) <= 1.0:
        raise ConfigError(f"random_action_prob must be in [0, 1], got {random_action_prob!r}")


def per_snapshot_keys(keys: jax.Array, lead: tuple[int, ...]) -> jax.Array:
    """One key per snapshot, flattened [prod(lead)]: keys [k...] each split over lead[len(k):]."""
    keys = jnp.asarray(keys)
    if tuple(keys.shape) != tuple(lead[: keys.ndim]):
        raise ConfigError(f"keys of shape {keys.shape} must match the leading axes {lead} of q")
    rest = math.prod(lead[keys.ndim:])
    per = jax.vmap(lambda k: jax.random.split(k, rest))(keys.reshape(-1))
    return per.reshape(-1)


def success_rate(
    keys: jax.Array,
    tables: LevelTables,
    q: jax.Array,
    params: EnvParams,
    runs: int = 500,
    random_action_prob: float = 0.05,
    return_steps: bool = False,
    pool: int = DEFAULT_POOL,
) -> jax.Array | tuple[jax.Array, jax.Array]:
    """Monte Carlo success rate of every Q snapshot, all runs and snapshots in one jitted call.

    Args:
      keys: typed PRNG keys matching the leading axes of q, or fewer (e.g. [seeds] for q
        [seeds, R, S, A]: seed i's snapshots use runs drawn from `keys[i]` only, so its
        numbers do not depend on the other seeds; a single key is split over all axes).
      tables: the level.
      q: [..., S, A] snapshots.
      params: `EnvParams`; `max_steps` is the step cap of a run.
      runs: Monte Carlo runs per snapshot.
      random_action_prob: probability of a uniformly random action at each step.
      return_steps: also return the mean run length.
      pool: runs stepped at once by the pool engine (speed only; results depend neither on
        it nor on the engine, `rates`).

    Returns:
      float32[...] success fraction per snapshot (and float32[...] mean steps if asked).
    """
    check_runs(runs, random_action_prob, pool)
    q = jnp.asarray(q)
    if q.shape[-2:] != tuple(tables.neighbors.shape):
        raise ConfigError(f"q must end in {tuple(tables.neighbors.shape)}, got {q.shape}")
    lead = q.shape[:-2]
    flat_keys = per_snapshot_keys(keys, lead)
    rate, steps = rates(
        flat_keys, q.reshape(-1, 1, *q.shape[-2:]), stack_hierarchy([tables], [], []), tables,
        jnp.asarray(params.max_steps, jnp.int32), jnp.float32(random_action_prob), int(runs),
        int(pool),
    )
    rate, steps = rate.reshape(lead), steps.reshape(lead)
    return (rate, steps) if return_steps else rate
