"""Tests of the Monte Carlo evaluation, the composite multiresolution agent, V/pi and seed bands."""

import jax

jax.config.update("jax_enable_x64", True)  # as the package does; dtypes below stay explicit

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from multires_q import env as E  # noqa: E402
from multires_q import evaluate as EV  # noqa: E402
from multires_q.errors import ConfigError  # noqa: E402

UP, DOWN = 2, 3  # actions +h_2, -h_2 (second axis)


def grid_neighbors(nx, ny, y_exit=E.LEAVES_DOMAIN):
    """Box neighbours; leaving along x leaves the domain, leaving along y gives `y_exit`."""
    ij = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij"), -1).reshape(-1, 2)
    nb = np.empty((nx * ny, 4), np.int32)
    for axis in range(2):
        for k, sign in enumerate((1, -1)):
            t = ij.copy()
            t[:, axis] += sign
            inside = (t[:, 0] >= 0) & (t[:, 0] < nx) & (t[:, 1] >= 0) & (t[:, 1] < ny)
            exit_code = E.LEAVES_DOMAIN if axis == 0 else y_exit
            nb[:, 2 * axis + k] = np.where(inside, t[:, 0] * ny + t[:, 1], exit_code)
    return ij, nb


def toward(ij_y, goal_y, num_states, reverse=False):
    """A Q table preferring the action toward (or, reversed, away from) the goal row."""
    q = np.zeros((num_states, 4), np.float32)
    below = ij_y < goal_y
    if reverse:
        below = ~below
    q[below, UP] = 1.0
    q[~below, DOWN] = 1.0
    return q


def box_level(nx=5, ny=6, goal_row=3):
    ij, nb = grid_neighbors(nx, ny)
    tables = E.make_tables(ij[:, 1] / goal_row, ij[:, 1] == goal_row, np.ones(len(ij), bool), nb)
    return tables, ij


PARAMS = E.EnvParams(goal=1.0, max_steps=30)


def test_perfect_q_always_succeeds_and_adversarial_q_never_does():
    tables, ij = box_level()
    perfect = toward(ij[:, 1], 3, len(ij))
    adversarial = toward(ij[:, 1], 3, len(ij), reverse=True)
    # [2, 2, S, A] snapshot axes
    q = np.stack([np.stack([perfect, adversarial]), np.stack([adversarial, perfect])])
    rate = EV.success_rate(jax.random.key(0), tables, q, PARAMS, runs=200, random_action_prob=0.0)
    np.testing.assert_array_equal(np.asarray(rate), [[1.0, 0.0], [0.0, 1.0]])


def test_random_actions_and_random_ties_make_an_untrained_q_succeed_sometimes():
    tables, ij = box_level()
    rate, steps = EV.success_rate(jax.random.key(1), tables, np.zeros((len(ij), 4), np.float32),
                                  PARAMS, runs=500, return_steps=True)
    assert 0.1 < float(rate) < 0.9 and float(steps) >= 1.0
    good = toward(ij[:, 1], 3, len(ij))
    noisy = EV.success_rate(jax.random.key(1), tables, good, PARAMS, runs=500)
    assert 0.8 < float(noisy) <= 1.0


def test_step_cap_counts_as_failure():
    # Two non-goal vertices that swap forever under action 0; the goal is unreachable greedily.
    nb = np.array([[1, 2], [0, 2], [2, 2]], np.int32)
    tables = E.make_tables([0.0, 0.0, 1.0], [False, False, True], [True] * 3, nb)
    q = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 0.0]], np.float32)
    rate, steps = EV.success_rate(jax.random.key(2), tables, q, PARAMS._replace(max_steps=7),
                                  runs=50, random_action_prob=0.0, return_steps=True)
    assert float(rate) == 0.0 and float(steps) == 7.0


def two_level_hierarchy(fine_goal_y=2.5):
    """Level 0: 5 x 5, spacing 1, goal row y = 2. Level 1: x in [0, 4], y in [1, 3], spacing 0.5."""
    ij0, nb0 = grid_neighbors(5, 5)
    level0 = E.make_tables(ij0[:, 1] / 2.0, ij0[:, 1] == 2, np.ones(25, bool), nb0)
    ij1, nb1 = grid_neighbors(9, 5, y_exit=E.LEAVES_REGION)  # leaving along y leaves the region
    y1 = 1.0 + 0.5 * ij1[:, 1]
    goal1 = np.isclose(y1, fine_goal_y) | np.isclose(y1, 2.5)
    level1 = E.make_tables(y1 / 2.5, goal1, np.ones(45, bool), nb1)
    # up: coarse (ix, iy) -> fine (2 ix, 2 (iy - 1)); only read at coarse pseudo-goals.
    up0 = np.where((ij0[:, 1] >= 1) & (ij0[:, 1] <= 3), 2 * ij0[:, 0] * 5 + 2 * (ij0[:, 1] - 1), 0)
    # down: fine vertex -> nearest coarse vertex.
    down1 = np.rint(0.5 * ij1[:, 0]).astype(int) * 5 + np.rint(y1).astype(int)
    return (level0, level1), (ij0, ij1), up0, down1, y1


