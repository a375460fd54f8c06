"""Random streams: every key of a run, and every random number of a step, from one place.

Keys are pure functions of (seed, purpose, level), so a level's numbers do not depend on the
other levels, on the batch of seeds it runs in, or on where a resumed run restarts:

    key(seed) -> fold_in(purpose) -> fold_in(level)           (`purpose_keys`)

Inside the learner and the evaluator one step of one environment draws four uint32 words
(`step_draws`): explore uniform, random action, argmax tie-break, reset rank. The hot loops
compute them with `split`, `fold_in` and `bits` below: the Threefry-2x32 hash unrolled,
bit-identical to `jax.random`'s (whose CPU lowering is a rolled 5-trip `while_loop` of a
dozen tiny kernels each; unrolled, XLA fuses the hash into the surrounding elementwise work).
`reference.py` replays the learner's keys through `step_draws`, which is how the tests check
the JAX learner against a plain NumPy loop step for step.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


class Purpose(enum.IntEnum):
    """fold_in tags: what a key is for (the values are part of every pinned result)."""

    TRAIN = 1
    EVAL = 2
    BASELINE_TRAIN = 3
    BASELINE_EVAL = 4
    COMPOSITE = 5
    CEILING = 6
    DQN_TRAIN = 7  # the DQN baseline (multires_q.experiment.function_approximation)
    DQN_EVAL = 8
    OPERATIONAL = 9  # the operational stage (experiment.flights, experiment.sequence)


def seed_keys(seeds: Sequence[int]) -> jax.Array:
    """Typed keys [len(seeds)], key i = `jax.random.key(seeds[i])` (a batch is a stack of runs)."""
    return jnp.stack([jax.random.key(int(s)) for s in seeds])


def purpose_keys(seeds: Sequence[int], purpose: Purpose, level: int) -> jax.Array:
    """Typed keys [seeds]: key(seed) folded with (purpose, level); identical in any batch."""
    return jnp.stack([jax.random.fold_in(jax.random.fold_in(jax.random.key(int(s)), purpose),
                                         level) for s in seeds])


def chunk_keys(keys: jax.Array, call: int) -> jax.Array:
    """Keys [seeds] for the `call`-th host call of a level's evaluation: fold_in(key, call)."""
    return jax.vmap(lambda k: jax.random.fold_in(k, call))(keys)


def ceiling_keys(seed: int, num_levels: int) -> jax.Array:
    """Keys [M + 1] of the optimal-policy ceiling: one per level, then the composite agent."""
    return jax.random.split(jax.random.fold_in(jax.random.key(int(seed)), Purpose.CEILING),
                            num_levels + 1)


def unit(bits: jax.Array) -> jax.Array:
    """uint32 bits -> float32 uniform on [0, 1) with 24 random bits (exact in float32)."""
    return (bits >> 8).astype(jnp.float32) * jnp.float32(2.0**-24)


def rank_from_bits(bits: jax.Array, n: jax.Array) -> jax.Array:
    """Map uniform uint32 bits to [0, n): `bits % n` (modulo bias below n / 2**32, negligible)."""
    return (bits % jnp.asarray(n, jnp.uint32)).astype(jnp.int32)


_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))


def threefry2x32(k1: jax.Array, k2: jax.Array, x1: jax.Array, x2: jax.Array
                 ) -> tuple[jax.Array, jax.Array]:
    """The Threefry-2x32 hash (20 rounds) of counts (x1, x2) under key (k1, k2), unrolled.

    Bit-identical to `jax.random`'s threefry2x32 primitive.

    Args:
      k1, k2: uint32 key words (scalars, or broadcastable against the counts).
      x1, x2: uint32 counts, any one shape [...].

    Returns:
      The two uint32 output words, each of the counts' shape [...].
    """
    ks = (k1, k2, k1 ^ k2 ^ np.uint32(0x1BD11BDA))
    x0, x1 = x1 + ks[0], x2 + ks[1]
    for i in range(5):
        for r in _ROTATIONS[i % 2]:
            x0 = x0 + x1
            x1 = (x1 << np.uint32(r)) | (x1 >> np.uint32(32 - r))
            x1 = x0 ^ x1
        x0 = x0 + ks[(i + 1) % 3]
        x1 = x1 + ks[(i + 2) % 3] + np.uint32(i + 1)
    return x0, x1


def _is_threefry(key: jax.Array) -> bool:
    """Typed key using the default threefry2x32 implementation (the fast paths below)."""
    try:
        return "threefry2x32" in str(jax.random.key_impl(key))
    except (TypeError, ValueError):
        return False


