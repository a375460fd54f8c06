"""What each learner can reach under the paper's test, computed exactly.

Three references for the Monte Carlo test (random start, greedy with `random_action_prob`
uniformly random actions, failure at a boundary or the step cap; `multires_q.learning.evaluate`):

- **Q-learning's** limit is Q* (`planning.optimal_q`, measured by `multires_q.drivers.ceiling`).
- **The on-policy learners'** (sarsa, expected_sarsa) limit is the best epsilon-soft policy:
  the fixed point of Q(s, a) = r + gamma sum_a' pi(a'|s') Q(s', a') with pi epsilon-greedy
  in Q itself at the evaluation's epsilon (random action uniform over all A, the greedy one
  included). `soft_optimal_q` finds it by policy iteration over epsilon-greedy policies.
  Unlike Q*, it prices in the random actions, so it keeps off an edge that Q* walks along.
- **Any policy's** limit: the test is itself a finite-horizon MDP on (level, vertex, steps
  left), with success = reaching a pseudo-goal of the finest level. `max_success` maximises
  that probability by value iteration over the step count (the step cap makes the horizon
  finite, so the best policy may depend on the steps left). No learned table can beat it.

`policy_success` gives the exact success probability of a table under the same test (its
stationary greedy policy, argmax ties split uniformly as `learner.greedy_action` breaks
them), so the Monte Carlo numbers can be checked against it. Levels and the composite agent
share one model: `failure_model` of an `evaluate.Hierarchy` (one level: a hierarchy of one).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from multires_q.core.errors import ConfigError
from multires_q.discretization.grid import LEAVES_DOMAIN, LEAVES_REGION
from multires_q.learning import planning
from multires_q.learning.evaluate import Hierarchy
from multires_q.learning.level_env import EnvParams, LevelTables


def soft_optimal_q(tables: LevelTables, params: EnvParams, gamma: float, epsilon: float, *,
                   tol: float = 1e-12, max_iter: int = 100_000) -> np.ndarray:
    """The best epsilon-soft table of one level, by policy iteration (float64).

    Evaluation: Q_pi(s, a) = r + gamma V_pi(s') where the step bootstraps (as Q* does:
    `planning.level_model`), V_pi(s) = (1 - eps) Q_pi(s, pi(s)) + eps mean_a Q_pi(s, a),
    iterated to `tol`. Improvement: pi(s) = argmax_a Q_pi(s, a), keeping the old action
    where it is still within `tol` of the best (so ties cannot cycle). Stops when pi is
    stable: Q_pi is then the fixed point of sarsa and expected sarsa at epsilon.
    epsilon = 0 gives Q*.

    Returns:
      float64[S, A].
    """
    if not 0 <= gamma < 1:
        raise ConfigError(f"gamma must lie in [0, 1), got {gamma}")
    if not 0 <= epsilon <= 1:
        raise ConfigError(f"epsilon must lie in [0, 1], got {epsilon}")
    reward, nxt, bootstrap = planning.level_model(tables, params)
    rows = np.arange(reward.shape[0])
    policy = np.argmax(reward, axis=1)
    q = np.where(bootstrap, 0.0, reward)
    sweeps = 0
    while True:
        while True:  # policy evaluation
            v = (1 - epsilon) * q[rows, policy] + epsilon * q.mean(axis=1)
            new = reward + gamma * np.where(bootstrap, v[nxt], 0.0)
            sweeps += 1
            if np.max(np.abs(new - q), initial=0.0) <= tol:
                q = new
                break
            if sweeps >= max_iter:
                raise FloatingPointError(f"policy iteration did not converge in {max_iter} sweeps")
            q = new
        best = np.argmax(q, axis=1)
        keep = q[rows, policy] >= q[rows, best] - tol
        improved = np.where(keep, policy, best)
        if np.array_equal(improved, policy):
            return q
        policy = improved


class FailureModel(NamedTuple):
    """The Monte Carlo test as a Markov chain on X = M * S_max (level, vertex) states."""

    next_state: np.ndarray  # int64[X, A] state after the step (meaningless where it ended)
    success: np.ndarray  # bool[X, A] the step reaches a pseudo-goal of the finest level
    fail: np.ndarray  # bool[X, A] the step leaves the domain (or level 1's region)
    size: int  # S_max, vertices per level in the flat index level * S_max + vertex


def failure_model(h: Hierarchy) -> FailureModel:
    """Every (level, vertex, action) outcome of `evaluate.run_step`'s rules, in NumPy."""
    nb, goal = np.asarray(h.neighbors), np.asarray(h.goal, bool)
    up, down = np.asarray(h.up), np.asarray(h.down)
    num_levels, size, num_actions = nb.shape
    level = np.repeat(np.arange(num_levels), size)[:, None].repeat(num_actions, 1)
    vertex = np.tile(np.arange(size), num_levels)[:, None].repeat(num_actions, 1)
    target = nb.reshape(-1, num_actions)
    descend = (target == LEAVES_REGION) & (level > 0)
    fail = (target == LEAVES_DOMAIN) | ((target == LEAVES_REGION) & (level == 0))
    vertex = np.where(target >= 0, target, np.where(descend, down[level, vertex], vertex))
    level = np.where(descend, level - 1, level)
    for _ in range(num_levels - 1):  # promotion chains, as in evaluate.run_step
        promote = ~fail & (level < num_levels - 1) & goal[level, vertex]
        vertex = np.where(promote, up[level, vertex], vertex)
        level = np.where(promote, level + 1, level)
    success = ~fail & (level == num_levels - 1) & goal[level, vertex]
    return FailureModel(level * size + vertex, success, fail, size)


