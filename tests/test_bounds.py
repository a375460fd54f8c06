"""Exact limits under the test: epsilon-soft policy iteration, best success, exact success."""

import jax
import numpy as np
import pytest
from conftest import assert_near_exact

from multires_q.learning import bounds, evaluate, level_env, planning

EPS = 0.05


def test_soft_policy_iteration_on_a_three_vertex_chain_has_the_closed_form_answer(toy):
    """Chain 0-1-2, goal 2, c_l = i/2, g = 1: each step right earns u = 1/2, left -u; the
    left end is a boundary (penalty p, terminal). With the greedy action 'right' taken with
    probability a = 1 - eps/2 (b = eps/2 goes left):
      V1 = a u + b (-u + gamma V0),  V0 = a (u + gamma V1) + b p,
    so V0 = (a u + a gamma (a - b) u + b p) / (1 - a b gamma^2)."""
    gamma, p, eps = 0.9, -0.3, 0.2
    tables = toy.chain_level(3)
    params = level_env.EnvParams(goal=1.0, boundary_penalty=p, max_steps=10)
    q = bounds.soft_optimal_q(tables, params, gamma, eps)
    u, a, b = 0.5, 1 - eps / 2, eps / 2
    v0 = (a * u + a * gamma * (a - b) * u + b * p) / (1 - a * b * gamma**2)
    v1 = a * u + b * (-u + gamma * v0)
    np.testing.assert_allclose(q[0], [u + gamma * v1, p], rtol=1e-10)
    np.testing.assert_allclose(q[1], [u, -u + gamma * v0], rtol=1e-10)


def test_soft_policy_iteration_with_epsilon_zero_is_value_iteration(toy):
    tables, _ = toy.box_level(5, 6, goal_row=3, goal_value=0.5)
    params = level_env.EnvParams(goal=0.5, boundary_penalty=-0.1, max_steps=12)
    np.testing.assert_allclose(bounds.soft_optimal_q(tables, params, 0.9, 0.0),
                               planning.optimal_q(tables, params, 0.9), atol=1e-11)


def test_the_epsilon_soft_policy_keeps_off_the_cliff_that_q_star_walks_along(toy):
    """Cliff walking: a 6 x 3 strip whose row y = 0 runs along a deadly edge (y - 1 leaves the
    domain) and whose goal is the far end of row 0. Q* walks row 0 (no detour); the best
    epsilon-soft policy, with a large fall penalty, steps up to row 1 (the only row with no
    edge beside it), walks it and steps down at the end."""
    ij, nb = toy.grid_neighbors(6, 3)
    goal = (ij[:, 0] == 5) & (ij[:, 1] == 0)
    cl = ij[:, 0] / 5.0
    tables = level_env.make_tables(cl, goal, np.ones(18, bool), nb)
    params = level_env.EnvParams(goal=1.0, boundary_penalty=-5.0, max_steps=30)
    row0 = np.flatnonzero((ij[:, 1] == 0) & (ij[:, 0] > 0) & (ij[:, 0] < 3))  # 3+ steps to go
    right, up = 0, 2
    q_star = planning.optimal_q(tables, params, 0.9)
    soft = bounds.soft_optimal_q(tables, params, 0.9, 0.5)
    assert np.all(q_star[row0].argmax(1) == right)
    assert np.all(soft[row0].argmax(1) == up)


def test_best_success_is_reproduced_by_the_monte_carlo_test_within_4p5_standard_errors(toy):
    """On a chain the best policy is 'always right' at every step count, so the value
    iteration's probability is that table's success, which the 10,000-run test must hit
    (within 4.5 standard errors, `conftest.MC_STANDARD_ERRORS`)."""
    tables = toy.chain_level(12)
    params = level_env.EnvParams(goal=1.0, boundary_penalty=0.0, max_steps=13)
    eps = 0.6  # many failures (left end, step cap), so the check has power
    model = bounds.failure_model(evaluate.stack_hierarchy([tables], [], []))
    best = bounds.max_success(model, np.asarray(tables.start), eps, 13)
    right = np.tile(np.array([[1.0, 0.0]], np.float32), (12, 1))
    assert bounds.policy_success(model, right, np.asarray(tables.start), eps, 13) == \
        pytest.approx(best, abs=1e-12)
    rate = float(evaluate.success_rate(jax.random.key(5), tables, right, params, runs=10_000,
                                       random_action_prob=eps))
    assert 0.3 < best < 0.95
    assert_near_exact(rate, best, 10_000)


def test_exact_success_of_a_table_matches_the_monte_carlo_test_on_a_box(toy):
    """Ties split uniformly, the random action over all A, -2 steps fail, the cap fails; the
    10,000-run rate lies within 4.5 standard errors of the exact value."""
    tables, ij = toy.box_level(5, 6, goal_row=4, goal_value=0.5)
    params = level_env.EnvParams(goal=0.5, boundary_penalty=0.0, max_steps=6)
    model = bounds.failure_model(evaluate.stack_hierarchy([tables], [], []))
    start = np.asarray(tables.start)
    eps = 0.3
    for q in (toy.toward(ij[:, 1], 4, 30), np.zeros((30, 4), np.float32)):  # greedy, all tied
        exact = bounds.policy_success(model, q, start, eps, 6)
        rate = float(evaluate.success_rate(jax.random.key(1), tables, q, params, runs=10_000,
                                           random_action_prob=eps))
        assert_near_exact(rate, exact, 10_000)
        assert exact <= bounds.max_success(model, start, eps, 6) + 1e-12


def test_best_success_bounds_every_table_and_is_one_without_random_actions(toy):
    tables, ij = toy.box_level(5, 6, goal_row=4, goal_value=0.5)
    model = bounds.failure_model(evaluate.stack_hierarchy([tables], [], []))
    start = np.asarray(tables.start)
    params = level_env.EnvParams(goal=0.5, boundary_penalty=-1.0, max_steps=8)
    assert bounds.max_success(model, start, 0.0, 4) == 1.0  # 4 steps reach row 4 from row 0
    assert bounds.max_success(model, start, 0.0, 3) == pytest.approx(20 / 25)  # row 0 cannot
    best = bounds.max_success(model, start, EPS, 8)
    for q in (planning.optimal_q(tables, params, 0.9),
              bounds.soft_optimal_q(tables, params, 0.9, EPS)):
        assert bounds.policy_success(model, q.astype(np.float32), start, EPS, 8) <= best + 1e-12
