"""Loop kernels: the fast paths give the same bits as the batched thunk graphs.

`multires_q.xla.kernels` lets XLA:CPU compile a small while loop into one native kernel; the
learner then runs one seed per call and the Monte Carlo test one run after another. These
tests check each fast path against the path it replaces, in this process (thunk graphs)
and, for the kernels themselves, in a child process with loop kernels on.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from multires_q.drivers import training
from multires_q.learning import evaluate, level_env, qlearning

ROOT = Path(__file__).resolve().parents[1]
PARAMS = level_env.EnvParams(goal=1.0, boundary_penalty=0.0, max_steps=30)


def _engine_args(tables, q, key, runs, cap=30, eps=0.05):
    """`pool_rates`/`serial_rates` arguments for q [B, M, S, A] on a one-level hierarchy."""
    keys = jax.random.split(key, q.shape[0])
    return (keys, jnp.asarray(q), evaluate.stack_hierarchy([tables], [], []), tables,
            jnp.int32(cap),
            jnp.float32(eps), runs)


def test_the_serial_engine_returns_the_pool_engines_bits(toy):
    tables, ij = toy.box_level(6, 7, goal_row=4)
    rng = np.random.default_rng(0)
    q = rng.random((3, 1, len(ij), 4)).astype(np.float32)
    q[1, 0] = toy.toward(ij[:, 1], 4, len(ij))
    args = _engine_args(tables, q, jax.random.key(3), runs=64)
    pool = evaluate.pool_rates(*args, pool=16)
    serial = evaluate.serial_rates(*args)
    for a, b in zip(pool, serial, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert 0.0 < float(pool[0][0]) < 1.0 and float(pool[0][1]) > float(pool[0][0])


def test_the_serial_engine_returns_the_pool_bits_through_a_hierarchy(toy):
    # Two levels on the same box: pseudo-goals of level 0 promote to the same vertex of level 1.
    coarse, ij = toy.box_level(5, 6, goal_row=2)
    fine, _ = toy.box_level(5, 6, goal_row=4)
    ident = np.arange(len(ij), dtype=np.int32)
    h = evaluate.stack_hierarchy([coarse, fine], [ident], [ident])
    q = np.random.default_rng(1).random((2, 2, len(ij), 4)).astype(np.float32)
    args = (jax.random.split(jax.random.key(5), 2), jnp.asarray(q), h, coarse, jnp.int32(60),
            jnp.float32(0.05), 50)
    for a, b in zip(evaluate.pool_rates(*args, pool=8), evaluate.serial_rates(*args), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def _learner(algorithm="q_learning"):
    return qlearning.LearnerConfig(num_envs=1, episodes=40, record_every=20, q_dtype="float32",
                                   algorithm=algorithm)


@pytest.mark.parametrize("algorithm", ["q_learning", "double_q"])
def test_one_seed_per_call_gives_the_batched_bits(toy, paper_agent, monkeypatch, algorithm):
    tables, _ = toy.box_level(5, 6, goal_row=3)
    params, cfg = level_env.EnvParams(goal=0.5, boundary_penalty=0.0,
                                      max_steps=20), _learner(algorithm)
    monkeypatch.setattr(training, "per_seed_calls", lambda cfg: False)
    batched = training.train_level([0, 4, 9], tables, params, paper_agent, cfg)
    monkeypatch.setattr(training, "per_seed_calls", lambda cfg: True)
    split = training.train_level([0, 4, 9], tables, params, paper_agent, cfg)
    np.testing.assert_array_equal(split.q, batched.q)
    for a, b in zip(split.stats, batched.stats, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(np.asarray(qlearning.policy_q(split.state)),
                                  np.asarray(qlearning.policy_q(batched.state)))


def test_padded_levels_learn_and_test_exactly_as_unpadded(toy, paper_agent):
    tables, ij = toy.box_level(5, 6, goal_row=3)
    params, cfg = level_env.EnvParams(goal=0.5, boundary_penalty=0.0, max_steps=20), _learner()
    keys = jax.random.split(jax.random.key(2), 2)
    q_init = np.full((len(ij), 4), 1e-7, np.float32)
    plain, padded = (training.train_and_evaluate(
        tables, params, paper_agent, cfg, training.EvalSettings(runs=40, random_action_prob=0.05),
        train_keys=keys, eval_keys=keys, q_init=q_init, pad_states=pad) for pad in (None, 77))
    for name, value in plain.arrays().items():
        if name in ("learn_s", "eval_s"):
            continue
        np.testing.assert_array_equal(padded.arrays()[name], value, err_msg=name)
    assert padded.q_final.shape == (2, len(ij), 4)
    assert training.shared_size([187, 891, 8421, 100_651]) == 8421
    assert training.shared_size([10**6]) is None


CHILD = textwrap.dedent("""
    import json, sys
    from multires_q.xla import kernels
    kernels.enable_loop_kernels()
    sys.path.insert(0, sys.argv[1] + "/tests")
    import test_kernels
    print(json.dumps(test_kernels.fingerprints()))
