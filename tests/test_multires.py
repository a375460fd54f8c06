"""Multiresolution hierarchy: schedule, pseudo-goals, refinement rules, counts, cross-level maps."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from multires_q.errors import ConfigError
from multires_q.grid import LEAVES_DOMAIN, LEAVES_REGION, GridLevel
from multires_q.multires import (
    build_hierarchy,
    covers,
    hierarchy_counts,
    hierarchy_counts_formula,
    level_counts,
    level_maps,
    locate,
    make_schedule,
    pseudo_goals,
    refine,
    single_resolution_counts_of,
)

FAST = settings(max_examples=40, deadline=None)
LOWER, UPPER = (10.0, 0.0), (18.0, 5.0)  # Table III: thickness, camber (% chord)


def cl_2d(p):
    """Synthetic lift: camber dominates, thickness adds a little (stands in for the panel table)."""
    return 0.11 * p[:, 1] + 0.002 * (p[:, 0] - 10.0)


def cl_3d(p):
    """Adds a camber-position-like third axis with a mild curvature."""
    return 0.11 * p[:, 1] + 0.002 * (p[:, 0] - 10.0) + 0.05 * (p[:, 2] - 0.4) ** 2


def cl_4d(p):
    """Adds an angle-of-attack-like fourth axis, 2 pi per radian."""
    return cl_3d(p[:, :3]) + 2 * math.pi * np.deg2rad(p[:, 3])


def paper(rule="box", **kw):
    """The paper's settings (Tables I, III; goal 0.2, delta1 0.05) on the synthetic lift."""
    args = dict(h1=0.5, g_f=0.2, M=3, goal=0.2, cl_fn=cl_2d, rule=rule)
    args.update(kw)
    return build_hierarchy(LOWER, UPPER, **args)


# ---- schedule -----------------------------------------------------------------------------------
def test_schedule_follows_the_paper_spacings_and_bands():
    s = make_schedule(0.5, 0.2, 3)
    np.testing.assert_allclose(s.spacings, [0.5, 0.1, 0.02], rtol=1e-12)
    np.testing.assert_allclose(s.bands, [0.05, 0.01, 0.002], rtol=1e-12)


def test_schedule_takes_per_axis_spacings_and_explicit_bands():
    s = make_schedule((0.5, 1.0), 0.5, 2, bands=[0.1, 0.07])
    assert s.spacings == ((0.5, 1.0), (0.25, 0.5)) and s.bands == (0.1, 0.07)


@FAST
@given(st.floats(min_value=1e-6, max_value=1 - 1e-6, exclude_min=True, exclude_max=True))
def test_any_refinement_factor_in_the_open_unit_interval_is_accepted(g_f):
    s = make_schedule(0.5, g_f, 3)
    assert s.spacings[2] == pytest.approx(0.5 * g_f**2)


# ---- pseudo-goals -------------------------------------------------------------------------------
def test_pseudo_goals_are_region_vertices_inside_the_closed_band():
    cl = np.array([0.14, 0.15, 0.2, 0.25, 0.26, np.nan])
    region = np.array([True, True, True, False, True, False])
    assert pseudo_goals(cl, 0.2, 0.05).tolist() == [False, True, True, True, False, False]
    assert pseudo_goals(cl, 0.2, 0.05, region).tolist() == [False, True, True, False, False, False]


# ---- the paper's 2-D hierarchy ------------------------------------------------------------------
def test_paper_settings_build_the_expected_boxes_on_the_synthetic_lift():
    levels = paper()
    assert [lv.level for lv in levels] == [1, 2, 3]
    assert [lv.grid.shape for lv in levels] == [(17, 11), (81, 16), (401, 26)]
    assert levels[1].grid.lower == (10.0, 1.0) and levels[1].grid.upper == (18.0, 2.5)
    assert levels[2].grid.lower == pytest.approx((10.0, 1.5))
    assert [lv.goal_band for lv in levels] == pytest.approx([0.05, 0.01, 0.002])
    for lv in levels:
        band = np.abs(lv.cl - 0.2) <= lv.goal_band + 1e-12
        assert np.array_equal(lv.pseudo_goals, band & lv.region)


