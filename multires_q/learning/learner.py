"""The batched learner's pieces: static config, traced parameters, state, and Eq. 1 on one table.

The rules of a chunk, an episode and an update are `qlearning`'s docstring; the step that
uses these is `step`, shared by the drain loop (`qlearning`) and the streaming loop
(`streaming`).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from multires_q.core.errors import ConfigError
from multires_q.learning import td
from multires_q.learning.level_env import (
    EnvState,
    Transition,
)


def check_chunking(episodes: int, record_every: int,
                   names: tuple[str, str] = ("episodes", "record_every")) -> None:
    """Training runs in whole chunks: `episodes` must be a multiple of `record_every`."""
    if episodes % record_every:
        raise ConfigError(f"{names[0]} = {episodes} must be a multiple of "
                          f"{names[1]} = {record_every}")


@dataclasses.dataclass(frozen=True)
class LearnerConfig:
    """Static learner settings (they fix shapes or loop bounds; a change recompiles).

    No defaults here: the experiment's live in `settings.schema` (`adapter.learner_settings`).
    """

    num_envs: int  # parallel episodes updating one table (> record_every: streaming regime)
    episodes: int  # completed episodes per level (summed over envs)
    record_every: int  # episodes per chunk = snapshot interval
    q_dtype: str  # dtype of the Q table
    # Episodes over which epsilon (and the learning rate) anneal; None: all `episodes`.
    schedule_episodes: int | None = None
    algorithm: str = "q_learning"  # TD target (`td.ALGORITHMS`); it changes the traced program

    def __post_init__(self):
        """Type and shape guards (the user-facing checks are `validation.validate`)."""
        for name in ("num_envs", "episodes", "record_every"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ConfigError(f"{name} must be a positive integer, got {value!r}")
        check_chunking(self.episodes, self.record_every)
        if self.schedule_episodes is not None and (
                not isinstance(self.schedule_episodes, (int, np.integer))
                or self.schedule_episodes < 1):
            raise ConfigError(f"schedule_episodes must be a positive integer or None, got "
                              f"{self.schedule_episodes!r}")
        if jnp.dtype(self.q_dtype).kind != "f":
            raise ConfigError(f"q_dtype must be a float dtype, got {self.q_dtype!r}")
        td.check_algorithm(self.algorithm)

    @property
    def envs(self) -> int:
        """Environments allocated: all `num_envs` (no cap since the streaming regime)."""
        return self.num_envs

    @property
    def streaming(self) -> bool:
        """num_envs > record_every: episodes carry over snapshots (module docstring)."""
        return self.num_envs > self.record_every

    @property
    def horizon(self) -> int:
        """Episodes of the epsilon and learning-rate schedules."""
        return self.episodes if self.schedule_episodes is None else self.schedule_episodes

    @property
    def num_chunks(self) -> int:
        """Snapshots per level, R = episodes / record_every."""
        return self.episodes // self.record_every


class AgentParams(NamedTuple):
    """Traced learning parameters (vmappable); schedules are over completed episodes.

    No defaults for the paper's values: they live in `multires_q.settings.schema.AgentConfig`.
    """

    learning_rate: float | jax.Array  # alpha in Eq. 1
    gamma: float | jax.Array  # discount in Eq. 1
    eps_start: float | jax.Array  # epsilon of the first episode
    eps_end: float | jax.Array  # epsilon after the schedule's episodes
    learning_rate_end: float | jax.Array | None = None  # None: constant learning rate


class LearnerState(NamedTuple):
    """One learner between chunks (drain regime: every environment idle and reset)."""

    key: jax.Array
    q: jax.Array  # [S, A]
    env_state: EnvState  # leaves [num_envs]
    episodes: jax.Array  # int32[] completed episodes so far
    env_steps: jax.Array  # int32[] environment transitions so far
    q_b: jax.Array | None = None  # [S, A] double_q's second table (None for the others)
    stream: StreamState | None = None  # streaming regime only (num_envs > record_every)


class StreamState(NamedTuple):
    """What a streaming learner carries from one snapshot to the next (leaves [num_envs])."""

    active: jax.Array  # bool[n] environment is inside an episode
    episode_return: jax.Array  # float32[n] undiscounted return so far of that episode
    started: jax.Array  # int32[] episodes started in the level
    snapshots: jax.Array  # int32[] chunks completed
    # The episodes completed in the last batched step (credited to later chunks if their
    # numbers lie beyond the chunk that ran the step): 1-based number (0: none), return,
    # success.
    last_number: jax.Array  # int32[n]
    last_return: jax.Array  # float32[n]
    last_success: jax.Array  # bool[n]


class ChunkStats(NamedTuple):
    """Per-chunk statistics of one learner."""

    episodes: jax.Array  # int32 (k+1) * record_every: the snapshot's place on the x-axis
    steps: jax.Array  # int32 environment transitions in the chunk
    iterations: jax.Array  # int32 batched steps in the chunk
    mean_return: jax.Array  # float32 mean undiscounted return of the chunk's episodes
    success_fraction: jax.Array  # float32 fraction of the chunk's episodes ending at a goal
    # bool the snapshot is finite (double_q: (QA + QB) / 2, which is not finite whenever QA
    # or QB is not, and also if their sum overflows)
    finite: jax.Array


class ChunkOutput(NamedTuple):
    """What `train_chunks` records: leaves [seeds, n_chunks, ...]."""

    q: jax.Array  # [seeds, n_chunks, S, A] snapshot after each chunk
    stats: ChunkStats


class ChunkCarry(NamedTuple):
    """The `while_loop` carry of one learner inside a chunk."""

    learner: LearnerState
    active: jax.Array  # bool[num_envs] environment is inside an episode of this chunk
    episode_return: jax.Array  # float32[num_envs]
    started: jax.Array  # int32 episodes started in this chunk
    completed: jax.Array  # int32 episodes completed in this chunk
    steps: jax.Array  # int32
    iterations: jax.Array  # int32
    return_sum: jax.Array  # float32
    successes: jax.Array  # int32
    # Randomness one step ahead of its use. Step t splits k_{t-1} into (k_t, step key), whose
    # bits are its words w_t (`rng.next_step_words`). At the start of step t the carry holds
    # next_key = k_t (the learner's key after the step), ahead_key = k_{t+1} and
    # next_bits = w_{t+1}; the words of step t went into `pending` at the step before.
    # Passed through the loop carry, the hash is computed once; computed inline, XLA
    # duplicates the unrolled hash into every consumer fusion.
    next_key: jax.Array
    ahead_key: jax.Array
    next_bits: jax.Array  # uint32[num_envs, 4]
    # This step's actions, transitions and TD targets, computed at the end of the step
    # before (or at the chunk's start) from the table this step updates (`prepare_step`).
    pending: PendingStep | None = None
    # streaming: the number of the chunk's last credited episode, (k + 1) * record_every,
    # and the chunk's index in this `train_chunks` call (n_chunks: the call is done).
    bound: jax.Array | None = None
    chunk: jax.Array | None = None
    # streaming, the level's last wave (`_compact`): the environment of each slot (num_envs:
    # an empty slot). None: slot i is environment i.
    index: jax.Array | None = None


# ----------------------------------------------------------------------------- policy


def greedy_action(q_s: jax.Array, tie_bits: jax.Array) -> jax.Array:
    """argmax_a Q(s, a) (Eq. 15); among k tied actions the (tie_bits % k)-th, uniformly.

    Written column by column over the A actions (rows [..., A] broadcast), with
    `tie_bits % k` as a select of constant-divisor remainders: the same action as a
    `cumsum`/`argmax` over the row with a division by k, without a short-axis reduction
    or a per-element integer division (the two slowest parts of the batched CPU step).
    A row holding NaN has no maximum: action 0.
    """
    cols = [q_s[..., i] for i in range(q_s.shape[-1])]
    top = td.row_max(q_s)
    best = [col == top for col in cols]
    k = best[0].astype(jnp.int32)
    for b in best[1:]:
        k = k + b.astype(jnp.int32)
    bits = jnp.asarray(tie_bits, jnp.uint32)
    j = jnp.zeros(bits.shape, jnp.uint32)  # k <= 1: the first (or no) best action
    for d in range(2, len(cols) + 1):
        j = jnp.where(k == d, bits % np.uint32(d), j)  # == rng.rank_from_bits(bits, k)
    j = j.astype(jnp.int32)
    action = jnp.zeros(k.shape, jnp.int32)
    seen = jnp.zeros(k.shape, jnp.int32)  # best actions before column i
    for i, b in enumerate(best):
        action = jnp.where(b & (seen == j), jnp.int32(i), action)
        seen = seen + b.astype(jnp.int32)
    return action


def select_action(q_s: jax.Array, explore_u: jax.Array, random_action: jax.Array,
                  tie_bits: jax.Array, epsilon: float | jax.Array) -> jax.Array:
    """Epsilon-greedy action from one row Q(s, .) [A] and one environment's draws."""
    greedy = greedy_action(q_s, tie_bits)
    return jnp.where(explore_u < epsilon, random_action, greedy).astype(jnp.int32)