def test_composite_agent_climbs_to_the_finest_goal_with_perfect_policies():
    levels, (ij0, ij1), up0, down1, y1 = two_level_hierarchy()
    qs = [toward(ij0[:, 1], 2, 25), toward(y1, 2.5, 45)]
    params = [E.EnvParams(max_steps=10), E.EnvParams(max_steps=10)]
    rate, steps = EV.composite_success(jax.random.key(3), levels, qs, [up0], [down1], params,
                                       runs=200, random_action_prob=0.0, return_steps=True)
    assert float(rate) == 1.0
    # From a start |dy| coarse steps from y = 2, then one fine step to y = 2.5: mean < 2 + 1.
    assert 2.0 <= float(steps) < 3.0


def test_composite_agent_leaving_a_fine_region_drops_to_the_coarse_level_and_can_fail():
    levels, (ij0, ij1), up0, down1, y1 = two_level_hierarchy()
    qs = [toward(ij0[:, 1], 2, 25), toward(y1, 2.5, 45, reverse=True)]  # fine policy walks away
    params = [E.EnvParams(max_steps=10), E.EnvParams(max_steps=15)]
    rate, steps = EV.composite_success(jax.random.key(4), levels, qs, [up0], [down1], params,
                                       runs=100, random_action_prob=0.0, return_steps=True)
    # It bounces between levels (down at the region edge, up at the coarse goal) until the
    # summed cap; it never leaves the domain because the coarse policy is perfect.
    assert float(rate) == 0.0 and float(steps) == 25.0


def test_composite_agent_chains_up_when_the_promoted_vertex_is_already_a_fine_goal():
    levels, (ij0, ij1), up0, down1, y1 = two_level_hierarchy(fine_goal_y=2.0)
    qs = [toward(ij0[:, 1], 2, 25), toward(y1, 2.5, 45, reverse=True)]  # fine policy is bad
    rate = EV.composite_success(jax.random.key(5), levels, qs,
                                [up0], [down1], E.EnvParams(max_steps=20), runs=100,
                                random_action_prob=0.0)
    assert float(rate) == 1.0


def test_composite_agent_batches_over_seed_axes():
    levels, (ij0, ij1), up0, down1, y1 = two_level_hierarchy()
    good = [toward(ij0[:, 1], 2, 25), toward(y1, 2.5, 45)]
    bad = [toward(ij0[:, 1], 2, 25, reverse=True), toward(y1, 2.5, 45)]
    qs = [np.stack([good[j], bad[j], good[j]]) for j in range(2)]  # [seeds=3, S_j, A]
    rate = EV.composite_success(jax.random.key(6), levels, qs, [up0], [down1],
                                E.EnvParams(max_steps=20), runs=100, random_action_prob=0.0)
    np.testing.assert_array_equal(np.asarray(rate), [1.0, 0.0, 1.0])


def test_value_and_policy_are_eq14_max_and_eq15_argmax():
    q = np.array([[0.1, 0.5, -1.0, 0.0], [2.0, 0.0, 0.0, 3.0]], np.float32)
    v, pi = EV.value_and_policy(q)
    np.testing.assert_array_equal(np.asarray(v), [0.5, 3.0])
    np.testing.assert_array_equal(np.asarray(pi), [1, 3])


def test_assemble_value_policy_reads_each_point_from_its_own_level():
    coarse = np.array([[1.0, 0.0], [0.0, 2.0]], np.float32)
    fine = np.array([[0.0, 5.0], [7.0, 0.0], [0.0, 0.0]], np.float32)
    v, pi = EV.assemble_value_policy([coarse, fine], np.array([0, 1, 1, 0]), np.array([1, 0, 1, 0]))
    np.testing.assert_array_equal(np.asarray(v), [2.0, 5.0, 7.0, 1.0])
    np.testing.assert_array_equal(np.asarray(pi), [1, 1, 0, 0])


