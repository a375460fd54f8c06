"""Cost-chosen area of interest: ranking, seeding, the cap, the 2-D reduction."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from multires_q.core.errors import ConfigError
from multires_q.discretization.area import choose_area, make_cost, patch_states
from multires_q.discretization.grid import GridLevel
from multires_q.discretization.hierarchy import build_hierarchy
from multires_q.discretization.refine import refine

FAST = settings(max_examples=40, deadline=None)


def region(level) -> np.ndarray:
    """A level's (or a sparse set's) states as a dense mask over its frame (small tests only)."""
    states = getattr(level, "states", level)
    mask = np.zeros(states.frame.n_vertices, dtype=bool)
    mask[states.codes] = True
    return mask
LOWER, UPPER = (10.0, 0.0), (18.0, 5.0)  # Table III


def cl_2d(p):
    """Synthetic lift (as in test_hierarchy): camber dominates, thickness adds a little."""
    return 0.11 * p[:, 1] + 0.002 * (p[:, 0] - 10.0)


def cm_2d(p):
    """Synthetic pitching moment: zero at t = 14, growing with |t - 14| and with camber."""
    return 0.01 * (p[:, 0] - 14.0) - 0.02 * p[:, 1]


# ---- 2-D, no cap: exactly today's rule -----------------------------------------------------------
@pytest.mark.parametrize("rule", ["box", "band"])
@pytest.mark.parametrize("cost", ["constant", "moment", "shape_distance"])
def test_without_a_cap_every_cost_gives_todays_regions_on_the_paper_hierarchy(rule, cost):
    levels = build_hierarchy(LOWER, UPPER, 0.5, 0.2, 3, 0.2, cl_fn=cl_2d, rule=rule)
    fn = make_cost(cost, moment_fn=cm_2d, reference=(10.0, 0.0), scale=(8.0, 5.0))
    for lv, nxt in zip(levels[:-1], levels[1:], strict=True):
        area = choose_area(lv.grid, lv.pseudo_goals, nxt.grid.h, cost=fn, rule=rule,
                           domain_lower=LOWER, domain_upper=UPPER)
        today = refine(lv.grid, lv.pseudo_goals, nxt.grid.h, rule=rule,
                       domain_lower=LOWER, domain_upper=UPPER)
        assert area.states.frame == today.grid == nxt.grid
        assert np.array_equal(region(area.states), today.region)
        assert np.array_equal(region(area.states), region(nxt))
        assert area.states.n_states == nxt.n_states
        assert np.array_equal(area.seeds, lv.pseudo_goals)
        assert np.array_equal(area.in_patch, lv.pseudo_goals)


def test_a_cap_that_holds_the_whole_region_changes_nothing():
    levels = build_hierarchy(LOWER, UPPER, 0.5, 0.2, 2, 0.2, cl_fn=cl_2d)
    lv, nxt = levels
    area = choose_area(lv.grid, lv.pseudo_goals, nxt.grid.h, cost=make_cost("constant"),
                       cap=nxt.n_states)
    assert area.states.frame == nxt.grid and area.seeds.sum() == lv.pseudo_goals.sum()
    smaller = choose_area(lv.grid, lv.pseudo_goals, nxt.grid.h, cap=nxt.n_states - 1)
    assert smaller.states.n_states <= nxt.n_states - 1 < nxt.n_states


# ---- ranking with a known best patch -------------------------------------------------------------
def line_level():
    """[0, 8] x [0, 4] at h 1; pseudo-goals the row m = 2 (t = 0..8), by hand."""
    g = GridLevel((0.0, 0.0), (8.0, 4.0), 1.0)
    return g, g.vertices()[:, 1] == 2.0


@pytest.mark.parametrize(
    ("cap", "seeds_t", "box"),
    [
        # Cost |t - 5|: order t = 5, then 4 before 6 (a tie: the lower lattice index), 3, 7, ...
        # One seed t = 5: box t [4, 6], m [1, 3] at h 0.5: 5 x 5 = 25 states (one patch).
        (25, [5], ((4.0, 1.0), (6.0, 3.0))),
        (34, [5], ((4.0, 1.0), (6.0, 3.0))),  # adding t = 4 needs t [3, 6]: 7 x 5 = 35
        (35, [4, 5], ((3.0, 1.0), (6.0, 3.0))),
        (44, [4, 5], ((3.0, 1.0), (6.0, 3.0))),  # adding t = 6 needs t [3, 7]: 9 x 5 = 45
        (45, [4, 5, 6], ((3.0, 1.0), (7.0, 3.0))),
        (None, list(range(9)), ((0.0, 1.0), (8.0, 3.0))),
    ],
)
def test_the_cheapest_pseudo_goals_seed_a_patch_that_fits_the_cap(cap, seeds_t, box):
    g, pg = line_level()
    area = choose_area(g, pg, 0.5, cost=lambda p: np.abs(p[:, 0] - 5.0), cap=cap)
    fine = area.states.frame
    assert (fine.lower, fine.upper) == box
    assert sorted(g.coords(np.flatnonzero(area.seeds))[:, 0].tolist()) == seeds_t
    assert g.coords(area.order)[:, 0].tolist() == [5, 4, 6, 3, 7, 2, 8, 1, 0]
    assert area.cost.tolist() == [0, 1, 1, 2, 2, 3, 3, 4, 5]
    assert cap is None or area.states.n_states <= cap
    # The patch's box holds exactly the pseudo-goals inside it: those lead into the next level.
    inside_t = g.coords(np.flatnonzero(area.in_patch))[:, 0]
    assert inside_t.tolist() == [t for t in range(9) if box[0][0] <= t <= box[1][0]]


def test_a_moment_cost_picks_the_pseudo_goals_of_least_moment_in_three_dimensions():
    # c_l = m on [0, 4]^3 at h 1; pseudo-goals the plane m = 2 (25 of them); |c_m| = |t - 3| +
    # |p - 1| has its one minimum at (t, p) = (3, 1). One patch at h 0.5 (5^3 = 125 states) is
    # centred there; the band of that single seed is the same 5 x 5 x 5 cube.
    g = GridLevel((0.0, 0.0, 0.0), (4.0, 4.0, 4.0), 1.0)
    x = g.vertices()
    pg = x[:, 1] == 2.0
    cost = make_cost("moment", moment_fn=lambda p: np.abs(p[:, 0] - 3) + np.abs(p[:, 2] - 1))
    for rule in ("box", "band"):
        area = choose_area(g, pg, 0.5, cost=cost, cap=125, rule=rule)
        assert g.coords(np.flatnonzero(area.seeds)).tolist() == [[3.0, 2.0, 1.0]]
        assert area.states.frame.lower == (2.0, 1.0, 0.0)
        assert area.states.frame.upper == (4.0, 3.0, 2.0)
        assert area.states.n_states == 125


def test_shape_distance_prefers_the_thinnest_least_cambered_goal():
    levels = build_hierarchy(LOWER, UPPER, 0.5, 0.2, 1, 0.2, cl_fn=cl_2d)
    lv = levels[0]
    cost = make_cost("shape_distance", reference=(10.0, 0.0), scale=(8.0, 5.0))
    cap = patch_states((0.5, 0.5), (0.1, 0.1))
    assert cap == 11 * 11
    area = choose_area(lv.grid, lv.pseudo_goals, 0.1, cost=cost, cap=cap)
    # The pseudo-goals are the rows m = 1.5 and 2.0 (test_hierarchy); nearest (10, 0): (10, 1.5),
    # then (10.5, 1.5). Its patch is clipped at t = 10: t [10, 10.5] x m [1, 2], 6 x 11 states;
    # with (10.5, 1.5) t [10, 11]: 11 x 11 = 121 fits; (11, 1.5) next would need 16 x 11.
    assert lv.grid.coords(area.order[:3]).tolist() == [[10.0, 1.5], [10.5, 1.5], [11.0, 1.5]]
    assert lv.grid.coords(np.flatnonzero(area.seeds)).tolist() == [[10.0, 1.5], [10.5, 1.5]]
    assert area.states.frame.lower == (10.0, 1.0) and area.states.frame.upper == (11.0, 2.0)
    assert area.states.n_states == 121


# ---- the cap is respected ------------------------------------------------------------------------
@FAST
@given(st.integers(0, 400), st.sampled_from(["box", "band"]), st.integers(0, 2**31 - 1))
def test_the_cap_is_respected_and_the_seeds_are_the_longest_prefix_that_fits(extra, rule, seed):
    rng = np.random.default_rng(seed)
    g = GridLevel((0.0, 0.0, 0.0), (4.0, 3.0, 2.0), (0.5, 0.5, 0.5))
    x = g.vertices()
    pg = np.abs(x[:, 0] + x[:, 1] - x[:, 2] - 2.0) <= 0.25  # a plane of pseudo-goals
    costs = rng.integers(0, 4, g.n_vertices).astype(float)  # many ties
    cost = lambda p: costs[g.index(p)]  # noqa: E731
    cap = patch_states((0.5,) * 3, (0.25,) * 3) + extra
    area = choose_area(g, pg, 0.25, cost=cost, cap=cap, rule=rule)
    count = area.states.n_states
    assert count <= cap
    k = int(area.seeds.sum())
    assert np.array_equal(np.flatnonzero(area.seeds), np.sort(area.order[:k]))
    assert np.all(np.diff(area.cost) >= 0)
    ties = np.diff(area.cost) == 0
    assert np.all(np.diff(area.order)[ties] > 0)  # ties in lattice order
    if k < len(area.order):  # one more seed would not fit
        more = np.zeros_like(pg)
        more[area.order[: k + 1]] = True
        assert refine(g, more, 0.25, rule=rule).region.sum() > cap
    assert np.all(area.in_patch[area.seeds]) and not np.any(area.in_patch & ~pg)


# ---- bad input -----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("call", "pattern"),
    [
        (lambda: make_cost("area"),
         r"^cost='area' must be one of \('constant', 'moment', 'shape_distance'\)$"),
        (lambda: make_cost("moment"), r"cost='moment' needs moment_fn"),
        (lambda: make_cost("shape_distance"), r"cost='shape_distance' needs a reference"),
        (lambda: make_cost("shape_distance", reference=(1, 2), scale=(1, 0)), r"scale=.* > 0"),
        (lambda: choose_area(*line_level(), 0.5, cap=24),
         r"^cap=24 is smaller than one patch: .* holds up to 25 states at h_fine=\(0\.5, 0\.5\)$"),
        (lambda: choose_area(*line_level(), 0.5, cap=2.5), r"cap=2\.5 must be None or an integer"),
        (lambda: choose_area(*line_level(), 0.5, cost="moment"), r"cost='moment' must be None or"),
        (lambda: choose_area(*line_level(), 0.5, cost=lambda p: p), r"returned shape \(9, 2\)"),
        (lambda: choose_area(*line_level(), 0.5, cost=lambda p: np.full(len(p), np.nan)),
         r"cost=.* is not finite at \(0\.0, 2\.0\)"),
        (lambda: choose_area(*line_level(), 0.5, rule="cells"), r"rule='cells' must be one of"),
    ],
)
def test_bad_input_raises_one_clear_config_error(call, pattern):
    with pytest.raises(ConfigError, match=pattern):
        call()


def test_a_cap_smaller_than_one_patch_fails_before_the_cost_is_called():
    calls = []
    with pytest.raises(ConfigError, match="smaller than one patch"):
        choose_area(*line_level(), 0.5, cost=lambda p: calls.append(p) or p[:, 0], cap=10)
    assert calls == []


# ---- the hierarchy builder behind the switch (cost, cap; default off) ----------------------------
def cl_3d(p):
    """Synthetic 3-D lift (as in test_hierarchy)."""
    return 0.11 * p[:, 1] + 0.002 * (p[:, 0] - 10.0) + 0.05 * (p[:, 2] - 0.4) ** 2


ARGS_3D = ((10, 0, 0.2), (18, 5, 0.6), (1.0, 0.5, 0.1), 0.5, 3, 0.2)


@pytest.mark.parametrize("rule", ["box", "band"])
def test_a_cost_without_a_cap_builds_todays_hierarchy(rule):
    today = build_hierarchy(LOWER, UPPER, 0.5, 0.2, 3, 0.2, cl_fn=cl_2d, rule=rule)
    costed = build_hierarchy(LOWER, UPPER, 0.5, 0.2, 3, 0.2, cl_fn=cl_2d, rule=rule,
                             cost=make_cost("moment", moment_fn=cm_2d))
    for a, b in zip(today, costed, strict=True):
        assert a.grid == b.grid
        assert np.array_equal(a.states.keys, b.states.keys)
        for name in ("cl", "pseudo_goals"):
            assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True)


@pytest.mark.parametrize("rule", ["box", "band"])
def test_a_capped_hierarchy_respects_the_cap_and_solves_c_l_only_where_states_exist(rule):
    calls = []

    def counting_cl(p):
        calls.append(len(p))
        return cl_3d(p)

    cap = 2000
    cost = make_cost("shape_distance", reference=(10, 0, 0.2), scale=(8, 5, 0.4))
    levels = build_hierarchy(*ARGS_3D, cl_fn=counting_cl, rule=rule, cost=cost, cap=cap)
    uncapped = build_hierarchy(*ARGS_3D, cl_fn=cl_3d, rule=rule)
    states = [lv.n_states for lv in levels]
    assert all(s <= cap for s in states[1:])
    assert states[2] < uncapped[2].n_states  # the cap did bite
    assert calls == states  # one c_l call per level, at its existing vertices only
    for lv, nxt in zip(levels[:-1], levels[1:], strict=True):
        # A level's goals are the band's vertices that lead into the next level's region.
        band = np.abs(lv.cl - 0.2) <= lv.goal_band + 1e-12
        assert lv.pseudo_goals.any() and not np.any(lv.pseudo_goals & ~band)
        x = lv.coords(np.flatnonzero(lv.pseudo_goals))
        assert np.all(nxt.grid.contains(x))
        assert np.all(nxt.snap(x) >= 0)


@pytest.mark.parametrize("rule", ["box", "band"])
def test_a_sparse_levels_tables_are_the_dense_box_tables_renumbered(rule):
    levels = build_hierarchy(*ARGS_3D, cl_fn=cl_3d, rule=rule, cost=make_cost("constant"),
                             cap=2000)
    assert rule == "box" or not levels[2].is_box  # the band rule's last level is a real subset
    for lv in levels:
        members = lv.states.codes  # state s is box vertex members[s]
        assert np.array_equal(lv.coords(), lv.grid.coords(members))
        compact = np.full(lv.grid.n_vertices, -99, np.int64)
        compact[members] = np.arange(len(members))
        dense = lv.grid.neighbors(region(lv), lv.domain_lower, lv.domain_upper)[members]
        assert np.array_equal(lv.neighbors(), np.where(dense >= 0, compact[np.maximum(dense, 0)],
                                                       dense))
        assert np.all(np.isfinite(lv.cl)) and lv.cl.shape == (lv.n_states,)


def test_a_cap_below_one_patch_fails_before_any_c_l():
    calls = []
    with pytest.raises(ConfigError,
                       match=r"^cap=100 is smaller than one patch: .* holds up to 125 states"):
        build_hierarchy(*ARGS_3D, cl_fn=lambda p: calls.append(p) or cl_3d(p), cap=100)
    assert calls == []
    with pytest.raises(ConfigError, match=r"cost='moment' must be None or a callable"):
        build_hierarchy(*ARGS_3D, cl_fn=lambda p: calls.append(p) or cl_3d(p), cost="moment")
    assert calls == []


# ---- the config switch ---------------------------------------------------------------------------
def _cfg(**disc):
    from multires_q.settings import schema

    cfg = schema.Config()
    for k, v in disc.items():
        setattr(cfg.discretization, k, v)
    return cfg


def test_the_default_config_builds_todays_hierarchy_and_a_capped_one_respects_its_cap():
    from multires_q.settings import adapter, validation

    validation.validate(_cfg())
    today = adapter.build_levels(_cfg(), cl_fn=cl_2d)
    paper = build_hierarchy(LOWER, UPPER, 0.5, 0.2, 3, 0.2, cl_fn=cl_2d)
    assert [lv.grid for lv in today] == [lv.grid for lv in paper]
    assert all(np.array_equal(a.pseudo_goals, b.pseudo_goals) for a, b in zip(today, paper,
                                                                               strict=True))
    calls = []
    capped_cfg = _cfg(area_cost="shape_distance", area_reference=[10.0, 0.0], area_cap=2000)
    validation.validate(capped_cfg)
    capped = adapter.build_levels(capped_cfg, cl_fn=lambda p: calls.append(len(p)) or cl_2d(p))
    assert all(lv.n_states <= 2000 for lv in capped[1:]) and capped[2].n_states < paper[2].n_states
    assert calls == [lv.n_states for lv in capped]
    # The patch sits at the thin, least-cambered end of the goal curve (t = 10).
    assert capped[2].grid.lower[0] == 10.0 and capped[2].grid.upper[0] < 18.0


@pytest.mark.parametrize(
    ("disc", "pattern"),
    [
        (dict(area_cost="area"), r"^discretization\.area_cost must be one of \('constant', "
                                 r"'moment', 'shape_distance'\) or an output of plant=panel "
                                 r"\['c_l', 'c_m'\], got 'area'$"),
        (dict(area_cost="shape_distance"),
         r"^discretization\.area_cost=shape_distance needs discretization\.area_reference .*None$"),
        (dict(area_cap=100), r"^discretization\.area_cap=100 is smaller than one patch: .* 121 "),
        (dict(area_cap=0), r"^discretization\.area_cap=0 must be None or an integer >= 1$"),
    ],
)
def test_bad_area_settings_fail_validation_with_one_line(disc, pattern):
    from multires_q.settings import validation

    with pytest.raises(ConfigError, match=pattern):
        validation.validate(_cfg(**disc))


def test_the_configured_moment_cost_is_the_panel_moment_at_the_full_airfoil_point():
    from multires_q.aero import panel
    from multires_q.settings import adapter

    cost = adapter.area_cost(_cfg(area_cost="moment"))
    state = np.array([[12.0, 2.0], [14.0, 1.0]])  # (t, m); p = 0.4 and alpha = 0 stay fixed
    want = np.abs(panel.moment_table(np.array([[12.0, 2.0, 0.4, 0.0], [14.0, 1.0, 0.4, 0.0]])))
    assert np.array_equal(cost(state), want) and np.all(want > 0.01)


def cl_4d(p):
    """Synthetic 4-D lift (as in test_hierarchy): an angle-of-attack-like fourth axis."""
    return cl_3d(p[:, :3]) + 2 * np.pi * np.deg2rad(p[:, 3])


def test_a_capped_four_dimensional_hierarchy_stays_small_and_its_size_bound_is_the_cap():
    from multires_q.discretization.grid import single_resolution_counts
    from multires_q.discretization.hierarchy import hierarchy_counts

    seen = []
    args = ((10, 0, 0.2, -2), (18, 5, 0.6, 2), (2.0, 0.5, 0.2, 1.0), 0.5, 3, 0.2)
    cost = make_cost("shape_distance", reference=(10, 0, 0.2, -2), scale=(8, 5, 0.4, 4))
    levels = build_hierarchy(*args, cl_fn=cl_4d, rule="band", cost=cost, cap=1500,
                             check_size=seen.append)
    band = build_hierarchy(*args, cl_fn=cl_4d, rule="band")
    assert [s.states for s in seen if not s.exact] == [1500, 1500]  # bound: min(Eq. 10, cap)
    assert [s.states for s in seen if s.exact] == [lv.n_states for lv in levels]
    assert all(lv.n_states <= 1500 for lv in levels[1:])
    assert hierarchy_counts(levels).states < hierarchy_counts(band).states
    # The single-resolution count at h^3 by formula (Eqs. 10-11), 17 x 41 x 9 x 17.
    assert single_resolution_counts(args[0], args[1], (0.5, 0.125, 0.05, 0.25)).states == (
        17 * 41 * 9 * 17)


# ---- the band rule as a sparse set, without tabling the box --------------------------------------
@FAST
@given(st.integers(1, 3), st.sampled_from([0.5, 0.2, 0.3, 0.45]), st.integers(0, 2**31 - 1),
       st.integers(1, 7))
def test_the_sparse_band_is_the_dense_band_rules_region(ndim, g_f, seed, chunk):
    from multires_q.discretization.refine import sparse_band
    from multires_q.discretization.sparse import from_mask

    rng = np.random.default_rng(seed)
    h = rng.choice([0.5, 1.0, 0.3], ndim)
    lo = rng.integers(-3, 3, ndim) * 0.1
    n = rng.integers(1, 6, ndim)
    g = GridLevel(tuple(lo), tuple(lo + n * h), tuple(h))
    pg = rng.random(g.n_vertices) < 0.2
    pg[rng.integers(g.n_vertices)] = True
    dom = (tuple(lo - h), tuple(lo + (n + 1) * h))
    dense = refine(g, pg, tuple(h * g_f), rule="band", domain_lower=dom[0], domain_upper=dom[1])
    sparse = sparse_band(g, pg, tuple(h * g_f), domain_lower=dom[0], domain_upper=dom[1],
                         chunk=chunk)
    want = from_mask(dense.grid, dense.region, *dom)
    assert sparse.frame == dense.grid
    assert np.array_equal(sparse.keys, want.keys)
    assert np.array_equal(sparse.neighbors(), want.neighbors())


def test_the_sparse_band_of_the_paper_and_four_dimensional_hierarchies_matches_the_masks():
    from multires_q.discretization.refine import sparse_band

    for levels in (build_hierarchy(LOWER, UPPER, 0.5, 0.2, 3, 0.2, cl_fn=cl_2d, rule="band"),
                   build_hierarchy((10, 0, 0.2, -2), (18, 5, 0.6, 2), (2.0, 0.5, 0.2, 1.0), 0.5,
                                   3, 0.2, cl_fn=cl_4d, rule="band")):
        for lv, nxt in zip(levels[:-1], levels[1:], strict=True):
            seeds = lv.states.keys[lv.pseudo_goals]  # a sparse level's pseudo-goals as keys
            s = sparse_band(lv.grid, seeds, nxt.grid.h, domain_lower=lv.domain_lower,
                            domain_upper=lv.domain_upper)
            assert s.frame == nxt.grid and s.n_states == nxt.n_states
            assert np.array_equal(s.keys, nxt.states.keys)
            if lv.is_box:  # the same set from the dense mask
                mask = sparse_band(lv.grid, lv.pseudo_goals, nxt.grid.h,
                                   domain_lower=lv.domain_lower, domain_upper=lv.domain_upper)
                assert np.array_equal(mask.keys, s.keys)
