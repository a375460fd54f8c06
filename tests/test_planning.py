"""Tests of planning: Eq. 14/15 on hand tables, V/pi from the finest level, Q* in closed form."""

import numpy as np
import pytest

from multires_q.core.errors import ConfigError
from multires_q.learning import level_env, planning


def test_value_and_policy_are_eq14_max_and_eq15_argmax():
    q = np.array([[0.1, 0.5, -1.0, 0.0], [2.0, 0.0, 0.0, 3.0]], np.float32)
    v, pi = planning.value_and_policy(q)
    np.testing.assert_array_equal(np.asarray(v), [0.5, 3.0])
    np.testing.assert_array_equal(np.asarray(pi), [1, 3])


def test_assemble_value_policy_reads_each_point_from_its_own_level():
    coarse = np.array([[1.0, 0.0], [0.0, 2.0]], np.float32)
    fine = np.array([[0.0, 5.0], [7.0, 0.0], [0.0, 0.0]], np.float32)
    v, pi = planning.assemble_value_policy([coarse, fine], np.array([0, 1, 1, 0]), np.array([1, 0,
                                                                                             1, 0]))
    np.testing.assert_array_equal(np.asarray(v), [2.0, 5.0, 7.0, 1.0])
    np.testing.assert_array_equal(np.asarray(pi), [1, 1, 0, 0])


@pytest.mark.parametrize("penalty", [0.0, -0.3])
def test_optimal_q_is_the_closed_form_on_a_chain(penalty, toy):
    """Chain 0..L-1, c_l = i/(L-1), goal g = 1 at the right end: every step right earns
    Delta = 1/(L-1), so Q*(i, right) = Delta (1 - gamma^d) / (1 - gamma) with d = L-1-i."""
    length, gamma = 6, 0.9
    idx = np.arange(length)
    tables = toy.chain_level(length)
    params = level_env.EnvParams(goal=1.0, boundary_penalty=penalty, max_steps=100)
    q = planning.optimal_q(tables, params, gamma)
    delta, d = 1 / (length - 1), length - 1 - idx
    v = delta * (1 - gamma ** d) / (1 - gamma)
    np.testing.assert_allclose(q[:-1, 0], v[:-1], rtol=1e-6)  # c_l is stored as float32
    np.testing.assert_allclose(q[1:-1, 1], -delta + gamma * v[:-2], rtol=1e-6)
    assert q[0, 1] == penalty  # the step out of the domain: reward only, no bootstrap
    with pytest.raises(ConfigError, match="gamma"):
        planning.optimal_q(tables, level_env.EnvParams(goal=1.0, boundary_penalty=0.0,
                                                       max_steps=100), 1.0)


def test_a_goal_reward_adds_its_discounted_value_to_q_star_on_a_chain(toy):
    """Same chain with a reward b on the step onto the goal: Q*(i, right) gains gamma^(d-1) b."""
    length, gamma, b = 6, 0.9, 2.0
    idx = np.arange(length)
    tables = toy.chain_level(length)
    q = planning.optimal_q(tables, level_env.EnvParams(goal=1.0, boundary_penalty=0.0,
                                                       max_steps=100,
                                                       goal_reward=b), gamma)
    delta, d = 1 / (length - 1), length - 1 - idx
    v = delta * (1 - gamma ** d) / (1 - gamma) + gamma ** (d - 1.0) * b
    np.testing.assert_allclose(q[:-1, 0], v[:-1], rtol=1e-6)
