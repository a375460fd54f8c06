"""The gymnax and Gymnasium interfaces: the same dynamics as the internal env, seeds, errors."""

from __future__ import annotations

import chex
import gymnasium
import gymnax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnax.wrappers.purerl import LogWrapper

import multires_q.envs as envs
from multires_q.core.errors import ConfigError
from multires_q.discretization.grid import GridLevel
from multires_q.envs import gymnax_env
from multires_q.learning import level_env
from multires_q.settings import schema


def linear_cl(points):
    """A cheap stand-in for the panel table, close to it near g = 0.2 (c_l rises with camber)."""
    points = np.asarray(points)
    return 0.115 * points[:, 1] + 0.002 * (points[:, 0] - 14.0)


@pytest.fixture(scope="module")
def cfg():
    return schema.Config()


@pytest.fixture(scope="module")
def grid_env(cfg):
    return envs.make("MorphingAirfoil-v0", config=cfg, level=2, cl_fn=linear_cl)


@pytest.fixture(scope="module")
def shape_env(cfg):
    return envs.make("MorphingAirfoilContinuous-v0", config=cfg, cl_fn=linear_cl)


def test_grid_env_trajectory_equals_the_internal_env_step_for_step(toy):
    tables, _ = toy.box_level(7, 9, goal_row=6)
    params = level_env.EnvParams(goal=1.0, boundary_penalty=-0.5, max_steps=12)
    genv = envs.grid_airfoil(tables=tables, params=params)
    gp = genv.default_params
    inner = level_env.make_env(tables)
    key = jax.random.key(3)
    key, reset_key = jax.random.split(key)
    obs, gs = genv.reset(reset_key, gp)
    s = inner.reset(reset_key, params)
    assert int(obs) == int(s.vertex)
    outcomes = set()
    step, inner_step = jax.jit(genv.step), jax.jit(inner.step)
    for _ in range(150):
        key, action_key, step_key = jax.random.split(key, 3)
        action = jax.random.randint(action_key, (), 0, 4)
        obs, gs, reward, terminated, truncated, info = step(step_key, gs, action, gp)
        # gymnax splits the step key; its second half is the reset key the internal env gets.
        s, tr = inner_step(jax.random.split(step_key)[1], s, action, params)
        assert int(obs) == int(s.vertex) and int(gs.time) == int(s.t)
        assert int(info["final_observation"]) == int(tr.next_obs)
        assert float(reward) == float(tr.reward)
        assert bool(terminated) == bool(tr.terminated)
        assert bool(truncated & ~terminated) == bool(tr.truncated)
        assert bool(info["success"]) == bool(tr.success)
        outcomes.add((bool(tr.success), bool(tr.terminated), bool(tr.truncated)))
    # The trajectory saw goals, boundary failures and truncations, not just one kind of step.
    assert {(True, True, False), (False, True, False), (False, False, True)} <= outcomes


def test_grid_env_from_the_config_is_the_learners_level(cfg, grid_env):
    from multires_q.settings import adapter

    env, p = grid_env
    level = adapter.build_levels(cfg, linear_cl)[1]
    tables = level_env.level_tables(level)
    np.testing.assert_array_equal(np.asarray(env.tables.neighbors), np.asarray(tables.neighbors))
    np.testing.assert_array_equal(np.asarray(env.tables.goal), np.asarray(tables.goal))
    assert p.max_steps_in_episode == adapter.env_params(level.grid, cfg).max_steps
    assert env.observation_space(p).n == level.n_states and env.num_actions == 4


