"""Tests of the level environment: Eq. 12 moves, Eq. 13 reward, episode ends, auto-reset."""

import jax

jax.config.update("jax_enable_x64", True)  # as the package does; dtypes below stay explicit

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from multires_q.core.errors import ConfigError  # noqa: E402
from multires_q.discretization.grid import LEAVES_REGION  # noqa: E402
from multires_q.learning import level_env  # noqa: E402


def line_level(region=None):
    """Five vertices on a line, c_l = 0, .1, .2, .3, .4; goal at 3; vertex 4 outside the region.

    Action 0 = +h, action 1 = -h; stepping left of 0 leaves the domain, 3 -> 4 leaves the region.
    """
    cl = np.array([0.0, 0.1, 0.2, 0.3, 0.4])
    neighbors = np.array([[1, -2], [2, 0], [3, 1], [-1, 2], [-2, 3]], np.int32)
    region = np.array([True, True, True, True, False]) if region is None else region
    return level_env.make_tables(cl, np.arange(5) == 3, region, neighbors, cl_dtype=np.float64)


PARAMS = level_env.EnvParams(goal=0.3, boundary_penalty=0.0, max_steps=4)


def state(v, t=0):
    return level_env.EnvState(jnp.int32(v), jnp.int32(t))


def test_make_tables_marks_starts_as_region_without_goals():
    tables = line_level()
    np.testing.assert_array_equal(tables.start, [True, True, True, False, False])
    assert tables.neighbors.dtype == jnp.int32 and tables.cl.dtype == jnp.float64


def test_make_tables_rejects_bad_input_with_named_settings():
    nb = np.array([[1, -2], [0, 0]], np.int32)
    with pytest.raises(ConfigError, match="start"):
        level_env.make_tables([0.0, 1.0], [True, True], [True, True], nb)
    with pytest.raises(ConfigError, match="neighbors"):
        level_env.make_tables([0.0, 1.0], [False, True], [True, True], np.array([[5, -2], [0, 0]]))
    with pytest.raises(ConfigError, match="goal"):
        level_env.make_tables([0.0, 1.0], [False, False], [True, True], nb)


def test_reset_draws_every_start_vertex_and_nothing_else():
    env = level_env.make_env(line_level())
    keys = jax.random.split(jax.random.key(0), 3000)
    vertices = np.asarray(jax.vmap(env.reset, in_axes=(0, None))(keys, PARAMS).vertex)
    counts = np.bincount(vertices, minlength=5)
    assert counts[3] == counts[4] == 0
    assert np.all(np.abs(counts[:3] - 1000) < 120)


def test_step_reward_is_eq13_and_reaching_a_pseudo_goal_terminates_with_success():
    env = level_env.make_env(line_level())
    new, tr = env.step(jax.random.key(1), state(2), 0, PARAMS)
    assert float(tr.reward) == pytest.approx(0.1)  # |0.3 - 0.2| - |0.3 - 0.3| = 0.1 - 0
    assert bool(tr.terminated) and bool(tr.success) and not bool(tr.truncated)
    assert int(tr.next_obs) == 3  # the true next state, for learning
    assert int(new.vertex) in (0, 1, 2) and int(new.t) == 0  # the auto-reset carry
    _, away = env.step(jax.random.key(1), state(1), 1, PARAMS)
    assert float(away.reward) == pytest.approx(-0.1)  # |0.3 - 0.1| - |0.3 - 0.0| = 0.2 - 0.3
    assert not bool(away.terminated)


@pytest.mark.parametrize("penalty", [0.0, -0.5])
def test_boundary_step_is_terminal_failure_with_zero_plus_penalty_and_the_state_stays(penalty):
    env = level_env.make_env(line_level())
    params = PARAMS._replace(boundary_penalty=penalty)
    _, tr = env.step(jax.random.key(2), state(0), 1, params)  # leaves the domain (-2)
    assert int(tr.next_obs) == 0 and float(tr.reward) == penalty
    assert bool(tr.terminated) and not bool(tr.success) and bool(tr.left_domain)
    tables = line_level(region=np.array([True, True, False, True, True]))
    tables = tables._replace(neighbors=tables.neighbors.at[1, 0].set(LEAVES_REGION))
    _, tr = level_env.make_env(tables).step(jax.random.key(2), state(1), 0,
                                            params)  # leaves the region
    assert int(tr.next_obs) == 1 and float(tr.reward) == penalty
    assert bool(tr.terminated) and not bool(tr.left_domain)


def test_step_cap_truncates_without_terminating_and_resets():
    env = level_env.make_env(line_level())
    new, tr = env.step(jax.random.key(3), state(1, t=3), 0, PARAMS)  # 4th step, not a goal
    assert bool(tr.truncated) and not bool(tr.terminated)
    assert int(tr.next_obs) == 2 and int(new.t) == 0
    new, tr = env.step(jax.random.key(3), state(1, t=2), 0, PARAMS)
    assert not bool(tr.truncated) and int(new.vertex) == 2 and int(new.t) == 3


def test_vmapped_step_equals_a_loop_of_single_steps():
    env = level_env.make_env(line_level())
    keys = jax.random.split(jax.random.key(4), 6)
    states = level_env.EnvState(
        jnp.array([0, 1, 2, 0, 1, 2], jnp.int32), jnp.array([0, 3, 1, 0, 0, 2], jnp.int32)
    )
    actions = jnp.array([0, 0, 0, 1, 1, 1], jnp.int32)
    batched = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))(keys, states, actions, PARAMS)
    for i in range(6):
        state_i = level_env.EnvState(states.vertex[i], states.t[i])
        single = env.step(keys[i], state_i, actions[i], PARAMS)
        for b, s in zip(jax.tree.leaves(batched), jax.tree.leaves(single), strict=True):
            np.testing.assert_array_equal(np.asarray(b)[i], np.asarray(s))


def test_step_cap_is_a_rounded_multiple_of_the_grid_diameter():
    assert level_env.step_cap((17, 11), 3.0) == 78  # 3 x (16 + 10): the default level 1
    assert level_env.step_cap((401, 21), 3.0) == 1260  # 3 x (400 + 20): the default level 3
    assert level_env.step_cap((5, 5), 0.3) == 2  # 0.3 x 8 = 2.4 rounds to 2
    assert level_env.step_cap((2,), 0.1) == 1  # never below one step
