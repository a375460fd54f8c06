"""The operational stage on a hierarchy with a closed-form c_l: maps, interpolation, flights."""

from __future__ import annotations

import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from multires_q.core.rng import Purpose, purpose_keys
from multires_q.discretization import crosslevel, hierarchy
from multires_q.learning import composite, evaluate, planning
from multires_q.learning.level_env import EnvParams, level_tables, step_cap
from multires_q.operational import flight, summary
from multires_q.settings import schema


def bilinear_cl(p):
    """A c_l landscape like the panel table's near g = 0.2, bilinear so interpolation is exact."""
    return 0.115 * p[:, 1] + 0.002 * (p[:, 0] - 14.0) + 0.001 * (p[:, 0] - 14.0) * p[:, 1]


def _with_q_star(levels):
    """The hierarchy's maps, tables, params (g = 0.2), Q* (gamma 0.9) and flight tables."""
    maps = crosslevel.level_maps(levels)
    tables = [level_tables(lv) for lv in levels]
    params = [EnvParams(0.2, 0.0, step_cap(lv.grid.shape, 3.0)) for lv in levels]
    qs = [jnp.asarray(planning.optimal_q(t, p, 0.9), jnp.float32)
          for t, p in zip(tables, params, strict=True)]
    return types.SimpleNamespace(levels=levels, maps=maps, tables=tables, params=params, qs=qs,
                                 ft=flight.flight_tables(levels, maps))


@pytest.fixture(scope="module")
def hier():
    """The paper's hierarchy (h1 = 0.5, g_f = 0.2, M = 3, g = 0.2) on `bilinear_cl`, with Q*."""
    levels = hierarchy.build_hierarchy((10.0, 0.0), (18.0, 5.0), 0.5, 0.2, 3, 0.2,
                                      cl_fn=bilinear_cl)
    return _with_q_star(levels)


def _settings(hier, n_start, **changes):
    cfg = schema.Config()
    for k, v in changes.items():
        setattr(cfg.operational, k, v)
    from multires_q.settings.adapter import flight_settings

    return flight_settings(cfg, hier.params, n_start)


def _fly(hier, seeds=(0, 1), runs=32, qs=None, **changes):
    """Flights of Q* (or of the per-level tables `qs`) from the Monte Carlo's starts (one
    batch shape, so one compile per model)."""
    changes.setdefault("horizon_s", 20.0)
    keys = purpose_keys(list(seeds), Purpose.OPERATIONAL, 0)
    actuator = changes.get("actuator", "lag")
    state, step_keys, n_start = flight.start_states(hier.ft, hier.tables[0], keys, runs, actuator)
    cfg, p = _settings(hier, n_start, **changes)
    q = flight.stack_q([jnp.stack([q] * len(seeds)) for q in (hier.qs if qs is None else qs)])
    f = summary.fly_from(hier.ft, q, step_keys, state, p, cfg, 0.2, hier.levels[-1].goal_band)
    return f, keys


def test_nearest_vertex_is_the_grids_nearest_snap(hier):
    rng = np.random.default_rng(1)
    pts = rng.uniform([9.0, -1.0], [19.0, 6.0], (500, 2))
    for j, lv in enumerate(hier.levels):
        got, exists = jax.jit(jax.vmap(flight.nearest_vertex, in_axes=(None, None, 0)))(
            hier.ft, j, jnp.asarray(pts))
        want = lv.snap(pts)  # the state at the nearest lattice point (whole boxes: all exist)
        np.testing.assert_array_equal(np.asarray(exists), want >= 0)
        np.testing.assert_array_equal(np.asarray(got)[want >= 0], want[want >= 0])