def test_continuous_env_steps_by_h_with_the_eq13_reward_and_a_terminal_boundary():
    lower, upper, h = (0.0, 0.0), (1.0, 2.0), (0.25, 0.5)
    grid = GridLevel(lower, upper, h)
    lift = envs.lift_grid(grid, grid.vertices() @ np.array([0.1, 0.3]))  # c_l = 0.1 x + 0.3 y
    params = gymnax_env.ShapeParams(goal=0.65, goal_band=0.01, boundary_penalty=-1.0,
                                    max_steps_in_episode=50)
    env = gymnax_env.ContinuousAirfoil(lower, upper, h, lambda x: envs.interpolate(lift, x),
                                       params)
    state = gymnax_env.ShapeState(time=jnp.int32(0), x=jnp.array([0.5, 1.0]),
                                  cl=jnp.float64(0.35))
    obs, s1, reward, terminated, info = env.step_env(jax.random.key(0), state, 2, params)
    np.testing.assert_allclose(np.asarray(s1.x), [0.5, 1.5])  # action 2 = +h_2
    np.testing.assert_allclose(np.asarray(obs), [0.0, 0.5, 0.5 - 0.65], atol=1e-7)
    assert float(reward) == pytest.approx(abs(0.65 - 0.35) - abs(0.65 - 0.5))  # Eq. 13
    assert not terminated
    _, s2, reward, terminated, info = env.step_env(jax.random.key(0), s1, 2, params)
    assert bool(terminated) and bool(info["success"])  # c_l = 0.65 at (0.5, 2.0)
    _, s3, reward, terminated, info = env.step_env(jax.random.key(0), s2, 2, params)
    assert bool(terminated) and bool(info["left_domain"]) and not bool(info["success"])
    assert float(reward) == -1.0
    np.testing.assert_array_equal(np.asarray(s3.x), np.asarray(s2.x))


def test_interpolation_is_exact_at_vertices_and_on_a_bilinear_function():
    grid = GridLevel((10.0, 0.0), (12.0, 1.0), (0.5, 0.25))
    x = grid.vertices()
    f = lambda p: 0.3 + 0.1 * p[..., 0] - 0.2 * p[..., 1] + 0.05 * p[..., 0] * p[..., 1]  # noqa
    lift = envs.lift_grid(grid, f(x))
    at_vertices = jax.vmap(lambda p: envs.interpolate(lift, p))(jnp.asarray(x))
    np.testing.assert_allclose(np.asarray(at_vertices), f(x), rtol=0, atol=1e-12)
    inside = np.random.default_rng(0).uniform([10, 0], [12, 1], (50, 2))
    values = jax.vmap(lambda p: envs.interpolate(lift, p))(jnp.asarray(inside))
    np.testing.assert_allclose(np.asarray(values), f(inside), atol=1e-12)


def test_continuous_starts_are_non_goal_lattice_points(shape_env):
    env, p = shape_env
    keys = jax.random.split(jax.random.key(0), 256)
    _, states = jax.vmap(env.reset_env, in_axes=(0, None))(keys, p)
    x, cl = np.asarray(states.x), np.asarray(states.cl)
    k = (x - env.lower) / env.h
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)
    assert np.all(np.abs(cl - p.goal) > p.goal_band)
    np.testing.assert_allclose(cl, linear_cl(x), atol=1e-12)
    assert len(np.unique(x, axis=0)) > 200  # spread over the box, not one point


@pytest.mark.parametrize("which", ["shape_env", "grid_env"])
def test_log_wrapper_runs_under_jit_of_vmap(which, request):
    env, p = request.getfixturevalue(which)
    wrapped, n = LogWrapper(env), 8

    @jax.jit
    def rollout(key):
        _, state = jax.vmap(wrapped.reset, in_axes=(0, None))(jax.random.split(key, n), p)

        def body(state, k):
            action_key, step_key = jax.random.split(k)
            actions = jax.random.randint(action_key, (n,), 0, env.num_actions)
            _, state, _, _, _, info = jax.vmap(wrapped.step, in_axes=(0, 0, 0, None))(
                jax.random.split(step_key, n), state, actions, p)
            return state, info["returned_episode"]

        return jax.lax.scan(body, state, jax.random.split(key, 100))

    state, ended = rollout(jax.random.key(1))
    assert ended.shape == (100, n) and bool(ended.any())
    valid = np.asarray(state.returned_episode_valid)
    assert valid.any() and np.all(np.asarray(state.returned_episode_lengths)[valid] >= 1)