def epsilon_at(params: AgentParams, episodes_done: int | jax.Array, episodes: int) -> jax.Array:
    """Epsilon (float32) after `episodes_done` episodes: optax linear schedule over `episodes`."""
    schedule = optax.linear_schedule(params.eps_start, params.eps_end, episodes)
    return jnp.asarray(schedule(episodes_done), jnp.float32)


def learning_rate_at(params: AgentParams, episodes_done: int | jax.Array, episodes: int,
                     dtype: jax.typing.DTypeLike = jnp.float32) -> jax.Array:
    """Learning rate after `episodes_done` episodes (constant unless `learning_rate_end`)."""
    if params.learning_rate_end is None:
        schedule = optax.constant_schedule(params.learning_rate)
    else:
        schedule = optax.linear_schedule(params.learning_rate, params.learning_rate_end, episodes)
    return jnp.asarray(schedule(episodes_done), dtype)


def pair_counts(flat: jax.Array, size: int | None = None) -> jax.Array:
    """For each entry of int32[K], how many entries of the batch equal it (>= 1).

    `size`: the valid keys lie in [0, size) (negative keys are unique by construction).
    The count is an exact integer whichever path computes it, so the path never changes
    a table.
    """
    k = flat.shape[0]
    if k <= 64:  # all-pairs compare: K^2 booleans, cheaper than a sort for small batches
        return jnp.sum(flat[:, None] == flat[None, :], axis=1, dtype=jnp.int32)
    if size is not None and size <= 256 * k:
        # A dense histogram over every (s, a) pair: O(S*A + K), far cheaper than a sort of
        # a large batch (the sort dominated the batched step at 4,096 environments; on the
        # 100,651-state grid, 5 seeds, 4,096 keys: 0.9 ms against 6.0 ms for the sort, and
        # at 1,024 keys 0.9 ms against 0.5 ms, hence the crossover at S * A / K = 256).
        slot = jnp.where(flat >= 0, flat, size)  # the unique invalid keys share a dump slot
        hist = jnp.zeros((size + 1,), jnp.int32).at[slot].add(1)
        return jnp.where(flat >= 0, hist[slot], 1)
    ordered = jnp.sort(flat)
    right = jnp.searchsorted(ordered, flat, side="right")
    left = jnp.searchsorted(ordered, flat, side="left")
    return (right - left).astype(jnp.int32)


