"""Tests of the Monte Carlo evaluator: exact outcomes of fixed policies, keys, pool, settings."""

import jax
import numpy as np
import pytest
from conftest import assert_near_exact

from multires_q.learning import bounds, evaluate, level_env

PARAMS = level_env.EnvParams(goal=1.0, boundary_penalty=0.0, max_steps=30)


def test_perfect_q_always_succeeds_and_adversarial_q_never_does(toy):
    tables, ij = toy.box_level(5, 6, goal_row=3)
    perfect = toy.toward(ij[:, 1], 3, len(ij))
    adversarial = toy.toward(ij[:, 1], 3, len(ij), reverse=True)
    # [2, 2, S, A] snapshot axes
    q = np.stack([np.stack([perfect, adversarial]), np.stack([adversarial, perfect])])
    rate = evaluate.success_rate(jax.random.key(0), tables, q, PARAMS, runs=200,
                                 random_action_prob=0.0)
    np.testing.assert_array_equal(np.asarray(rate), [[1.0, 0.0], [0.0, 1.0]])


def test_random_actions_and_random_ties_make_an_untrained_q_succeed_at_its_exact_rate(toy):
    """An all-tied (untrained) table and a perfect one under the 5 % random actions: each
    10,000-run rate lies within 4.5 standard errors of its exact success probability
    (`bounds.policy_success`, 0.349 and 0.986)."""
    tables, ij = toy.box_level(5, 6, goal_row=3)
    model = bounds.failure_model(evaluate.stack_hierarchy([tables], [], []))
    start = np.asarray(tables.start)
    runs = 10_000  # 4.5 standard errors = 0.021 at p = 0.349 (500 runs: 0.10)
    zero = np.zeros((len(ij), 4), np.float32)
    rate, steps = evaluate.success_rate(jax.random.key(1), tables, zero, PARAMS, runs=runs,
                                        return_steps=True)
    untrained = bounds.policy_success(model, zero, start, 0.05, PARAMS.max_steps)
    assert 0.1 < untrained < 0.9  # sometimes, not always: the check has power both ways
    assert_near_exact(rate, untrained, runs)
    assert float(steps) >= 1.0
    good = toy.toward(ij[:, 1], 3, len(ij))
    noisy = evaluate.success_rate(jax.random.key(1), tables, good, PARAMS, runs=runs)
    assert_near_exact(noisy, bounds.policy_success(model, good, start, 0.05, PARAMS.max_steps),
                      runs)


def test_step_cap_counts_as_failure():
    # Two non-goal vertices that swap forever under action 0; the goal is unreachable greedily.
    nb = np.array([[1, 2], [0, 2], [2, 2]], np.int32)
    tables = level_env.make_tables([0.0, 0.0, 1.0], [False, False, True], [True] * 3, nb)
    q = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 0.0]], np.float32)
    rate, steps = evaluate.success_rate(jax.random.key(2), tables, q, PARAMS._replace(max_steps=7),
                                        runs=50, random_action_prob=0.0, return_steps=True)
    assert float(rate) == 0.0 and float(steps) == 7.0


def test_bad_evaluation_settings_are_rejected(toy):
    tables, ij = toy.box_level(5, 6, goal_row=3)
    with pytest.raises(ValueError, match="runs"):
        evaluate.success_rate(jax.random.key(0), tables, np.zeros((len(ij), 4)), PARAMS, runs=0)
    with pytest.raises(ValueError, match="q must end"):
        evaluate.success_rate(jax.random.key(0), tables, np.zeros((3, 4)), PARAMS)


def test_batched_success_rate_of_a_seed_does_not_depend_on_the_other_seeds(toy):
    tables, ij = toy.box_level(5, 6, goal_row=3)
    zero = np.zeros((len(ij), 4), np.float32)
    q = np.stack([np.stack([zero, toy.toward(ij[:, 1], 3, len(ij))])] * 3)  # [seeds=3, R=2, S, A]
    keys = jax.random.split(jax.random.key(7), 3)
    both = evaluate.success_rate(keys, tables, q, PARAMS, runs=100)
    alone = evaluate.success_rate(keys[2:], tables, q[2:], PARAMS, runs=100)
    assert both.shape == (3, 2)
    np.testing.assert_array_equal(np.asarray(both)[2:], np.asarray(alone))
    assert not np.array_equal(np.asarray(both)[0], np.asarray(both)[1])  # other keys, other runs


def test_results_do_not_depend_on_the_pool_size(toy):
    tables, ij = toy.box_level(5, 6, goal_row=3)
    q = np.stack([np.zeros((len(ij), 4), np.float32), toy.toward(ij[:, 1], 3, len(ij))])
    big = evaluate.success_rate(jax.random.key(8), tables, q, PARAMS, runs=64, return_steps=True)
    small = evaluate.success_rate(jax.random.key(8), tables, q, PARAMS, runs=64, return_steps=True,
                                  pool=7)
    for x, y in zip(big, small, strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