def test_interpolated_cl_is_exact_for_a_bilinear_landscape_and_reads_the_finest_box(hier):
    rng = np.random.default_rng(2)
    pts = rng.uniform([10.0, 0.0], [18.0, 5.0], (400, 2))
    interp = jax.jit(jax.vmap(flight.interpolate_cl, in_axes=(None, 0)))
    got = np.asarray(interp(hier.ft, jnp.asarray(pts)))
    np.testing.assert_allclose(got, bilinear_cl(pts), rtol=0, atol=1e-12)
    # At level-3 vertices the value is that level's table entry (to rounding of the weights).
    fine = hier.levels[-1]
    idx = rng.choice(fine.n_states, 50, replace=False)
    at = np.asarray(interp(hier.ft, jnp.asarray(fine.coords(idx))))
    np.testing.assert_allclose(at, fine.cl[idx], rtol=0, atol=1e-15)


def test_on_a_sparse_hierarchy_interpolation_uses_the_finest_cell_whose_corners_all_exist():
    """Band rule: level 3 is a strict subset of its box. A point whose level-3 cell lacks a
    corner is interpolated on level 2 (a whole box here), one whose cell is whole on level 3."""

    def curved_cl(p):  # not multilinear, so the level the value comes from shows
        return 0.115 * p[:, 1] + 0.002 * (p[:, 0] - 14.0) + 0.01 * np.sin(3.0 * p[:, 0])

    levels = hierarchy.build_hierarchy((10.0, 0.0), (18.0, 5.0), 0.5, 0.2, 3, 0.2,
                                      cl_fn=curved_cl, rule="band")
    fine, mid = levels[2], levels[1]
    assert not fine.is_box and mid.is_box
    ft = flight.flight_tables(levels, crosslevel.level_maps(levels))
    rng = np.random.default_rng(3)
    pts = rng.uniform(fine.grid.lower, fine.grid.upper, (600, 2))
    got = np.asarray(jax.jit(jax.vmap(flight.interpolate_cl, in_axes=(None, 0)))(
        ft, jnp.asarray(pts)))

    def bilinear(lv, x):  # by hand: the cell's 4 corners, each looked up among the states
        u = (x - np.array(lv.grid.lower)) / np.array(lv.grid.h)
        i0 = np.minimum(np.floor(u), np.array(lv.grid.steps) - 1).astype(np.int64)
        w = u - i0
        value, whole = 0.0, True
        for c in ((0, 0), (0, 1), (1, 0), (1, 1)):
            s = int(lv.states.lookup(i0 + np.array(c)))
            whole &= s >= 0
            value += np.prod(np.where(np.array(c) == 1, w, 1 - w)) * (lv.cl[s] if s >= 0 else 0)
        return value, whole

    n_whole = 0
    for x, g in zip(pts, got, strict=True):
        v3, whole = bilinear(fine, x)
        n_whole += whole
        np.testing.assert_allclose(g, v3 if whole else bilinear(mid, x)[0], rtol=0, atol=1e-12)
    assert 50 < n_whole < len(pts) - 50  # both cases occur
    near, exists = jax.vmap(flight.nearest_vertex, in_axes=(None, None, 0))(ft, 2, jnp.asarray(pts))
    want = fine.snap(pts)
    np.testing.assert_array_equal(np.asarray(exists), want >= 0)
    np.testing.assert_array_equal(np.asarray(near)[want >= 0], want[want >= 0])


def test_flights_follow_the_monte_carlo_at_epsilon_zero_run_for_run_and_settle(hier):
    """Same keys, same starts, same greedy steps: the agent succeeds exactly as often as the
    Monte Carlo (epsilon = 0) says, and every flight whose agent succeeds settles in the band."""
    f, keys = _fly(hier)
    rate = composite.composite_success(
        keys, hier.tables, [jnp.stack([q] * 2) for q in hier.qs], hier.maps.up, hier.maps.down,
        hier.params, runs=32, random_action_prob=0.0)
    np.testing.assert_array_equal(np.asarray(f.final.success).mean(axis=1), np.asarray(rate))
    assert float(np.asarray(rate).mean()) > 0.9
    agent = np.asarray(f.final.success)
    assert np.all(f.settled[agent])
    final_cl = np.asarray(f.history.cl)[..., -1]
    assert np.all(np.abs(final_cl[agent] - 0.2) <= hier.levels[-1].goal_band)
    assert np.all(np.isfinite(f.settling_time[agent]))
    # The start is the Monte Carlo's start vertex on level 1.
    sv, _, _ = evaluate.run_streams(keys, 32, hier.tables[0])
    x0 = hier.levels[0].grid.coords(np.asarray(sv)).reshape(2, 32, 2)
    traj_start = np.asarray(f.history.x)[:, :, 0]
    assert np.all(np.abs(traj_start - x0).max(-1) <= 1.0 * 0.1 + 1e-9)  # r_max x first sample