def td_update(q: jax.Array, s: jax.Array, a: jax.Array, reward: jax.Array, next_s: jax.Array,
              terminated: jax.Array, valid: jax.Array, lr: float | jax.Array,
              gamma: float | jax.Array, q_sa: jax.Array | None = None) -> jax.Array:
    """Batched Eq. 1 update of one table from K transitions, duplicates averaged.

    All TD errors use the pre-update table; the valid transitions that share an (s, a)
    pair move Q[s, a] by lr * mean of their TD errors (a scatter-add of lr * delta / count).
    Invalid entries change nothing. With K = 1 this is the sequential Eq. 1 update.

    Args:
      q: [S, A] table.
      s, a, next_s: int32[K]; reward: float[K]; terminated, valid: bool[K].
      lr, gamma: scalars.
      q_sa: optional [K] = q[s, a], when the caller has the rows already.

    Returns:
      The new table [S, A].
    """
    target = td.target(reward, td.q_learning_value(q[next_s]), terminated, gamma)  # Eq. 1
    return apply_td(q, s, a, target, valid, lr, q_sa)


def take_action_value(rows: jax.Array, a: jax.Array) -> jax.Array:
    """rows[k, a[k]] of gathered rows [K, A] as a select over the A columns (no gather)."""
    out = rows[..., 0]
    for i in range(1, rows.shape[-1]):
        out = jnp.where(a == i, rows[..., i], out)
    return out