def split(key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """`jax.random.split(key)` of a scalar typed key, bit-identical (partitionable threefry)."""
    if not (_is_threefry(key) and jax.config.jax_threefry_partitionable):
        new, sub = jax.random.split(key)
        return new, sub
    data = jax.random.key_data(key)
    zero = jnp.zeros((2,), jnp.uint32)
    b1, b2 = threefry2x32(data[0], data[1], zero, jnp.arange(2, dtype=jnp.uint32))
    impl = jax.random.key_impl(key)
    out = jnp.stack([b1, b2], axis=-1)  # [2, 2]
    return (jax.random.wrap_key_data(out[0], impl=impl),
            jax.random.wrap_key_data(out[1], impl=impl))


def fold_in(key: jax.Array, data: jax.Array) -> jax.Array:
    """`jax.random.fold_in(key, data)` of a scalar typed key and int data, bit-identical."""
    if not _is_threefry(key):
        return jax.random.fold_in(key, data)
    kd = jax.random.key_data(key)
    lo = jnp.asarray(data).astype(jnp.uint32)
    b1, b2 = threefry2x32(kd[0], kd[1], jnp.zeros_like(lo), lo)
    return jax.random.wrap_key_data(jnp.stack([b1, b2]), impl=jax.random.key_impl(key))


def _by_position(key: jax.Array, size: int) -> bool:
    """`bits(key, (size,))` computes entry i from (key, i) alone: partitionable threefry."""
    return _is_threefry(key) and jax.config.jax_threefry_partitionable and size < 2**32


def bits(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    """`jax.random.bits(key, shape, uint32)` of a scalar typed key, bit-identical."""
    size = math.prod(shape)
    if not shape or not _by_position(key, size):
        return jax.random.bits(key, shape, jnp.uint32)
    return bits_at(key, size, jnp.arange(size, dtype=jnp.uint32).reshape(shape))


def bits_at(key: jax.Array, size: int, counters: jax.Array) -> jax.Array:
    """Entries `counters` (uint32, flat positions) of `bits(key, (size,))`, bit-identical.

    Partitionable threefry computes each entry from its position alone; other key
    implementations draw all `size` words and gather (a position >= size gets a word that
    no entry of the full array has).
    """
    if not _by_position(key, size):
        return jnp.take(jax.random.bits(key, (size,), jnp.uint32), counters, mode="clip")
    data = jax.random.key_data(key)
    b1, b2 = threefry2x32(data[0], data[1], jnp.zeros_like(counters), counters)
    return b1 ^ b2


class StepDraws(NamedTuple):
    """All random numbers of one step (leading axes = the `shape` given to `step_draws`)."""

    explore_u: jax.Array  # float32 in [0, 1): explore if < epsilon
    random_action: jax.Array  # int32 in [0, A): the action taken when exploring (any of the A)
    tie_bits: jax.Array  # uint32: picks uniformly among tied greedy actions
    reset_rank: jax.Array  # int32 in [0, n_start): which start vertex an auto-reset picks
    # bool: double Q-learning updates its second table; the low bit of word 0, which
    # explore_u (its top 24 bits) does not use, so it is independent of exploring.
    update_second: jax.Array


def step_draws(key: jax.Array, shape: tuple[int, ...], num_actions: int,
               n_start: int | jax.Array) -> StepDraws:
    """Every random number of one step for `shape` environments, from one key.

    One `bits` call of 4 words per environment, whatever A is (a trailing axis of 4 is also
    many times faster than an odd one with partitionable threefry on CPU).
    """
    return draws_from_bits(bits(key, (*shape, 4)), num_actions, n_start)


def draws_from_bits(words: jax.Array, num_actions: int, n_start: int | jax.Array) -> StepDraws:
    """`StepDraws` from the uint32[..., 4] words of `step_draws`."""
    return StepDraws(
        explore_u=unit(words[..., 0]),
        random_action=rank_from_bits(words[..., 1], num_actions),
        tie_bits=words[..., 2],
        reset_rank=rank_from_bits(words[..., 3], n_start),
        update_second=(words[..., 0] & jnp.uint32(1)) == 1,
    )


def next_step_words(key: jax.Array, n: int, rows: jax.Array | None = None
                    ) -> tuple[jax.Array, jax.Array]:
    """(new key, uint32[n, 4] step words) of the batched learner step that starts from `key`.

    `rows` (int32[m]): only those environments' words, uint32[m, 4], the same numbers as
    rows `rows` of the full [n, 4] (a row >= n gets words no environment uses).
    """
    key, step_key = split(key)
    if rows is None:
        return key, bits(step_key, (n, 4))
    return key, bits_at(step_key, n * 4, rows.astype(jnp.uint32)[:, None] * np.uint32(4)
                        + jnp.arange(4, dtype=jnp.uint32))


def run_step_words(run_key: jax.Array, t: int | jax.Array) -> jax.Array:
    """The uint32[4] words of step `t` of an evaluation run: bits of fold_in(run_key, t)."""
    return bits(fold_in(run_key, t), (4,))


def first_ranks(key: jax.Array, num_envs: int, n_start: int | jax.Array) -> jax.Array:
    """Start ranks of the first episodes of `num_envs` environments (int32[num_envs])."""
    return rank_from_bits(jax.random.bits(key, (num_envs,), jnp.uint32), n_start)
