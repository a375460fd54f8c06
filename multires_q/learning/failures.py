"""Where the test's runs fail, exactly: by face, level, random or greedy step, or the step cap.

The Monte Carlo test (`multires_q.learning.evaluate`) as the chain of `bounds.failure_model`:
the probability d_t(x) that a run is alive at (level, vertex) x after t steps is pushed
forward through the test's policy, pi(a | x) = (1 - eps) share_x(a) + eps / A (share: the
greedy action, argmax ties split uniformly). A failing pair (x, a) leaves through the face of
action a (row 2i is +h_i e_i: axis i's upper face; row 2i + 1 its lower one), on x's level;
its mass d_t(x) pi(a | x) is split into the greedy part (1 - eps) share_x(a) and the random
part eps / A. What is alive after the cap's last step failed at the cap (by its level). The
causes sum to 1 - success, and success equals `bounds.policy_success`.

`best_actions` gives the steps-left policy behind `bounds.max_success`, so the failures of the
best any policy can do are mapped the same way.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from multires_q.core.errors import ConfigError
from multires_q.learning import bounds
from multires_q.learning.bounds import FailureModel


class FailureCauses(NamedTuple):
    """A policy's failure probability under the test, split by cause (float64)."""

    leave: np.ndarray  # [M, A, 2] leaving through action a's face on level j: [greedy, random]
    cap: np.ndarray  # [M] alive after the step cap, by the level it is on
    success: float  # reaches a pseudo-goal of the finest level
    start_failure: np.ndarray  # [n_start] failure probability of each start vertex
    starts: np.ndarray  # int64[n_start] the start vertices (level 1), in that order


def best_actions(model: FailureModel, epsilon: float, cap: int) -> np.ndarray:
    """int[cap, X] the best action with k + 1 steps left (`bounds.max_success`'s argmax).

    Ties go to the lowest action: any of them reaches the same success probability.
    """
    x = model.next_state.shape[0]
    v = np.zeros(x)
    out = np.empty((int(cap), x), np.int8 if model.next_state.shape[1] < 128 else np.int64)
    for k in range(int(cap)):
        w = np.where(model.success, 1.0, np.where(model.fail, 0.0, v[model.next_state]))
        out[k] = w.argmax(axis=1)
        v = (1 - epsilon) * w.max(axis=1) + epsilon * w.mean(axis=1)
    return out


def _shares(q: np.ndarray | None, actions: np.ndarray | None, k: int, shape) -> np.ndarray:
    """share_x(a) [X, A] with k + 1 steps left: argmax ties of q, or the k-th best action."""
    if q is not None:
        return bounds.greedy_probabilities(q, 0.0)
    share = np.zeros(shape)
    share[np.arange(shape[0]), actions[k]] = 1.0
    return share


def failure_causes(model: FailureModel, start: np.ndarray, epsilon: float, cap: int, *,
                   q: np.ndarray | None = None, actions: np.ndarray | None = None
                   ) -> FailureCauses:
    """The failure map of table q [M, S_max, A] (stationary) or of `best_actions`' policy.

    Args:
      model: the test's chain; start: bool[S] level 1's start vertices; cap: the step cap;
      q: a table (greedy, ties uniform), or actions: int[cap, X] by steps left.
    """
    if (q is None) == (actions is None):
        raise ConfigError("failure_causes: give exactly one of q and actions")
    shape = model.next_state.shape
    num_actions = shape[1]
    if q is not None:
        q = np.asarray(q).reshape(shape)
    starts = np.flatnonzero(np.asarray(start, bool))
    d = np.zeros(shape[0])
    d[starts] = 1.0 / starts.size
    greedy, random, success = np.zeros(shape), np.zeros(shape), 0.0
    ends = model.fail | model.success
    share = _shares(q, None, 0, shape) if q is not None else None
    for t in range(int(cap)):
        if q is None:
            share = _shares(None, actions, int(cap) - 1 - t, shape)
        flow = d[:, None] * ((1 - epsilon) * share + epsilon / num_actions)
        greedy += np.where(model.fail, d[:, None] * (1 - epsilon) * share, 0.0)
        random += np.where(model.fail, d[:, None] * epsilon / num_actions, 0.0)
        success += float(flow[model.success].sum())
        d = np.bincount(model.next_state[~ends], weights=flow[~ends], minlength=shape[0])
    levels = shape[0] // model.size
    leave = np.stack([greedy, random], -1).reshape(levels, model.size, num_actions, 2).sum(1)
    return FailureCauses(leave, d.reshape(levels, model.size).sum(1), success,
                         _start_failure(model, start, epsilon, cap, q, actions), starts)


def _start_failure(model: FailureModel, start: np.ndarray, epsilon: float, cap: int,
                   q: np.ndarray | None, actions: np.ndarray | None) -> np.ndarray:
    """1 - the success probability of each start vertex (backward, as `policy_success`)."""
    v = np.zeros(model.next_state.shape[0])
    fixed = None if q is None else _shares(q, None, 0, model.next_state.shape)
    for k in range(int(cap)):
        w = np.where(model.success, 1.0, np.where(model.fail, 0.0, v[model.next_state]))
        share = fixed if q is not None else _shares(None, actions, k, w.shape)
        v = np.sum(((1 - epsilon) * share + epsilon / w.shape[1]) * w, axis=1)
    return 1.0 - v[np.flatnonzero(np.asarray(start, bool))]