def test_arrival_decisions_happen_within_tolerance_of_the_commanded_vertex(hier):
    f, _ = _fly(hier)
    h = f.history
    level = np.asarray(h.level)
    spacing = np.asarray(hier.ft.spacing)[level]
    cmd_change = np.any(np.diff(np.asarray(h.cmd), axis=2) != 0, axis=-1)
    assert cmd_change.any()
    # Where the command changed between samples, the shape had arrived at the previous one
    # (0.05 spacings) at some step in between: it is within the command's reach of that sample.
    before = np.abs(np.asarray(h.x)[:, :, :-1] - np.asarray(h.cmd)[:, :, :-1])
    assert np.all(before[cmd_change] <= np.maximum(0.05 * spacing[:, :, :-1][cmd_change], 0.1))


def test_the_same_keys_give_the_same_bits_and_other_keys_other_flights(hier):
    a, _ = _fly(hier)
    b, _ = _fly(hier)
    c, _ = _fly(hier, seeds=(5, 6))
    for u, v in zip(jax.tree.leaves(a.history), jax.tree.leaves(b.history), strict=True):
        np.testing.assert_array_equal(np.asarray(u), np.asarray(v))
    assert not np.array_equal(np.asarray(a.history.x), np.asarray(c.history.x))


@pytest.mark.slow  # two more compiles of the flight (~15 s)
def test_a_second_order_actuator_and_clocked_decisions_fly_the_same_policy(hier):
    lag, _ = _fly(hier)
    for changes in ({"actuator": "second_order"}, {"decision": "interval",
                                                    "decision_interval_s": 1.0}):
        f, _ = _fly(hier, **changes)
        np.testing.assert_array_equal(np.asarray(f.final.success), np.asarray(lag.final.success))
        agent = np.asarray(f.final.success)
        assert np.all(f.settled[agent]), changes


def test_rate_limit_holds_along_the_flights(hier):
    f, _ = _fly(hier, rate_max=[0.5])
    x = np.asarray(f.history.x)
    sample_dt = float(f.times[1] - f.times[0])
    assert np.abs(np.diff(x, axis=2)).max() <= 0.5 * sample_dt + 1e-9


def test_a_shape_at_a_coarse_pseudo_goal_is_located_and_handed_up(hier):
    """Every pseudo-goal of levels 1 and 2 is located on the finest level whose box holds it
    (the lattices nest, so at a vertex of that level at the very same point) and never left on
    a non-final pseudo-goal. Here every level's box holds the coarser levels' goals: level 3."""
    boxes = [(np.array(lv.grid.lower), np.array(lv.grid.upper)) for lv in hier.levels]
    for j in (0, 1):
        coarse = hier.levels[j]
        x = coarse.coords(np.flatnonzero(coarse.pseudo_goals))
        level, vertex = flight.locate_starts(hier.levels, hier.ft, x)
        finest = np.zeros(len(x), np.int64)
        for k, (lo, hi) in enumerate(boxes):  # by hand: the last box that holds the point
            finest[np.all((x >= lo - 1e-9) & (x <= hi + 1e-9), axis=1)] = k
        np.testing.assert_array_equal(level, finest)
        assert np.all(level > j)  # handed up off the coarse goal's own level
        at = np.stack([hier.levels[lv].coords([v])[0] for lv, v in zip(level, vertex,
                                                                       strict=True)])
        np.testing.assert_allclose(at, x, rtol=0, atol=1e-12)
        non_final = level < len(hier.levels) - 1
        assert not any(hier.levels[lv].pseudo_goals[v]
                       for lv, v in zip(level[non_final], vertex[non_final], strict=True))


