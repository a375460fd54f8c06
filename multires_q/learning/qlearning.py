"""Batched 1-step tabular TD learning (Eq. 1) on one grid level, vmapped over seeds.

One learner = one Q table [S, A] trained by `num_envs` episodes running side by side.
Every batched step each active environment picks an epsilon-greedy action (argmax ties
broken uniformly at random), steps, and the batch's TD errors update the one table.

Rules (documented here because they define what "an episode" and "an update" mean):

- Duplicate (s, a) pairs in one batched step: every TD error is computed from the
  pre-update table, and duplicates are averaged, Q[s,a] += lr * mean(deltas of that pair)
  (implemented as a scatter-add of lr * delta / count). With `num_envs = 1` this is exactly
  the sequential algorithm of the paper.
- Episode counting is exact: `episodes` means completed episodes summed over the parallel
  environments, and a level runs exactly `episodes` of them. Training runs in chunks, one
  Q snapshot after each; chunk k (0-based) is credited with the completed episodes numbered
  k * record_every + 1 ... (k + 1) * record_every, where completed episodes are numbered in
  the order (batched step, environment index). Two regimes, fixed by `num_envs`:

  * `num_envs <= record_every` (drain; `num_envs = 1` is the paper's sequential loop):
    inside a chunk an environment starts a new episode only while fewer than
    `record_every` episodes have been started in the chunk (ties between environments that
    finish on the same step go to the lower environment index), idle environments do
    nothing, and the chunk ends (a `lax.while_loop`) when all of its episodes completed. So
    every chunk holds exactly its `record_every` whole episodes, no episode spans two
    chunks, and the snapshot holds exactly (k + 1) * record_every episodes' updates.
  * `num_envs > record_every` (streaming; `LearnerConfig.streaming`): every environment
    runs all the time and restarts as soon as its episode ends, as long as fewer than
    `episodes` episodes have been started in the level (lower index first); episodes in
    flight at a snapshot carry over into the next chunk (`LearnerState.stream`). Chunk k
    ends after the batched step in which episode number (k + 1) * record_every completes,
    and its snapshot is the table after that step: it also holds that step's other
    completions (numbered beyond (k + 1) * record_every; they are credited to the chunks
    their numbers fall in, and a chunk whose episodes all completed in an earlier step
    takes no step and repeats the previous snapshot) and the transitions so far of the
    episodes in flight. A chunk's `steps` and `iterations` are the batched steps it ran.
    The last chunk drains: no episode starts beyond `episodes`, so the level ends with
    every environment idle and exactly `episodes` completed.

  In both regimes snapshot k sits at (k + 1) * record_every episodes on the curves' x-axis
  (`ChunkStats.episodes`), and its `mean_return` / `success_fraction` are over exactly the
  chunk's `record_every` credited episodes.
- Epsilon (and the learning rate) follow optax schedules of the learner's completed-episode
  count at the start of each batched step: epsilon linear from `eps_start` to `eps_end`
  over `cfg.horizon` episodes (the level's `episodes` unless `schedule_episodes` is set),
  then constant.
- Terminated transitions (pseudo-goal, boundary) do not bootstrap; truncated ones
  (step cap) do.

Learners (static `LearnerConfig.algorithm`; TD targets in `multires_q.learning.td`): `q_learning`
(the paper's Eq. 1, the default), `expected_sarsa` (the expectation under the
epsilon-greedy policy at the current epsilon), `sarsa` and `double_q`. All four share this
kernel: the same draws, schedules, batching and episode counting. Their own rules:

- `sarsa` bootstraps on the action it will take next, so every action is chosen one step
  ahead: at the end of a batched step, from the table before that step's update, with the
  next step's draws and the epsilon of the next step's episode count (at a chunk's first
  step: from the table at the chunk's start). The action of an environment that was reset
  is chosen at its fresh start vertex. A truncated step (step cap) bootstraps on
  Q(s', a') with a' drawn at the true next vertex s' from the same next-step draws, since
  the environment itself moves on to a fresh start.
- `double_q` keeps two tables QA, QB (`LearnerState.q`, `LearnerState.q_b`); it acts on,
  and its snapshots, final table and the evaluator see, their mean (QA + QB) / 2. Each
  transition updates one table, QB when the low bit of the step's first word is set
  (`rng.StepDraws.update_second`; epsilon uses only the top 24 bits of that word).

Randomness: each learner carries one key; every batched step splits it once
(`key, step_key = split(key)`) and turns `step_key` into all of the step's random numbers
for all environments (`rng.step_draws`: 4 words per environment). For speed on CPU the
learner computes each step's split and words two steps ahead, and the step's actions,
transitions and TD targets at the end of the step before (`prepare_step`), through its loop
carry, with `rng`'s unrolled threefry (bit-identical to `jax.random`); `reference.py`
replays the same keys through `rng.step_draws`.

Seeds: `train_chunks` takes a `LearnerState` with a leading seed axis. The per-agent step
is written for one learner and vmapped; the `while_loop` is written outside that vmap with
an `any` over seeds, and a learner that is not running is an exact no-op (its key is not
advanced). This keeps seed i of a batch bit-identical to a batch of one, and avoids what
`vmap(while_loop)` would do with a per-seed predicate: select the whole carry, Q table
included, on every iteration. Drain: one loop per chunk (every learner waits for the
others at its end). Streaming: one loop per call, in which each learner moves on to its
next chunk as soon as its current one ends (`multires_q.learning.streaming`).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from multires_q.core import rng
from multires_q.core.errors import ConfigError
from multires_q.learning import streaming
from multires_q.learning.learner import (
    AgentParams,
    ChunkOutput,
    ChunkStats,
    LearnerConfig,
    LearnerState,
    policy_q,
)
from multires_q.learning.level_env import (
    EnvParams,
    LevelTables,
    start_indices,
)
from multires_q.learning.step import begin_chunk, chunk_running, end_chunk, init_agent, learner_step
from multires_q.xla import aot


@aot.jit(static_argnames=("cfg",))
def _init_learners(keys, tables, env_params, cfg, q_init):
    """vmap of `init_agent` over keys (and over q_init when it has a seed axis)."""
    q_axis = None if q_init is None or q_init.ndim == 2 else 0
    return jax.vmap(init_agent, in_axes=(0, None, None, None, q_axis))(
        keys, tables, env_params, cfg, q_init
    )


def init_learner(
    keys: jax.Array,
    tables: LevelTables,
    env_params: EnvParams,
    cfg: LearnerConfig,
    q_init: jax.Array | None = None,
) -> LearnerState:
    """Initial state of `len(keys)` independent learners.

    Args:
      keys: typed PRNG keys [seeds] (`rng.seed_keys([0, 1, ...])`) or a sequence of int seeds.
      tables: the level (`level_env.make_tables`).
      env_params: `EnvParams` shared by all seeds.
      cfg: static `LearnerConfig`.
      q_init: optional initial Q, [S, A] (shared) or [seeds, S, A] (e.g. `init_from_coarser`).

    Returns:
      LearnerState with a leading seed axis on every leaf.
    """
    if not (isinstance(keys, jax.Array) and jnp.issubdtype(keys.dtype, jax.dtypes.prng_key)):
        keys = rng.seed_keys(list(keys))
    if keys.ndim != 1:
        raise ConfigError(f"keys must be a 1-D array of typed keys [seeds], got shape {keys.shape}")
    shape = tuple(tables.neighbors.shape)
    if q_init is not None:
        q_init = jnp.asarray(q_init, cfg.q_dtype)
        if q_init.shape not in (shape, (keys.shape[0], *shape)):
            raise ConfigError(
                f"q_init must have shape {shape} or {(keys.shape[0], *shape)}, got {q_init.shape}"
            )
    if int(jnp.sum(tables.start)) < 1:
        raise ConfigError("tables.start holds no vertex")
    return _init_learners(keys, tables, env_params, cfg, q_init)


@aot.jit(static_argnames=("cfg", "n_chunks"))
def train_chunks(
    state: LearnerState,
    tables: LevelTables,
    env_params: EnvParams,
    agent_params: AgentParams,
    cfg: LearnerConfig,
    n_chunks: int,
) -> tuple[LearnerState, ChunkOutput]:
    """Train every learner of the batch for `n_chunks` chunks of `record_every` episodes.

    One compiled call per (level shape, cfg, n_chunks); call it repeatedly with a small
    `n_chunks` to update a progress bar between calls.

    Args:
      state: `LearnerState` with a leading seed axis (from `init_learner` or a previous call).
      tables, env_params, agent_params: the level and the traced parameters (shared by seeds).
      cfg: static `LearnerConfig`.
      n_chunks: number of chunks to run in this call.

    Returns:
      (new state, ChunkOutput with q [seeds, n_chunks, S, A] and stats [seeds, n_chunks]).
    """
    starts = start_indices(tables)
    if cfg.streaming:
        return streaming.train(state, starts, tables, env_params, agent_params, cfg, n_chunks)
    agent_step = jax.vmap(
        partial(learner_step, starts=starts, tables=tables, env_params=env_params,
                agent_params=agent_params, cfg=cfg)
    )

    def chunk(scan_carry: tuple[LearnerState, jax.Array],
              k: jax.Array) -> tuple[tuple[LearnerState, jax.Array], ChunkStats]:
        learners, snapshots = scan_carry
        carry = jax.vmap(partial(begin_chunk, starts=starts, tables=tables,
                                 env_params=env_params, agent_params=agent_params,
                                 cfg=cfg))(learners)
        carry = jax.lax.while_loop(
            lambda c: jnp.any(jax.vmap(partial(chunk_running, cfg=cfg))(c)), agent_step, carry
        )
        learners, out = jax.vmap(partial(end_chunk, cfg=cfg))(carry)
        # Written in place at [:, k]: a scan output would be [n_chunks, seeds, ...] and its
        # swap to seeds-first a copy of every snapshot (a tenth of a 16,384-env call).
        snapshots = jax.lax.dynamic_update_index_in_dim(snapshots, out.q, k, axis=1)
        return (learners, snapshots), out.stats

    q = policy_q(state)
    snapshots = jnp.zeros((q.shape[0], n_chunks, *q.shape[1:]), q.dtype)
    (state, snapshots), stats = jax.lax.scan(chunk, (state, snapshots),
                                             jnp.arange(n_chunks, dtype=jnp.int32))
    return state, ChunkOutput(q=snapshots, stats=jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1),
                                                              stats))


def init_from_coarser(q_coarse: jax.Array, fine_to_coarse_index: jax.Array) -> jax.Array:
    """Initial fine-level Q: the coarse Q rows at each fine vertex's nearest coarse vertex.

    Args:
      q_coarse: [..., S_coarse, A] (leading axes, e.g. seeds, are kept).
      fine_to_coarse_index: int32[S_fine] nearest (or coinciding) coarse vertex.

    Returns:
      [..., S_fine, A].
    """
    return jnp.take(q_coarse, jnp.asarray(fine_to_coarse_index, jnp.int32), axis=-2)