def test_gymnax_make_and_registry_know_both_tasks(cfg):
    """Both names are in gymnax's registry, and `gymnax.make(name)` builds the same task as
    `multires_q.envs.make(name)`: the class, the default parameters and the tables or box."""
    from gymnax import registration

    from multires_q.settings import adapter

    for name, cls, kwargs in (("MorphingAirfoil-v0", envs.GridAirfoil, {"level": 1}),
                              ("MorphingAirfoilContinuous-v0", envs.ContinuousAirfoil, {})):
        assert name in registration.registered_envs
        env, params = gymnax.make(name, config=cfg, cl_fn=linear_cl, **kwargs)
        ours, our_params = envs.make(name, config=cfg, cl_fn=linear_cl, **kwargs)
        assert type(env) is cls and env.name == name
        chex.assert_trees_all_equal(params, our_params, env.default_params)
        if cls is envs.GridAirfoil:
            chex.assert_trees_all_equal(env.tables, ours.tables)
            level = adapter.build_levels(cfg, linear_cl)[0]
            assert params.max_steps_in_episode == adapter.env_params(level.grid, cfg).max_steps
            assert env.observation_space(params).n == level.n_states
        else:
            for attr in ("lower", "upper", "h"):
                np.testing.assert_array_equal(getattr(env, attr), getattr(ours, attr))
    with pytest.raises(ConfigError, match="unknown environment"):
        envs.make("Nope-v0")
    with pytest.raises(ValueError, match="not in registered gymnax environments"):
        gymnax.make("Nope-v0")


@pytest.mark.parametrize("env_id", ["multires_q/MorphingAirfoil-v0",
                                    "multires_q/MorphingAirfoilContinuous-v0"])