def test_paper_counts_by_formula_and_enumeration_agree_and_beat_single_resolution():
    levels = paper()
    assert [c.states for c in level_counts(levels)] == [187, 1296, 10426]
    assert hierarchy_counts(levels) == hierarchy_counts_formula(levels) == (11355, 45420)
    assert single_resolution_counts_of(levels) == (100_651, 402_604)


def test_band_rule_counts_on_the_paper_settings():
    levels = paper("band")
    assert [c.states for c in level_counts(levels)] == [187, 1296, 6026]
    assert hierarchy_counts(levels).states == 7131


def test_level_arrays_are_read_only():
    lv = paper()[1]
    with pytest.raises(ValueError):
        lv.cl[0] = 1.0


def test_level_neighbours_separate_region_edges_from_domain_edges():
    lv = paper()[1]  # thickness 10-18 (domain edges), camber 1.0-2.5 (interior)
    nb = lv.neighbors()
    v = lv.grid.vertices()
    at_t_max, at_c_max = v[:, 0] == 18.0, v[:, 1] == 2.5
    assert np.all(nb[at_t_max, 0] == LEAVES_DOMAIN)
    assert np.all(nb[at_c_max, 2] == LEAVES_REGION)
    assert np.all(nb[~at_t_max, 0] >= 0)


def test_band_rule_cl_is_finite_on_the_box_unless_asked_for_the_region_only():
    calls = []

    def counting_cl(p):
        calls.append(len(p))
        return cl_2d(p)

    lv = paper("band", cl_fn=counting_cl)[2]
    assert np.all(np.isfinite(lv.cl)) and (~lv.region).any()
    box_calls, calls[:] = sum(calls), []
    lv_r = paper("band", cl_fn=counting_cl, cl_scope="region")[2]
    assert np.all(np.isfinite(lv_r.cl[lv_r.region])) and np.all(np.isnan(lv_r.cl[~lv_r.region]))
    np.testing.assert_array_equal(lv_r.cl[lv_r.region], lv.cl[lv.region])
    assert np.array_equal(lv_r.pseudo_goals, lv.pseudo_goals)
    assert sum(calls) == box_calls - int((~lv.region).sum())


# ---- properties of refinement -------------------------------------------------------------------
goals = st.floats(0.05, 0.5)
int_g_f = st.sampled_from([0.5, 0.25, 0.2])
rules = st.sampled_from(["box", "band"])


@FAST
@given(goals, int_g_f, rules, st.integers(2, 3))
def test_refinement_contains_pseudo_goals_and_the_coarse_vertices_it_overlaps(goal, g_f, rule, M):
    levels = paper(rule, goal=goal, g_f=g_f, M=M, delta1=0.06)
    for coarse, fine in zip(levels[:-1], levels[1:], strict=True):
        pg_x = coarse.grid.coords(np.flatnonzero(coarse.pseudo_goals))
        k = fine.grid.index(pg_x, snap="exact")  # every pseudo-goal is a fine vertex...
        assert np.all(fine.region[k])  # ...inside the next region
        inside = fine.grid.contains(coarse.grid.vertices())
        fine.grid.index(
            coarse.grid.vertices()[inside], snap="exact"
        )  # raises if one is not a vertex
        # nesting: the finer box lies in the coarser one
        assert np.all(np.array(fine.grid.lower) >= np.array(coarse.grid.lower) - 1e-12)
        assert np.all(np.array(fine.grid.upper) <= np.array(coarse.grid.upper) + 1e-12)
        # corners on coarse vertices
        coarse.grid.index(np.array([fine.grid.lower, fine.grid.upper]), snap="exact")