def test_cl_metrics_on_a_hand_made_history():
    t = jnp.arange(1, 7) * 0.5
    cl = jnp.array([0.1, 0.19, 0.205, 0.199, 0.2019, 0.2])  # enters at 1.5 s, leaves, re-enters
    settled, settle, over = summary.cl_metrics(t, cl, 0.2, 0.002)
    assert bool(settled) and float(settle) == 2.0
    np.testing.assert_allclose(float(over), 0.005)
    settled, settle, _ = summary.cl_metrics(t, cl.at[-1].set(0.3), 0.2, 0.002)
    assert not bool(settled) and np.isinf(float(settle))


def test_the_lag_reaches_each_command_so_travel_matches_the_path(hier):
    """Recorded at every RK4 step, the trajectory gives the travel exactly: the sum over the
    integration steps of |dx| per axis. And a lag never overshoots (RK4 at dt = tau / 10
    keeps it monotone), so over each stretch of one command the travel is the net move. Q*
    flies straight at the goal; an untrained (all-tied) table's random walk turns back, so
    the stretches, not just the ends, are what the travel adds up."""
    untrained = [jnp.zeros_like(q) for q in hier.qs]
    for qs in (None, untrained):
        f, keys = _fly(hier, qs=qs, record_every=1)
        state, _, _ = flight.start_states(hier.ft, hier.tables[0], keys, 32, "lag")
        x = np.concatenate([np.asarray(state.act.x)[:, :, None], np.asarray(f.history.x)], 2)
        travel = np.asarray(f.final.travel)  # [B, R, N]
        assert x.shape[2] == 1 + round(20.0 / 0.02)  # horizon / dt: every integration step
        np.testing.assert_allclose(travel, np.abs(np.diff(x, axis=2)).sum(2), rtol=1e-12,
                                   atol=0)
        cmd = np.asarray(f.history.cmd)
        net = np.zeros_like(travel)
        for b, r in np.ndindex(travel.shape[:2]):
            change = np.flatnonzero(np.any(np.diff(cmd[b, r], axis=0) != 0, axis=-1)) + 1
            ends = np.concatenate([[0], change, [cmd.shape[2]]])  # step k: x[k] -> x[k + 1]
            net[b, r] = np.abs(x[b, r, ends[1:]] - x[b, r, ends[:-1]]).sum(0)
        np.testing.assert_allclose(travel, net, rtol=1e-12, atol=1e-12)
        if qs is None:  # Q* moves every run (a start is never a goal); the walk may fall off
            assert np.all(travel.sum(-1) > 0.4)
    # The walk turned back (travel beyond the start-to-end distance) in most runs (72 %).
    assert np.mean(travel.sum(-1) > np.abs(x[:, :, -1] - x[:, :, 0]).sum(-1) + 0.1) > 0.5


def test_the_batched_flight_equals_one_flight_at_a_time(hier):
    """fly_batch (vmap over seeds and runs) gives each run what `fly` gives it alone."""
    keys = purpose_keys([0, 1], Purpose.OPERATIONAL, 0)
    state, step_keys, n_start = flight.start_states(hier.ft, hier.tables[0], keys, 32, "lag")
    cfg, p = _settings(hier, n_start, horizon_s=20.0)
    q = flight.stack_q([jnp.stack([q] * 2) for q in hier.qs])
    _, batch = flight.fly_batch(hier.ft, q, step_keys, state, p, cfg)
    one = jax.jit(flight.fly, static_argnames=("config",))
    for b, r in ((0, 0), (1, 7), (1, 31)):
        run_state = jax.tree.map(lambda a, b=b, r=r: a[b, r], state)
        _, alone = one(hier.ft, q[b], step_keys[b, r], run_state, p, cfg)
        for name in ("x", "cmd", "level"):  # the trajectory and the decisions: bit for bit
            np.testing.assert_array_equal(np.asarray(getattr(alone, name)),
                                          np.asarray(getattr(batch, name))[b, r])
        # c_l: XLA may sum the interpolation's corner terms in another order under vmap.
        np.testing.assert_allclose(np.asarray(alone.cl), np.asarray(batch.cl)[b, r], rtol=1e-15)