def test_gymnasium_env_passes_the_env_checker_and_renders(env_id, cfg):
    env = gymnasium.make(env_id, config=cfg, cl_fn=linear_cl, render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0  # something was drawn


def test_gymnasium_reset_seed_reproduces_the_episodes(cfg):
    env = gymnasium.make("multires_q/MorphingAirfoilContinuous-v0", config=cfg,
                         cl_fn=linear_cl)

    def episodes(seed):
        first, _ = env.reset(seed=seed)
        rest = [env.reset()[0] for _ in range(3)]
        return np.stack([first, *rest])

    np.testing.assert_array_equal(episodes(7), episodes(7))
    assert not np.array_equal(episodes(7), episodes(8))


def test_gymnasium_keeps_terminated_and_truncated_apart(cfg):
    env = gymnasium.make("multires_q/MorphingAirfoilContinuous-v0", config=cfg,
                         cl_fn=linear_cl).unwrapped
    full = env.params
    env.params = full.replace(max_steps_in_episode=3)
    env.reset(seed=1)
    # Thickness steps barely change c_l: three of them reach the cap without a goal.
    flags = [env.step(a)[2:4] for a in (0, 1, 0)]
    assert flags[:2] == [(False, False), (False, False)] and flags[2] == (False, True)
    env.params = full
    env.reset(seed=1)
    while True:  # walk down in camber until the box ends: terminated, not truncated
        obs, reward, terminated, truncated, info = env.step(3)
        if terminated or truncated:
            break
    assert terminated and not truncated and (info["left_domain"] or info["success"])


def test_gymnasium_vector_form_steps_every_copy(cfg):
    """Copy i of the sync vector env (seeded seed + i, Gymnasium's rule) is one env reset with
    seed i and given the same actions, step for step and leaf for leaf: observations, rewards,
    flags and infos, across the vector form's autoresets (the step after an episode ends
    resets that copy: its reset observation, reward 0, no flags, no info)."""
    env_id, copies, steps = "multires_q/MorphingAirfoil-v0", 3, 40
    info_keys = ("success", "left_domain")
    venv = gymnasium.make_vec(env_id, num_envs=copies, vectorization_mode="sync", config=cfg,
                              level=1, cl_fn=linear_cl)
    actions = np.random.default_rng(0).integers(0, 4, (steps, copies))
    obs, _ = venv.reset(seed=0)
    no = np.zeros(copies, bool)
    vector = [(obs, np.zeros(copies), no, no, no, no)]
    for a in actions:
        obs, reward, terminated, truncated, info = venv.step(a)
        flags = [np.where(info.get(f"_{k}", no), info.get(k, no), False)  # copies that stepped
                 for k in info_keys]
        vector.append((obs, reward, terminated, truncated, *flags))
    single = gymnasium.make(env_id, config=cfg, level=1, cl_fn=linear_cl)
    resets, outcomes = 0, set()
    for i in range(copies):
        obs, _ = single.reset(seed=i)
        alone, done = [(obs, 0.0, False, False, False, False)], False
        for a in actions[:, i]:
            if done:  # Gymnasium's next-step autoreset
                obs, _ = single.reset()
                alone.append((obs, 0.0, False, False, False, False))
                resets += 1
            else:
                obs, reward, terminated, truncated, info = single.step(a)
                alone.append((obs, reward, terminated, truncated,
                              *(info[k] for k in info_keys)))
            done = alone[-1][2] or alone[-1][3]
        mine = [tuple(np.asarray(leaf)[i] for leaf in step) for step in vector]
        chex.assert_trees_all_equal([tuple(np.asarray(v) for v in step) for step in alone],
                                    mine, strict=True)
        outcomes |= {step[4:] for step in alone}
    assert resets >= 3  # the comparison crossed autoresets, not just one episode each
    assert {(True, False), (False, True)} <= outcomes  # goals and falls both compared


def test_bad_actions_and_parameters_give_a_clear_error(cfg, grid_env):
    env, p = grid_env
    _, state = env.reset(jax.random.key(0), p)
    with pytest.raises(ConfigError, match=r"action must be an integer in \[0, 4\), got 4"):
        env.step(jax.random.key(0), state, 4, p)
    with pytest.raises(ConfigError, match="action must be an integer"):
        env.step(jax.random.key(0), state, 1.5, p)
    with pytest.raises(ConfigError, match="max_steps_in_episode must be an integer >= 1"):
        env.step(jax.random.key(0), state, 0, p.replace(max_steps_in_episode=0))
    genv = gymnasium.make("multires_q/MorphingAirfoil-v0", config=cfg, level=1,
                          cl_fn=linear_cl)
    genv.reset(seed=0)
    with pytest.raises(ConfigError, match="action must be an integer"):
        genv.step(-1)
    with pytest.raises(ConfigError, match=r"level must be an integer in \[1, 3\]"):
        envs.make("MorphingAirfoil-v0", config=cfg, level=4, cl_fn=linear_cl)
    with pytest.raises(ConfigError, match="cl_source"):
        envs.make("MorphingAirfoilContinuous-v0", config=cfg, cl_source="wind tunnel")
    with pytest.raises(ConfigError, match="spacing|divide"):
        envs.make("MorphingAirfoilContinuous-v0", config=cfg, spacing=0.3, cl_fn=linear_cl)
    with pytest.raises(ConfigError, match="goal_band must be > 0"):
        sp = gymnax_env.ShapeParams(goal=0.2, goal_band=0.0, max_steps_in_episode=5)
        gymnax_env.ContinuousAirfoil((0.0,), (1.0,), (0.5,), lambda x: x[0], sp)
    with pytest.raises(ConfigError, match="render_mode must be None or 'rgb_array'"):
        envs.gymnasium_env.AirfoilEnv("grid", render_mode="ascii", config=cfg, level=1,
                                      cl_fn=linear_cl)


@pytest.mark.slow
def test_solver_source_gives_the_panel_tables_c_l(cfg):
    from multires_q.aero import panel

    env, p = envs.make("MorphingAirfoilContinuous-v0", config=cfg, cl_source="solver",
                       start="uniform")
    x = jnp.array([12.0, 2.0])
    expected = float(panel.lift_coefficient(12.0, 2.0, cfg.airfoil.camber_position,
                                            cfg.airfoil.alpha_deg))
    assert float(jax.jit(env.cl_fn)(x)) == pytest.approx(expected, abs=1e-10)