def test_summarize_over_seeds_gives_a_student_t_interval_or_min_max():
    success = np.array([[0.5, 1.0], [0.7, 1.0], [0.9, 1.0]])
    mean, lower, upper = EV.summarize_over_seeds(success)
    half = 4.303 * 0.2 / np.sqrt(3)  # t_{0.975, 2} * sd / sqrt(n)
    np.testing.assert_allclose(mean, [0.7, 1.0])
    np.testing.assert_allclose(lower, [0.7 - half, 1.0])
    np.testing.assert_allclose(upper, [min(0.7 + half, 1.0), 1.0])
    _, lo, hi = EV.summarize_over_seeds(success, method="minmax")
    np.testing.assert_allclose(lo, [0.5, 1.0])
    np.testing.assert_allclose(hi, [0.9, 1.0])
    m1, l1, u1 = EV.summarize_over_seeds(success[:1])
    np.testing.assert_allclose([m1, l1, u1], [[0.5, 1.0]] * 3)


def test_bad_evaluation_settings_are_rejected():
    tables, ij = box_level()
    with pytest.raises(ValueError, match="runs"):
        EV.success_rate(jax.random.key(0), tables, np.zeros((len(ij), 4)), PARAMS, runs=0)
    with pytest.raises(ValueError, match="q must end"):
        EV.success_rate(jax.random.key(0), tables, np.zeros((3, 4)), PARAMS)


def test_batched_success_rate_of_a_seed_does_not_depend_on_the_other_seeds():
    tables, ij = box_level()
    zero = np.zeros((len(ij), 4), np.float32)
    q = np.stack([np.stack([zero, toward(ij[:, 1], 3, len(ij))])] * 3)  # [seeds=3, R=2, S, A]
    keys = jax.random.split(jax.random.key(7), 3)
    both = EV.success_rate_batched(keys, tables, q, PARAMS, runs=100)
    alone = EV.success_rate_batched(keys[2:], tables, q[2:], PARAMS, runs=100)
    assert both.shape == (3, 2)
    np.testing.assert_array_equal(np.asarray(both)[2:], np.asarray(alone))
    assert not np.array_equal(np.asarray(both)[0], np.asarray(both)[1])  # other keys, other runs


def test_results_do_not_depend_on_the_pool_size():
    tables, ij = box_level()
    q = np.stack([np.zeros((len(ij), 4), np.float32), toward(ij[:, 1], 3, len(ij))])
    big = EV.success_rate(jax.random.key(8), tables, q, PARAMS, runs=64, return_steps=True)
    small = EV.success_rate(jax.random.key(8), tables, q, PARAMS, runs=64, return_steps=True,
                            pool=7)
    for x, y in zip(big, small, strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_composite_agent_accepts_level_maps_with_one_map_per_level():
    levels, (ij0, ij1), up0, down1, y1 = two_level_hierarchy()
    qs = [toward(ij0[:, 1], 2, 25), toward(y1, 2.5, 45)]
    up = [np.where(np.asarray(levels[0].goal), up0, -1), np.full(45, -1)]  # multires.LevelMaps
    down = [np.full(25, -1), down1]
    rate = EV.composite_success(jax.random.key(3), levels, qs, up, down, E.EnvParams(max_steps=20),
                                runs=50, random_action_prob=0.0)
    assert float(rate) == 1.0
    with pytest.raises(ValueError, match="up"):
        EV.composite_success(jax.random.key(3), levels, qs, [np.full(25, -1)], [down1],
                             E.EnvParams(max_steps=20), runs=50)


@pytest.mark.parametrize("penalty", [0.0, -0.3])
def test_optimal_q_is_the_closed_form_on_a_chain(penalty):
    """Chain 0..L-1, c_l = i/(L-1), goal g = 1 at the right end: every step right earns
    Delta = 1/(L-1), so Q*(i, right) = Delta (1 - gamma^d) / (1 - gamma) with d = L-1-i."""
    length, gamma = 6, 0.9
    idx = np.arange(length)
    neighbors = np.stack([np.where(idx + 1 < length, idx + 1, -2), np.where(idx > 0, idx - 1, -2)],
                         1).astype(np.int32)
    tables = E.make_tables(idx / (length - 1), idx == length - 1, np.ones(length, bool), neighbors)
    q = EV.optimal_q(tables, E.EnvParams(goal=1.0, boundary_penalty=penalty), gamma)
    delta, d = 1 / (length - 1), length - 1 - idx
    v = delta * (1 - gamma ** d) / (1 - gamma)
    np.testing.assert_allclose(q[:-1, 0], v[:-1], rtol=1e-6)  # c_l is stored as float32
    np.testing.assert_allclose(q[1:-1, 1], -delta + gamma * v[:-2], rtol=1e-6)
    assert q[0, 1] == penalty  # the step out of the domain: reward only, no bootstrap
    with pytest.raises(ConfigError, match="gamma"):
        EV.optimal_q(tables, E.EnvParams(goal=1.0), 1.0)
