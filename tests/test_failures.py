"""The exact failure map of the test: by face, level, greedy or random step, and the step cap."""

import numpy as np
import pytest

from multires_q.discretization.grid import LEAVES_DOMAIN
from multires_q.learning import bounds, evaluate, failures, level_env

EPS = 0.3
OUT = LEAVES_DOMAIN


def chain_3d():
    """Three vertices along x of a 3 x 1 x 1 box (actions +-x, +-y, +-z): goal x = 2, starts
    x = 0, 1; every y or z step leaves the domain, so does -x from x = 0."""
    nb = np.array([[1, OUT, OUT, OUT, OUT, OUT], [2, 0, OUT, OUT, OUT, OUT],
                   [OUT, 1, OUT, OUT, OUT, OUT]], np.int32)
    goal = np.array([False, False, True])
    tables = level_env.make_tables(np.array([0.0, 0.5, 1.0]), goal, np.ones(3, bool), nb)
    return bounds.failure_model(evaluate.stack_hierarchy([tables], [], [])), ~goal


def test_a_3d_chain_fails_through_its_faces_and_at_the_cap_as_derived_by_hand():
    """Greedy +x is taken with a = 1 - eps + eps/6, each other action with r = eps/6. Two steps:
    start 0 reaches the goal w.p. a^2, start 1 w.p. a; 0 -> 1 -> 0 and 1 -> 0 -> 1 are alive at
    the cap (a r each); the -x face is hit from 0 at either step (r, and r^2 from start 1 via
    0); each of the four y/z faces from every visit, r (1 + a + 1 + r) over both starts."""
    model, start = chain_3d()
    a, r = 1 - EPS + EPS / 6, EPS / 6
    q = np.tile(np.eye(6)[0], (3, 1))
    fc = failures.failure_causes(model, start, EPS, 2, q=q)
    assert fc.success == pytest.approx((a * a + a) / 2, abs=1e-14)
    assert fc.cap == pytest.approx([a * r], abs=1e-14)
    np.testing.assert_allclose(fc.leave[0, :, 0], 0.0, atol=1e-15)  # greedy never leaves
    face = r * (2 + a + r) / 2
    np.testing.assert_allclose(fc.leave[0, :, 1], [0, (r + r * r) / 2] + [face] * 4, atol=1e-14)
    np.testing.assert_allclose(fc.start_failure, [1 - a * a, 1 - a], atol=1e-14)
    assert fc.success + fc.cap.sum() + fc.leave.sum() == pytest.approx(1.0, abs=1e-14)
    assert fc.success == pytest.approx(bounds.policy_success(model, q, start, EPS, 2), abs=1e-14)


def test_a_greedy_step_off_the_face_is_counted_as_greedy():
    """All actions tied: each is the greedy one w.p. (1 - eps)/6, so the first step from x = 0
    leaves through each of its five faces w.p. (1 - eps)/6 greedily, eps/6 at random."""
    model, start = chain_3d()
    fc = failures.failure_causes(model, np.array([True, False, False]), EPS, 1,
                                 q=np.zeros((3, 6)))
    np.testing.assert_allclose(fc.leave[0, 1:], [[(1 - EPS) / 6, EPS / 6]] * 5, atol=1e-15)
    assert fc.success == 0.0 and fc.cap == pytest.approx([1 / 6], abs=1e-15)


def test_the_steps_left_policy_of_the_best_success_reaches_it(toy):
    tables, _ = toy.box_level(5, 6, goal_row=4, goal_value=0.5)
    model = bounds.failure_model(evaluate.stack_hierarchy([tables], [], []))
    start = np.asarray(tables.start)
    acts = failures.best_actions(model, 0.05, 7)
    fc = failures.failure_causes(model, start, 0.05, 7, actions=acts)
    assert fc.success == pytest.approx(bounds.max_success(model, start, 0.05, 7), abs=1e-13)
    assert fc.success + fc.cap.sum() + fc.leave.sum() == pytest.approx(1.0, abs=1e-13)
    assert 1 - fc.start_failure.mean() == pytest.approx(fc.success, abs=1e-13)