@FAST
@given(goals, int_g_f, st.integers(1, 3))
def test_box_rule_counts_by_formula_equal_counts_by_enumeration(goal, g_f, M):
    levels = paper(goal=goal, g_f=g_f, M=M, delta1=0.06)
    assert hierarchy_counts_formula(levels) == hierarchy_counts(levels)


@FAST
@given(goals, st.sampled_from([0.5, 0.25, 0.2, 0.3, 0.45]))
def test_band_rule_never_holds_more_states_than_the_box_rule(goal, g_f):
    box = paper("box", goal=goal, g_f=g_f, delta1=0.06)
    band = paper("band", goal=goal, g_f=g_f, delta1=0.06)
    for b, m in zip(box, band, strict=True):
        assert b.grid == m.grid
        assert m.n_states <= b.n_states
    assert hierarchy_counts(band).states <= hierarchy_counts(box).states


def test_band_region_is_exactly_the_fine_vertices_within_one_coarse_step_of_a_pseudo_goal():
    levels = paper("band")
    coarse, fine = levels[1], levels[2]
    pg = coarse.grid.coords(np.flatnonzero(coarse.pseudo_goals))  # [P, 2]
    v = fine.grid.vertices()
    d = np.abs(v[:, None, :] - pg[None, :, :]) / np.array(coarse.grid.h)
    brute = np.any(np.all(d <= 1 + 1e-9, axis=-1), axis=1)
    assert np.array_equal(fine.region, brute)


def test_non_integer_refinement_factor_counts_only_coinciding_vertices():
    levels = paper(g_f=0.3)  # h = 0.5, 0.15, 0.045: no shared lattice
    total = sum(lv.n_states for lv in levels)
    keys = [{tuple(v) for v in np.round(lv.grid.vertices(), 7)} for lv in levels]
    union = set().union(*keys)
    assert hierarchy_counts(levels).states == len(union) < total
    # Level 2 is [10, 17.95] x [1, 2.5] at 0.15: it meets the 0.5-grid where both offsets are
    # multiples of 1.5 (10 k = 3 m): thickness 10, 11.5, ..., 17.5 and camber 1.0, 2.5.
    assert levels[1].grid.lower == (10.0, 1.0) and levels[1].grid.upper == pytest.approx(
        (17.95, 2.5)
    )
    assert len(keys[0] & keys[1]) == 6 * 2
    overlapped = int(levels[1].grid.contains(levels[0].grid.vertices()).sum())
    assert overlapped == 16 * 4  # what Eq. 8 would wrongly subtract
    with pytest.raises(ConfigError, match=r"Eq\. 8 does not apply"):
        hierarchy_counts_formula(levels)


@FAST
@given(goals, st.floats(0.15, 0.95), rules)
def test_any_refinement_factor_keeps_every_pseudo_goal_within_a_fine_step(goal, g_f, rule):
    levels = paper(rule, goal=goal, g_f=g_f, delta1=0.06)
    maps = level_maps(levels)
    for j in range(len(levels) - 1):
        pg = np.flatnonzero(levels[j].pseudo_goals)
        tgt = maps.up[j][pg]
        assert np.all(levels[j + 1].region[tgt])
        gap = np.abs(levels[j + 1].grid.coords(tgt) - levels[j].grid.coords(pg))
        assert np.all(gap <= np.array(levels[j + 1].grid.h) + 1e-9)


def test_refine_rejects_an_empty_pseudo_goal_set_and_a_coarser_spacing():
    g = GridLevel(LOWER, UPPER, 0.5)
    with pytest.raises(ConfigError, match="holds no pseudo-goal"):
        refine(g, np.zeros(187, bool), 0.1)
    with pytest.raises(ConfigError, match=r"h_fine\[0\]=0\.5 must be in \(0, h\[0\]=0\.5\)"):
        refine(g, np.ones(187, bool), 0.5)