def _starts(start: np.ndarray) -> np.ndarray:
    """Flat indices of the runs' uniformly random start vertices (level 1)."""
    idx = np.flatnonzero(np.asarray(start, bool))
    if idx.size == 0:
        raise ConfigError("start holds no vertex")
    return idx


def max_success(model: FailureModel, start: np.ndarray, epsilon: float, cap: int) -> float:
    """The highest success probability any policy has under the test (value iteration).

    V_0 = 0; V_k(x) = max_a (1 - eps) W_k(x, a) + eps mean_b W_k(x, b) with W_k(x, a) = 1 on
    success, 0 on failure, V_{k-1}(x') otherwise; the answer is the mean of V_cap over the
    start vertices (a step that reaches the goal counts even as the cap's last step).

    Args:
      model: the test's chain; start: bool[S] level 1's start vertices; cap: the step cap.
    """
    v = np.zeros(model.next_state.shape[0])
    for _ in range(int(cap)):
        w = np.where(model.success, 1.0, np.where(model.fail, 0.0, v[model.next_state]))
        new = (1 - epsilon) * w.max(axis=1) + epsilon * w.mean(axis=1)
        if np.array_equal(new, v):  # a fixed point: every later sweep returns it again
            break
        v = new
    return float(v[_starts(start)].mean())


def greedy_probabilities(q: np.ndarray, epsilon: float) -> np.ndarray:
    """pi(a | x) of the test's policy on q [X, A]: (1 - eps) over argmax ties + eps / A."""
    q = np.asarray(q, np.float64)
    best = q == q.max(axis=1, keepdims=True)
    return (1 - epsilon) * best / best.sum(axis=1, keepdims=True) + epsilon / q.shape[1]


def policy_success(model: FailureModel, q: np.ndarray, start: np.ndarray, epsilon: float,
                   cap: int) -> float:
    """The exact success probability of table q [M, S_max, A] (or [S, A]) under the test.

    Args:
      model: the test's chain; q: the table; start: bool[S] level 1's start vertices;
      cap: the step cap.
    """
    q = np.asarray(q).reshape(model.next_state.shape)
    pi = greedy_probabilities(q, epsilon)
    v = np.zeros(model.next_state.shape[0])
    for _ in range(int(cap)):
        w = np.where(model.success, 1.0, np.where(model.fail, 0.0, v[model.next_state]))
        v = np.sum(pi * w, axis=1)
    return float(v[_starts(start)].mean())