def apply_td(q: jax.Array, s: jax.Array, a: jax.Array, target: jax.Array, valid: jax.Array,
             lr: float | jax.Array, q_sa: jax.Array | None = None) -> jax.Array:
    """Move Q[s, a] toward K targets by lr * mean TD error per (s, a) pair (`td_update`'s rule).

    Args:
      q: [S, A] table; s, a: int32[K]; target: [K] in q's dtype; valid: bool[K]; lr: scalar.
      q_sa: optional [K] = q[s, a] (`take_action_value` of rows the caller gathered).

    Returns:
      The new table [S, A].
    """
    num_states, num_actions = q.shape
    lr = jnp.asarray(lr, q.dtype)
    delta = target - (q[s, a] if q_sa is None else q_sa)
    size = num_states * num_actions
    if s.shape[0] == 1:
        # One update: the 2-D form, which XLA:CPU keeps inside a loop kernel (kernels.py); the
        # flat form below stops the one-seed learner loop from becoming one (measured: the
        # default run's level 1 learned in 17.8 s instead of 1.3 s).
        rows = jnp.where(valid, s, num_states)  # out of range: dropped by the scatter
        return q.at[rows, a].add(lr * delta, mode="drop")
    # Invalid entries get distinct negative keys so they never count as duplicates.
    flat = jnp.where(valid, s * num_actions + a, -1 - jnp.arange(s.shape[0], dtype=jnp.int32))
    step = lr * delta / pair_counts(flat, size).astype(q.dtype)
    # One scalar index per update into the flat table (out of range: dropped): the same
    # adds in the same order as q.at[s, a], and 40 % cheaper on CPU (0.72 against 1.20 ms
    # for 16,384 updates x 5 seeds of a 100,651 x 4 table).
    index = jnp.where(valid, s * num_actions + a, size)
    return q.reshape(size).at[index].add(step, mode="drop").reshape(q.shape)


# ----------------------------------------------------------------------------- one learner


def policy_q(learner: LearnerState) -> jax.Array:
    """The table the learner acts on and the evaluator sees: Q, or (QA + QB) / 2 for double_q.

    Returns:
      [S, A] (with the learner's leading axes, e.g. [seeds, S, A]).
    """
    if learner.q_b is None:
        return learner.q
    return (learner.q + learner.q_b) * jnp.asarray(0.5, learner.q.dtype)


class PendingStep(NamedTuple):
    """One learner's next batched step, before its TD update (leaves [num_envs]).

    `prepare_step` computes it at the end of the step before (or at a chunk's start): the same
    numbers the step itself would compute from the same table, words and episode count, so
    the tables stay bit-identical. Carried through the loop so each is computed once; inline,
    XLA:CPU duplicates the action choice and the environment step into every consumer
    fusion.
    """

    action: jax.Array  # int32 epsilon-greedy action at the environment's vertex
    q_sa: jax.Array | None  # Q[s, a] of the table the step updates (None: sarsa, double_q)
    stepped: EnvState  # the state after the step, with auto-reset
    tr: Transition
    target: jax.Array | None  # TD target from the table before the update (None: sarsa)
    second: jax.Array | None  # double_q: the transition updates QB (None for the others)