# ---- cross-level maps ---------------------------------------------------------------------------
@pytest.mark.parametrize("rule", ["box", "band"])
def test_level_maps_point_at_the_same_or_nearest_vertex(rule):
    levels = paper(rule)
    maps = level_maps(levels)
    assert len(maps.up) == len(maps.down) == 3
    assert np.all(maps.up[2] == -1) and np.all(maps.down[0] == -1)
    for j in range(2):
        pg = levels[j].pseudo_goals
        assert np.all(maps.up[j][~pg] == -1)
        np.testing.assert_allclose(
            levels[j + 1].grid.coords(maps.up[j][pg]), levels[j].grid.coords(np.flatnonzero(pg))
        )
    for j in (1, 2):
        d = maps.down[j]
        assert d.dtype == np.int32 and np.all(levels[j - 1].region[d])
        if rule == "box":  # all of region j-1 is in play: plain nearest snap
            assert np.array_equal(d, levels[j - 1].grid.index(levels[j].grid.vertices()))


def test_down_map_is_the_nearest_region_vertex_under_a_mask():
    levels = paper("band")
    fine, coarse = levels[2], levels[1]
    # brute force over the level-2 region, in lattice units
    cand = np.flatnonzero(coarse.region)
    cu = coarse.grid.lattice_coords(coarse.grid.coords(cand))
    fu = coarse.grid.lattice_coords(fine.grid.vertices()[::37])
    best = ((fu[:, None] - cu[None]) ** 2).sum(-1).min(1)
    got = level_maps(levels).down[2][::37]
    got_d = ((fu - coarse.grid.lattice_coords(coarse.grid.coords(got))) ** 2).sum(-1)
    np.testing.assert_allclose(got_d, best)


@pytest.mark.parametrize("rule", ["box", "band"])
def test_locate_picks_the_finest_covering_level(rule):
    levels = paper(rule)
    fine_v = levels[2].grid.vertices()[levels[2].region]
    li, vi = locate(levels, fine_v)
    assert np.all(li == 2)
    np.testing.assert_allclose(levels[2].grid.coords(vi), fine_v)
    li, vi = locate(levels, np.array([[12.0, 0.25], [12.0, 1.2], [18.0, 5.0]]))
    assert li.tolist() == [0, 1, 0] and li.dtype == np.int32
    rng = np.random.default_rng(0)
    pts = rng.uniform(LOWER, UPPER, size=(500, 2))
    li, vi = locate(levels, pts)
    for j, lv in enumerate(levels):
        sel = li == j
        assert np.all(covers(lv, pts[sel]))
        assert np.all(np.abs(lv.grid.coords(vi[sel]) - pts[sel]) <= np.array(lv.grid.h) / 2 + 1e-12)
        finer = [covers(f, pts[sel]) for f in levels[j + 1 :]]
        assert not any(np.any(c) for c in finer)


# ---- N-D ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("rule", ["box", "band"])
def test_three_and_four_dimensional_hierarchies_build(rule):
    l3 = build_hierarchy(
        (10, 0, 0.2), (18, 5, 0.6), (1.0, 0.5, 0.1), 0.5, 3, 0.2, cl_fn=cl_3d, rule=rule
    )
    l4 = build_hierarchy(
        (10, 0, 0.2, -2), (18, 5, 0.6, 2), (2.0, 0.5, 0.2, 1.0), 0.5, 3, 0.2, cl_fn=cl_4d, rule=rule
    )
    for levels, n in ((l3, 3), (l4, 4)):
        assert all(lv.grid.ndim == n and lv.pseudo_goals.any() for lv in levels)
        assert levels[-1].neighbors().shape == (levels[-1].grid.n_vertices, 2 * n)
        counts = hierarchy_counts(levels)
        assert counts.state_actions == 2 * n * counts.states
        assert counts.states < single_resolution_counts_of(levels).states
        if rule == "box":
            assert counts == hierarchy_counts_formula(levels)