def _distinct_commands(cmd: np.ndarray) -> np.ndarray:
    """The command history float[T, N] with consecutive repeats collapsed."""
    keep = np.concatenate([[True], np.any(np.diff(cmd, axis=0) != 0, axis=-1)])
    return cmd[keep]


@pytest.fixture(scope="module")
def small():
    """One level of 5 x 11 vertices on `bilinear_cl` (band +-0.05 around g = 0.2), with Q*."""
    levels = hierarchy.build_hierarchy((10.0, 0.0), (18.0, 5.0), (2.0, 0.5), 0.2, 1, 0.2,
                                      cl_fn=bilinear_cl)
    tables = [level_tables(lv) for lv in levels]
    params = [EnvParams(0.2, 0.0, step_cap(lv.grid.shape, 3.0)) for lv in levels]
    qs = [jnp.asarray(planning.optimal_q(t, p, 0.9), jnp.float32)
          for t, p in zip(tables, params, strict=True)]
    return types.SimpleNamespace(levels=levels, tables=tables, params=params, qs=qs,
                                 ft=flight.flight_tables(levels, crosslevel.level_maps(levels)))


def test_a_tabu_on_the_command_just_left_stops_a_greedy_two_cycle(small):
    """Q* with one entry raised so that the greedy step from w returns to v, the vertex the
    agent came from: the plain rule chatters v <-> w until the horizon, tabu = 1 cannot (a
    return to the command just left is what it excludes) and goes on to the goal."""
    hier = small
    q0 = np.array(hier.qs[0])
    nbr = np.asarray(hier.ft.hierarchy.neighbors[0])
    goal = np.asarray(hier.ft.hierarchy.goal[0])
    n = hier.levels[0].n_states
    for v in range(n):  # a vertex with one greedy action, to a non-goal w in the region
        best = np.flatnonzero(q0[v] == q0[v].max())
        if goal[v] or len(best) != 1 or nbr[v, best[0]] < 0 or goal[nbr[v, best[0]]]:
            continue
        w = int(nbr[v, best[0]])
        back = int(np.flatnonzero(nbr[w, :] == v)[0])
        if q0[w].argmax() != back:
            break
    q0[w, back] = q0[w].max() + 1.0  # w's greedy step is now back to v
    q = flight.stack_q([jnp.asarray(q0)[None]])
    key = jax.random.split(jax.random.key(0), 1)[None]
    state = jax.tree.map(lambda a: a[None, None], flight.initial_state(hier.ft, "lag", 0, v))
    n_start = int(np.asarray(hier.tables[0].start).sum())
    out = {}
    for tabu in (0, 1):
        cfg, p = _settings(hier, n_start, horizon_s=20.0, tabu=tabu)
        f = summary.fly_from(hier.ft, q, key, state, p, cfg, 0.2, hier.levels[-1].goal_band)
        out[tabu] = (_distinct_commands(np.asarray(f.history.cmd)[0, 0]), f)
    cmds, f = out[0]
    coords = hier.levels[0].coords(np.array([v, w]))
    assert len(cmds) > 10 and not bool(f.final.success[0, 0]) and not f.settled[0, 0]
    assert np.all(np.all(cmds[:, None] == coords[None], axis=-1).any(axis=-1))  # v, w only
    cmds, f = out[1]
    assert bool(f.final.success[0, 0]) and f.settled[0, 0]
    assert not np.any(np.all(cmds[2:] == cmds[:-2], axis=-1))  # never A -> B -> A


