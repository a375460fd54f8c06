"""Timing the JAX learner: whole levels in timed calls, and each piece of its step alone."""

from __future__ import annotations

import time


def timed_training(tables, params, agent, cfg, keys, keep_q: bool = False, passes: int = 1):
    """Train in calls of `per` chunks after one warm-up call; (state, outputs, per, call ends).

    `per` divides the chunk count, so one compile serves the warm-up and every timed call.
    Without `keep_q` the outputs keep only their statistics (the snapshots are dropped).
    `passes`: train the level that many times (the same numbers each time) and keep the
    fastest pass's timings, the machine being shared.
    """
    import jax

    from multires_q.learning import qlearning

    per = cfg.num_chunks // 4 if cfg.num_chunks % 4 == 0 else cfg.num_chunks
    state = qlearning.init_learner(keys, tables, params, cfg)
    jax.block_until_ready(qlearning.train_chunks(state, tables, params, agent, cfg, per)[1].q)
    best = None
    for _ in range(passes):
        state = qlearning.init_learner(keys, tables, params, cfg)
        jax.block_until_ready(state.q)
        outs, ends = [], []
        t0 = time.perf_counter()
        for _ in range(cfg.num_chunks // per):
            state, out = qlearning.train_chunks(state, tables, params, agent, cfg, per)
            jax.block_until_ready(out.q)
            ends.append(time.perf_counter() - t0)
            outs.append(out if keep_q else out._replace(q=None))
        if best is None or ends[-1] < best[3][-1]:
            best = (state, outs, per, ends)
    return best


def step_pieces_ms(tables, num_envs: int, num_seeds: int, steps: int = 50) -> dict:
    """ms per batched step of the kernel's main pieces, each jitted alone at the run's shapes."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from multires_q.core import rng
    from multires_q.learning import learner

    num_states, num_actions = tables.neighbors.shape
    keys = rng.seed_keys(range(num_seeds))
    q = jnp.zeros((num_seeds, num_states, num_actions), jnp.float32)
    r = np.random.default_rng(0)
    s = jnp.asarray(r.integers(0, num_states, (num_seeds, num_envs)), jnp.int32)
    a = jnp.asarray(r.integers(0, num_actions, (num_seeds, num_envs)), jnp.int32)
    target = jnp.asarray(r.random((num_seeds, num_envs)), jnp.float32)
    valid = jnp.ones((num_seeds, num_envs), bool)

    # Each piece takes the loop index, so XLA cannot hoist it out of the timing loop.
    def words(i, k):
        return rng.next_step_words(jax.random.fold_in(k, i), num_envs)[1]

    def choose(i, q1, s1, bits):
        d = rng.draws_from_bits(bits + i.astype(jnp.uint32), num_actions, 100)
        return jax.vmap(learner.select_action, in_axes=(0, 0, 0, 0, None))(
            q1[(s1 + i) % num_states], d.explore_u, d.random_action, d.tie_bits,
            jnp.float32(0.1))

    def counts(i, s1, a1):
        return learner.pair_counts(((s1 + i) % num_states) * num_actions + a1,
                                     num_states * num_actions)

    def apply(i, q1, s1, a1, t1, v1):
        return learner.apply_td(q1, (s1 + i) % num_states, a1, t1, v1, jnp.float32(0.5))

    bits = jax.vmap(lambda k: rng.next_step_words(k, num_envs)[1])(keys)
    pieces = {"threefry words (rng.next_step_words)": (words, (keys,)),
              "epsilon-greedy choice (gather rows, random ties)": (choose, (q, s, bits)),
              "duplicate counts (learner.pair_counts)": (counts, (s, a)),
              "TD scatter-add with duplicate averaging (apply_td, counts included)": (
                  apply, (q, s, a, target, valid))}
    return {name: _best_ms(fn, args, steps) for name, (fn, args) in pieces.items()}


def _best_ms(fn, args, steps: int) -> float:
    """ms per step of `steps` vmapped calls of `fn(i, *args)` in one jitted loop, best of 3."""
    import jax
    import jax.numpy as jnp

    def loop(*args):
        def body(i, acc):
            res = jax.vmap(fn, in_axes=(None,) + (0,) * len(args))(i, *args)
            return acc + jnp.sum(res.astype(jnp.float32))  # keeps every step live
        return jax.lax.fori_loop(0, steps, body, jnp.float32(0))

    f = jax.jit(loop)
    jax.block_until_ready(f(*args))
    best = float("inf")
    for _ in range(3):  # the best of three: the machine is shared
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best / steps