def test_band_rule_keeps_the_four_dimensional_count_well_below_the_box_rule():
    args = ((10, 0, 0.2, -2), (18, 5, 0.6, 2), (2.0, 0.5, 0.2, 1.0), 0.5, 3, 0.2)
    box = build_hierarchy(*args, cl_fn=cl_4d, rule="box")
    band = build_hierarchy(*args, cl_fn=cl_4d, rule="band")
    assert hierarchy_counts(band).states < 0.8 * hierarchy_counts(box).states


# ---- validation ---------------------------------------------------------------------------------
def _build(**kw):
    args = dict(domain_lower=LOWER, domain_upper=UPPER, h1=0.5, g_f=0.2, M=3, goal=0.2, cl_fn=cl_2d)
    args.update(kw)
    return build_hierarchy(**args)


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        (dict(g_f=0.0), r"g_f=0\.0 must be a number in the open interval \(0, 1\)"),
        (dict(g_f=1.0), r"g_f=1\.0 must be"),
        (dict(g_f=1.5), r"g_f=1\.5 must be"),
        (dict(g_f=-0.2), r"g_f=-0\.2 must be"),
        (dict(g_f=float("nan")), r"g_f=nan must be"),
        (dict(M=0), r"M=0 must be an integer >= 1"),
        (dict(M=2.5), r"M=2\.5 must be an integer >= 1"),
        (dict(M=True), r"M=True must be an integer"),
        (dict(bands=[0.05, 0.01]), r"bands=\[0\.05, 0\.01\] has length 2; it must have M=3"),
        (dict(bands=[0.05, 0.0, 0.01]), r"bands\[1\]=0\.0 must be a finite number > 0"),
        (dict(delta1=-1.0), r"delta1=-1\.0 must be a finite number > 0"),
        (dict(h1=0.0), r"h1=0\.0 must be a finite number > 0"),
        (dict(h1=0.3), r"h\[0\]=0\.3 does not divide .*8\.0.*leaving 0\.2 over"),
        (dict(domain_upper=(10.0, 5.0)), r"lower\[0\]=10\.0 must be < upper\[0\]=10\.0"),
        (dict(rule="cells"), r"rule='cells' must be one of"),
        (dict(cl_scope="all"), r"cl_scope='all' must be one of"),
        (dict(goal=float("inf")), r"goal=inf must be a finite number"),
        (dict(cl_fn=None), r"cl_fn=None must be a callable"),
        (dict(cl_fn=lambda p: p), r"cl_fn=.* returned shape \(187, 2\) for points \(187, 2\)"),
        (dict(goal=0.9), r"goal=0\.9 is outside the c_l range \[0, 0\.566\]"),
        (dict(goal=-0.1), r"goal=-0\.1 is outside the c_l range"),
        (
            dict(bands=[0.05, 0.01, 1e-6], goal=0.2011),
            r"level j=3: the goal band \|c_l - 0\.2011\| <= 1e-06 \(bands\[2\]=1e-06\) holds no "
            r"vertex.*nearest c_l found is 0\.20\d* .* at \(\d",
        ),
        (
            dict(delta1=0.001, goal=0.2011),
            r"level j=1: the goal band .* <= 0\.001 \(delta1=0\.001 \(delta\^1=0\.001\)\).*"
            r"nearest c_l found is 0\.22 \(off by 0\.0189\) at \(10\.0, 2\.0\)",
        ),
    ],
)
def test_hierarchy_validation_names_the_setting_and_value(kwargs, pattern):
    with pytest.raises(ConfigError, match=pattern):
        _build(**kwargs)


def test_validation_happens_before_any_lift_is_computed():
    calls = []

    def counting_cl(p):
        calls.append(len(p))
        return cl_2d(p)

    with pytest.raises(ConfigError):
        _build(g_f=2.0, cl_fn=counting_cl)
    with pytest.raises(ConfigError):
        _build(bands=[0.1], cl_fn=counting_cl)
    assert calls == []
