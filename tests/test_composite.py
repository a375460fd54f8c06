"""Tests of the composite multiresolution agent: climbing, hand-offs, chaining, seed batches."""

import jax
import numpy as np
import pytest

from multires_q.discretization.grid import LEAVES_REGION
from multires_q.learning import composite, level_env


def cap(max_steps):
    """EnvParams with a step cap (the evaluator reads no goal value or penalty)."""
    return level_env.EnvParams(goal=1.0, boundary_penalty=0.0, max_steps=max_steps)


def two_level_hierarchy(toy, fine_goal_y=2.5):
    """Level 0: 5 x 5, spacing 1, goal row y = 2. Level 1: x in [0, 4], y in [1, 3], spacing 0.5."""
    ij0, nb0 = toy.grid_neighbors(5, 5)
    level0 = level_env.make_tables(ij0[:, 1] / 2.0, ij0[:, 1] == 2, np.ones(25, bool), nb0)
    ij1, nb1 = toy.grid_neighbors(9, 5, y_exit=LEAVES_REGION)  # leaving along y leaves the region
    y1 = 1.0 + 0.5 * ij1[:, 1]
    goal1 = np.isclose(y1, fine_goal_y) | np.isclose(y1, 2.5)
    level1 = level_env.make_tables(y1 / 2.5, goal1, np.ones(45, bool), nb1)
    # up: coarse (ix, iy) -> fine (2 ix, 2 (iy - 1)); only read at coarse pseudo-goals.
    up0 = np.where((ij0[:, 1] >= 1) & (ij0[:, 1] <= 3), 2 * ij0[:, 0] * 5 + 2 * (ij0[:, 1] - 1), 0)
    # down: fine vertex -> nearest coarse vertex.
    down1 = np.rint(0.5 * ij1[:, 0]).astype(int) * 5 + np.rint(y1).astype(int)
    return (level0, level1), (ij0, ij1), up0, down1, y1


def test_composite_agent_climbs_to_the_finest_goal_with_perfect_policies(toy):
    levels, (ij0, ij1), up0, down1, y1 = two_level_hierarchy(toy)
    qs = [toy.toward(ij0[:, 1], 2, 25), toy.toward(y1, 2.5, 45)]
    params = [cap(10), cap(10)]
    rate, steps = composite.composite_success(jax.random.key(3), levels, qs, [up0], [down1], params,
                                              runs=200, random_action_prob=0.0, return_steps=True)
    assert float(rate) == 1.0
    # From a start |dy| coarse steps from y = 2, then one fine step to y = 2.5: mean < 2 + 1.
    assert 2.0 <= float(steps) < 3.0


def test_composite_agent_leaving_a_fine_region_drops_to_the_coarse_level_and_can_fail(toy):
    levels, (ij0, ij1), up0, down1, y1 = two_level_hierarchy(toy)
    # The fine policy walks away from its goal.
    qs = [toy.toward(ij0[:, 1], 2, 25), toy.toward(y1, 2.5, 45, reverse=True)]
    params = [cap(10), cap(15)]
    rate, steps = composite.composite_success(jax.random.key(4), levels, qs, [up0], [down1], params,
                                              runs=100, random_action_prob=0.0, return_steps=True)
    # It bounces between levels (down at the region edge, up at the coarse goal) until the
    # summed cap; it never leaves the domain because the coarse policy is perfect.
    assert float(rate) == 0.0 and float(steps) == 25.0


def test_composite_agent_chains_up_when_the_promoted_vertex_is_already_a_fine_goal(toy):
    levels, (ij0, ij1), up0, down1, y1 = two_level_hierarchy(toy, fine_goal_y=2.0)
    qs = [toy.toward(ij0[:, 1], 2, 25), toy.toward(y1, 2.5, 45, reverse=True)]  # fine policy is bad
    rate = composite.composite_success(jax.random.key(5), levels, qs,
                                       [up0], [down1], cap(20), runs=100,
                                       random_action_prob=0.0)
    assert float(rate) == 1.0


def test_composite_agent_batches_over_seed_axes(toy):
    levels, (ij0, ij1), up0, down1, y1 = two_level_hierarchy(toy)
    good = [toy.toward(ij0[:, 1], 2, 25), toy.toward(y1, 2.5, 45)]
    bad = [toy.toward(ij0[:, 1], 2, 25, reverse=True), toy.toward(y1, 2.5, 45)]
    qs = [np.stack([good[j], bad[j], good[j]]) for j in range(2)]  # [seeds=3, S_j, A]
    rate = composite.composite_success(jax.random.key(6), levels, qs, [up0], [down1],
                                       cap(20), runs=100, random_action_prob=0.0)
    np.testing.assert_array_equal(np.asarray(rate), [1.0, 0.0, 1.0])


def test_composite_agent_accepts_level_maps_with_one_map_per_level(toy):
    levels, (ij0, ij1), up0, down1, y1 = two_level_hierarchy(toy)
    qs = [toy.toward(ij0[:, 1], 2, 25), toy.toward(y1, 2.5, 45)]
    up = [np.where(np.asarray(levels[0].goal), up0, -1), np.full(45, -1)]  # maps.LevelMaps
    down = [np.full(25, -1), down1]
    rate = composite.composite_success(jax.random.key(3), levels, qs, up, down, cap(20),
                                       runs=50, random_action_prob=0.0)
    assert float(rate) == 1.0
    with pytest.raises(ValueError, match="up"):
        composite.composite_success(jax.random.key(3), levels, qs, [np.full(25, -1)], [down1],
                                    cap(20), runs=50)