def test_cubic_interpolation_is_exact_for_a_tensor_cubic_landscape_on_either_lookup():
    """A landscape cubic in each variable is reproduced by the 4^N stencil (not by the
    multilinear cells), through the dense frame index and through searchsorted alike."""

    def cubic_cl(p):
        t, m = p[:, 0] - 14.0, p[:, 1]
        return 0.1 * m + 1e-3 * t ** 3 - 2e-3 * m ** 3 * t + 0.02 * m ** 2

    levels = hierarchy.build_hierarchy((10.0, 0.0), (18.0, 5.0), (1.0, 0.5), 0.2, 1, 0.2,
                                      cl_fn=cubic_cl)
    ft = flight.flight_tables(levels, crosslevel.level_maps(levels))
    assert ft.dense.shape[1] > 0
    pts = jnp.asarray(np.random.default_rng(4).uniform((10.0, 0.0), (18.0, 5.0), (300, 2)))
    want = cubic_cl(np.asarray(pts))
    cubic = jax.jit(jax.vmap(flight.interpolate_cl_cubic, in_axes=(None, 0)))
    np.testing.assert_allclose(np.asarray(cubic(ft, pts)), want, rtol=0, atol=1e-12)
    searched = ft._replace(dense=jnp.zeros((1, 0), jnp.int32))
    np.testing.assert_allclose(np.asarray(cubic(searched, pts)), want, rtol=0, atol=1e-12)
    linear = np.asarray(jax.jit(jax.vmap(flight.interpolate_cl, in_axes=(None, 0)))(ft, pts))
    assert np.abs(linear - want).max() > 1e-3


def planar_cl_3d(p):
    """A c_l landscape over (thickness, camber, max-camber position), linear in each."""
    # (the offset keeps vertices off the band edges, where rounding would decide the goal)
    return 0.115 * p[:, 1] + 0.002 * (p[:, 0] - 14.0) + 0.05 * (p[:, 2] - 0.4) + 1.4e-3


@pytest.fixture(scope="module")
def hier_3d():
    """A two-level 3-D hierarchy (h1 = (2, 1, 0.1), g_f = 0.5, g = 0.2) with Q*."""
    levels = hierarchy.build_hierarchy((10.0, 0.0, 0.2), (18.0, 5.0, 0.6), (2.0, 1.0, 0.1), 0.5,
                                       2, 0.2, cl_fn=planar_cl_3d)
    return _with_q_star(levels)


def test_a_three_dimensional_goal_sequence_follows_the_monte_carlo_run_for_run(hier_3d):
    """A 3-D sequence (the goal twice, so one hierarchy and one compile): segment 1's agent
    succeeds exactly where the Monte Carlo at epsilon = 0 does with the segment's keys, and
    segment 2 starts each airfoil where segment 1 left it, so a flight at the goal stays a
    success there."""
    from multires_q.experiment import sequence

    h = hier_3d
    cfg = schema.Config()
    cfg.airfoil.axes = ["thickness", "camber", "camber_position"]
    cfg.operational.starts, cfg.operational.cl_interpolation = 16, "cubic"
    results = [types.SimpleNamespace(q_final=jnp.stack([q] * 2)) for q in h.qs]
    learned = {0.2: (h.levels, h.maps, h.tables, h.params, results, None)}
    segs, report = sequence.fly_sequence(cfg, [0, 1], [0.2, 0.2], [10.0, 10.0], learned)
    keys = purpose_keys([0, 1], Purpose.OPERATIONAL, 1)
    rate = composite.composite_success(keys, h.tables, [r.q_final for r in results], h.maps.up,
                                       h.maps.down, h.params, runs=16, random_action_prob=0.0)
    first = np.asarray(segs[0].final.success)
    np.testing.assert_array_equal(first.mean(axis=1), np.asarray(rate))
    assert first.mean() > 0.9
    assert np.all(np.asarray(segs[1].final.success)[first]) and np.all(segs[1].settled[first])
    assert report.times[-1] == pytest.approx(20.0) and report.cl.shape[0] == 4