""")


def fingerprints() -> dict:
    """Digests of a few learners and tests, and whether each program compiled into a kernel."""
    from conftest import box_level, toward

    from multires_q.settings import adapter, schema
    from multires_q.xla import kernels

    agent = adapter.learner_settings(schema.Config()).agent
    tables, ij = box_level(6, 7, goal_row=4)
    env_params = level_env.EnvParams(goal=0.5, boundary_penalty=0.0, max_steps=25)
    out = {"loop_kernels": kernels.loop_kernels()}
    for algorithm in ("q_learning", "sarsa", "expected_sarsa", "double_q"):
        cfg = _learner(algorithm)
        state = qlearning.init_learner([3], tables, env_params, cfg)
        compiled = qlearning.train_chunks.lower(state, tables, env_params, agent, cfg, 2).compile()
        _, chunk = qlearning.train_chunks(state, tables, env_params, agent, cfg, 2)
        out[algorithm] = [kernels.is_loop_kernel(compiled),
                          hashlib.sha256(np.asarray(chunk.q).tobytes()).hexdigest()]
    q = np.stack([toward(ij[:, 1], 4, len(ij)), np.zeros((len(ij), 4), np.float32)])[:, None]
    args = _engine_args(tables, q, jax.random.key(4), runs=100)
    compiled = evaluate.serial_rates.lower(*args).compile()
    for name, rates in (("serial_rates", evaluate.serial_rates(*args)),
                        ("pool_rates", evaluate.pool_rates(*args, pool=32))):  # never a kernel
        out[name] = [kernels.is_loop_kernel(compiled), hashlib.sha256(
            b"".join(np.asarray(x).tobytes() for x in rates)).hexdigest()]
    return out


@pytest.mark.slow
def test_loop_kernels_compile_the_learner_and_the_test_into_kernels_with_the_same_bits():
    """In a child with loop kernels on: every one-seed learner and the serial test is one
    kernel, and each gives the digest this process (thunk graphs) gets."""
    proc = subprocess.run([sys.executable, "-c", CHILD, str(ROOT)], capture_output=True,
                          text=True, timeout=300, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr[-3000:]
    child = json.loads(proc.stdout.strip().splitlines()[-1])
    here = fingerprints()
    assert child["loop_kernels"] is True and here["loop_kernels"] is False
    for name in (*training.KERNEL_EXACT_ALGORITHMS, "expected_sarsa"):
        assert child[name][0] is True, f"{name} is not a loop kernel with loop kernels on"
        assert here[name][0] is False, f"{name} is a loop kernel without loop kernels"
        if name in training.KERNEL_EXACT_ALGORITHMS:
            assert child[name][1] == here[name][1], f"{name}: other bits in a loop kernel"
    assert child["serial_rates"][0] is True
    assert child["serial_rates"][1] == here["pool_rates"][1]  # the kernel test = the pool's
    # expected_sarsa's kernel rounded differently (before the step carried its targets,
    # 985b5e2, this very case): not pinned either way, it stays batched.
    cfg = _learner("expected_sarsa")
    assert not training.per_seed_calls(cfg)


def test_enabling_loop_kernels_after_the_backend_started_changes_nothing(monkeypatch):
    from multires_q.xla import kernels

    jax.devices()  # the backend is up: XLA_FLAGS has been read
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    assert kernels.enable_loop_kernels() is False
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_extra_options=foo=1")
    assert kernels.enable_loop_kernels() is False  # a user's own extra options are kept
