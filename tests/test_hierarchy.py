"""Multiresolution hierarchy: schedule, pseudo-goals, refinement rules, counts, cross-level maps."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from multires_q.core.errors import ConfigError
from multires_q.discretization.crosslevel import covers, level_maps, locate
from multires_q.discretization.grid import (
    LEAVES_DOMAIN,
    LEAVES_REGION,
    GridLevel,
    single_resolution_counts,
)
from multires_q.discretization.hierarchy import (
    Level,
    build_hierarchy,
    hierarchy_counts,
    hierarchy_counts_formula,
    level_counts,
    make_schedule,
    pseudo_goals,
)
from multires_q.discretization.refine import refine
from multires_q.discretization.sparse import from_mask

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


# The paper's hierarchy on cl_2d, worked out by hand. A vertex is (i, k): thickness
# t = lower_t + i h, camber m = lower_m + k h; the band is closed, |c_l - 0.2| <= delta^j.
#
# Level 1 (h 0.5 on [10, 18] x [0, 5], band [0.15, 0.25]): the thickness term 0.002 (t - 10) adds
# 0 .. 0.016, so a camber row is in the band as a whole or not at all: m = 1.5 (c_l 0.165 .. 0.181)
# and m = 2.0 (0.220 .. 0.236), k = 3, 4, all i = 0..16; m = 1.0 (<= 0.126), 2.5 (>= 0.275) are out.
# The box widens k 3..4 by one step: m 1.0 .. 2.5, t 10 .. 18 (clipped); at h 0.1: 81 x 16.
LEVEL1_GOALS = {(i, k) for k in (3, 4) for i in range(17)}  # 2 x 17 = 34
# Level 2 (h 0.1 from (10, 1.0), band [0.19, 0.21]): c_l = 0.11 m + 0.0002 i, i = 0..80.
#   m = 1.6 (k 6): 0.176 + 0.0002 i >= 0.19 -> i >= 70: i = 70..80  (11)
#   m = 1.7 (k 7): 0.187 + 0.0002 i >= 0.19 -> i >= 15: i = 15..80  (66; 0.203 at i = 80)
#   m = 1.8 (k 8): 0.198 + 0.0002 i <= 0.21 -> i <= 60: i = 0..60   (61)
#   m = 1.9 (k 9): 0.209 + 0.0002 i <= 0.21 -> i <= 5:  i = 0..5    (6)
#   m = 1.5 (at most 0.181) and m = 2.0 (at least 0.22) are out. 11 + 66 + 61 + 6 = 144.
# The box widens k 6..9 by one step: m 1.5 .. 2.0, t 10 .. 18; at h 0.02: 401 x 26.
LEVEL2_GOALS = (
    {(i, 6) for i in range(70, 81)}
    | {(i, 7) for i in range(15, 81)}
    | {(i, 8) for i in range(61)}
    | {(i, 9) for i in range(6)}
)
# Level 3 (h 0.02 from (10, 1.5), band [0.198, 0.202]): c_l = 0.165 + 0.0022 k + 0.00004 i; times
# 25000 the band is 825 <= 55 k + i <= 925, with i in 0..400:
#   k = 8: i 385..400 (16), k = 9: 330..400 (71), k = 10..15: 825 - 55 k .. 925 - 55 k (101 each),
#   k = 16: 0..45 (46); k = 7 needs i >= 440 and k = 17 i <= -10. 16 + 71 + 6 x 101 + 46 = 739.
LEVEL3_GOALS = {
    (i, k) for k in range(8, 17) for i in range(max(0, 825 - 55 * k), min(400, 925 - 55 * k) + 1)
}
# Band rule, level 3: the fine vertices within 0.1 (one level-2 step) on both axes of a level-2
# pseudo-goal. The level-2 goal rows span t in [17.0, 18] (m 1.6), [11.5, 18] (1.7), [10, 16]
# (1.8), [10, 10.5] (1.9); a fine row m takes the rows within 0.1 of it, each widened by 0.1 in t
# (clipped to [10, 18]). In fine indices (i = (t - 10) / 0.02, k = (m - 1.5) / 0.02):
#   k 0..4   (m 1.50 .. 1.58): row 1.6           -> t [16.9, 18]  i 345..400 (56)
#   k 5..9   (m 1.60 .. 1.68): rows 1.6, 1.7     -> t [11.4, 18]  i 70..400  (331)
#   k 10..15 (m 1.70 .. 1.80): rows 1.7, 1.8 (+) -> t [10, 18]    i 0..400   (401)
#   k 16..20 (m 1.82 .. 1.90): rows 1.8, 1.9     -> t [10, 16.1]  i 0..305   (306)
#   k 21..25 (m 1.92 .. 2.00): row 1.9           -> t [10, 10.6]  i 0..30    (31)
# 5 x 56 + 5 x 331 + 6 x 401 + 5 x 306 + 5 x 31 = 6026 of the box's 401 x 26 = 10426.
BAND_LEVEL3_ROWS = (
    [(345, 400)] * 5 + [(70, 400)] * 5 + [(0, 400)] * 6 + [(0, 305)] * 5 + [(0, 30)] * 5
)


def band_level3_region(i, k):
    """bool: the level-3 vertex (i, k) of paper("band") is in its region (hand table above)."""
    lo, hi = np.array(BAND_LEVEL3_ROWS).T
    return (lo[k] <= i) & (i <= hi[k])


def goal_set(level):
    """The level's pseudo-goals as a set of lattice multi-indices (i, k)."""
    return {tuple(ik) for ik in level.grid.multi_index(np.flatnonzero(level.pseudo_goals)).tolist()}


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
    assert levels[2].grid.upper == pytest.approx((18.0, 2.0))
    assert [lv.goal_band for lv in levels] == pytest.approx([0.05, 0.01, 0.002])
    expected = (LEVEL1_GOALS, LEVEL2_GOALS, LEVEL3_GOALS)
    assert [len(goals) for goals in expected] == [34, 144, 739]
    for lv, goals in zip(levels, expected, strict=True):
        assert goal_set(lv) == goals


def test_paper_counts_by_formula_and_enumeration_agree_and_beat_single_resolution():
    # 17 x 11 + 81 x 16 + 401 x 26 = 187 + 1296 + 10426 = 11909, less the coarse vertices each
    # finer box repeats (Eq. 8): 17 x 4 of level 1 in [10, 18] x [1, 2.5], 81 x 6 of level 2 in
    # [10, 18] x [1.5, 2]: 11909 - 68 - 486 = 11355 states, 4 x 11355 = 45420 pairs. Single
    # resolution at 0.02: 401 x 251 = 100651.
    levels = paper()
    assert [c.states for c in level_counts(levels)] == [187, 1296, 10426]
    assert hierarchy_counts(levels) == hierarchy_counts_formula(levels) == (11355, 45420)
    assert single_resolution_counts(LOWER, UPPER, levels[-1].grid.h) == (100_651, 402_604)


def test_band_rule_counts_on_the_paper_settings():
    # Level 2 is within 0.5 of the level-1 goal rows m = 1.5, 2.0: all of its box (1296). Level 3:
    # 6026 (BAND_LEVEL3_ROWS). Shared: the 68 level-1 vertices of box 2, and the level-2 vertices
    # (t a multiple of 0.1, m = 1.5 .. 2.0) in region 3: 12 + 67 + 81 + 81 + 62 + 7 = 310 (rows
    # m = 1.5 .. 2.0: t from 16.9, from 11.4, all, all, up to 16.1, up to 10.6). Level 1 meets
    # level 3 only inside level 2. 187 + 1296 + 6026 - 68 - 310 = 7131.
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


def region_mask(lv) -> np.ndarray:
    """The level's states as a dense mask over its frame's box (small test levels only)."""
    mask = np.zeros(lv.grid.n_vertices, dtype=bool)
    mask[lv.states.codes] = True
    return mask


def test_c_l_is_solved_only_at_the_states_that_exist():
    calls = []

    def counting_cl(p):
        calls.append(len(p))
        return cl_2d(p)

    levels = paper("band", cl_fn=counting_cl)
    lv = levels[2]
    assert calls == [187, 1296, 6026]  # the band's states only: level 2's is its whole box
    assert lv.grid.n_vertices == 10426 and lv.n_states == 6026 and not lv.is_box
    assert lv.cl.shape == lv.pseudo_goals.shape == (6026,) and np.all(np.isfinite(lv.cl))
    np.testing.assert_array_equal(lv.cl, cl_2d(lv.coords()))
    box = paper("box")[2]  # the box rule on the same frame: the band is a subset, same values
    assert box.grid == lv.grid and box.is_box
    np.testing.assert_array_equal(box.cl[lv.states.codes], lv.cl)
    np.testing.assert_array_equal(box.pseudo_goals[lv.states.codes], lv.pseudo_goals)


# ---- properties of refinement -------------------------------------------------------------------
goals = st.floats(0.05, 0.5)
int_g_f = st.sampled_from([0.5, 0.25, 0.2])
rules = st.sampled_from(["box", "band"])


@FAST
@given(goals, int_g_f, rules, st.integers(2, 3))
def test_refinement_contains_pseudo_goals_and_the_coarse_vertices_it_overlaps(goal, g_f, rule, M):
    levels = paper(rule, goal=goal, g_f=g_f, M=M, delta1=0.06)
    for coarse, fine in zip(levels[:-1], levels[1:], strict=True):
        pg_x = coarse.coords(np.flatnonzero(coarse.pseudo_goals))
        k = fine.grid.index(pg_x, snap="exact")  # every pseudo-goal is a fine vertex...
        assert np.all(fine.states.lookup(fine.grid.multi_index(k)) >= 0)  # ...and a state there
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
    pg = coarse.coords(np.flatnonzero(coarse.pseudo_goals))  # [P, 2]
    v = fine.grid.vertices()
    d = np.abs(v[:, None, :] - pg[None, :, :]) / np.array(coarse.grid.h)
    brute = np.any(np.all(d <= 1 + 1e-9, axis=-1), axis=1)
    assert np.array_equal(region_mask(fine), brute)
    i, k = fine.grid.multi_index(np.arange(fine.grid.n_vertices)).T
    assert np.array_equal(region_mask(fine), band_level3_region(i, k))  # the hand table
    assert fine.n_states == 6026


def test_non_integer_refinement_factor_counts_only_coinciding_vertices():
    levels = paper(g_f=0.3)  # h = 0.5, 0.15, 0.045: no shared lattice
    total = sum(lv.n_states for lv in levels)
    keys = [{tuple(v) for v in np.round(lv.grid.vertices(), 7)} for lv in levels]
    union = set().union(*keys)
    assert hierarchy_counts(levels).states == len(union) < total
    # By hand. Level 2 is 54 x 11 (below). Its goals (band 0.015: c_l 0.185 .. 0.215, c_l =
    # 0.11 m + 0.0003 i) lie on m = 1.6, 1.75, 1.9, so box 3 starts at (10, 1.45); 7.95 / 0.045
    # and 0.6 / 0.045 are not whole, so it takes ceil: 177 and 14 steps, extended upward past
    # box 2 (t to 17.965, m to 2.08) but inside the domain: 178 x 15. Total 187 + 594 + 2670 =
    # 3451. Shared: levels 1-2, 6 x 2 = 12 (below); levels 2-3 where 0.045 a = 0.15 b (t: a =
    # 0, 10, .., 170, 18 of them) and 1.45 + 0.045 a = 1 + 0.15 b (m: a = 0, 10: m = 1.45, 1.9),
    # 18 x 2 = 36; levels 1-3 none on the camber axis (9 a = 100 n - 290 has no a in 0..14).
    assert [lv.grid.shape for lv in levels] == [(17, 11), (54, 11), (178, 15)]
    assert levels[2].grid.lower == pytest.approx((10.0, 1.45))
    assert levels[2].grid.upper == pytest.approx((17.965, 2.08))
    assert total == 3451 and hierarchy_counts(levels) == (3451 - 12 - 36, 4 * 3403)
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
        assert np.all((tgt >= 0) & (tgt < levels[j + 1].n_states))
        gap = np.abs(levels[j + 1].coords(tgt) - levels[j].coords(pg))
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
            levels[j + 1].coords(maps.up[j][pg]), levels[j].coords(np.flatnonzero(pg))
        )
    # Down maps by hand (regions 1 and 2 are whole boxes under both rules, see the band counts):
    # the nearest coarse vertex, coarse spacing = 5 fine spacings, so a fine index a maps to
    # round(a / 5) = (a + 2) // 5 (never a tie). Level 3 (i, k) at (10 + 0.02 i, 1.5 + 0.02 k)
    # -> level 2 (81 x 16 from (10, 1.0)): ((i + 2) // 5, 5 + (k + 2) // 5). Level 2 (i, k) at
    # (10 + 0.1 i, 1.0 + 0.1 k) -> level 1 (17 x 11 from (10, 0)): ((i + 2) // 5, 2 + (k + 2) // 5).
    for j, width, offset in ((2, 16, 5), (1, 11, 2)):
        i, k = levels[j].states.keys.T  # each state's lattice index on its level's box
        expected = width * ((i + 2) // 5) + offset + (k + 2) // 5
        assert maps.down[j].dtype == np.int32
        np.testing.assert_array_equal(maps.down[j], expected)
    # e.g. (10.04, 1.56) -> (10.0, 1.6) and (10.06, 1.5) -> (10.1, 1.5) on level 2 (both are
    # states of level 3 under the box rule; the band leaves them out)
    there = levels[2].snap([[10.04, 1.56], [10.06, 1.5]])
    if rule == "box":
        assert maps.down[2][there].tolist() == [6, 21]
    else:
        assert there.tolist() == [-1, -1]


def test_down_map_is_the_nearest_region_vertex_under_a_mask():
    # With M = 4 the coarse side of the last map is level 3, whose band region is a real mask
    # (6026 of 10426 vertices); regions 1 and 2 are whole boxes and would test no mask at all.
    levels = paper("band", M=4)
    fine, coarse = levels[3], levels[2]
    assert coarse.n_states == 6026 and coarse.grid.n_vertices == 10426
    sample = fine.grid.vertices()[::97]  # points of level 4's box, in and out of its band
    assert (coarse.snap(sample) < 0).sum() > 50  # plain snapping misses these
    # brute force over the level-3 states, in lattice units
    cu = coarse.grid.lattice_coords(coarse.coords())
    fu = coarse.grid.lattice_coords(sample)
    best = ((fu[:, None, 0] - cu[None, :, 0]) ** 2 + (fu[:, None, 1] - cu[None, :, 1]) ** 2).min(1)
    got = coarse.nearest(sample)
    assert np.all((got >= 0) & (got < coarse.n_states))
    got_d = ((fu - coarse.grid.lattice_coords(coarse.coords(got))) ** 2).sum(-1)
    np.testing.assert_allclose(got_d, best)
    np.testing.assert_array_equal(level_maps(levels).down[3], coarse.nearest(fine.coords()))


def test_down_map_skips_coarse_vertices_outside_the_region_by_hand():
    # Coarse: x = 0, 1, 2, 3, 4 with states {0, 3, 4} (state indices 0, 1, 2); fine: x = 0, 0.4,
    # .., 4.0, all states. Nearest state: x <= 1.2 -> x = 0 (plain snapping would give 1 at 0.8
    # and 1.2), 1.6 .. 3.2 -> x = 3 (|1.6 - 3| = 1.4 < 1.6; 2.0 and 2.4 would snap to 2), 3.6 and
    # 4.0 -> x = 4.
    coarse_grid, fine_grid = GridLevel((0.0,), (4.0,), 1.0), GridLevel((0.0,), (4.0,), 0.4)
    coarse_states = from_mask(coarse_grid, np.array([True, False, False, True, True]))
    coarse = Level(1, coarse_states, np.zeros(3), 0.0, 0.1, np.arange(3) == 2)
    fine = Level(2, from_mask(fine_grid, None, (0.0,), (4.0,)), np.zeros(11), 0.0, 0.1,
                 np.arange(11) == 10)
    maps = level_maps([coarse, fine])
    assert maps.down[1].tolist() == [0, 0, 0, 0, 1, 1, 1, 1, 1, 2, 2]
    assert maps.up[0].tolist() == [-1, -1, 10]  # the goal x = 4 is fine state 10
    with pytest.raises(ConfigError, match=r"must both have shape \(3,\), one entry per state"):
        Level(1, coarse_states, np.zeros(5), 0.0, 0.1, np.arange(5) == 4)


@pytest.mark.parametrize("rule", ["box", "band"])
def test_locate_picks_the_finest_covering_level(rule):
    levels = paper(rule)
    fine_v = levels[2].coords()
    li, vi = locate(levels, fine_v)
    assert np.all(li == 2)
    np.testing.assert_allclose(levels[2].coords(vi), fine_v)
    li, vi = locate(levels, np.array([[12.0, 0.25], [12.0, 1.2], [18.0, 5.0]]))
    assert li.tolist() == [0, 1, 0] and li.dtype == np.int32
    rng = np.random.default_rng(0)
    pts = rng.uniform(LOWER, UPPER, size=(500, 2))
    li, vi = locate(levels, pts)
    # The finest covering level by hand: box 2 is m in [1, 2.5] (whole region under both rules),
    # box 3 is m in [1.5, 2]; under the band rule level 3 covers a point only when its nearest
    # level-3 vertex, (round((t - 10) / 0.02), round((m - 1.5) / 0.02)), is in BAND_LEVEL3_ROWS.
    t, m = pts.T
    in_box3 = (1.5 <= m) & (m <= 2.0)
    if rule == "band":
        i3, k3 = np.rint((t - 10.0) / 0.02).astype(int), np.rint((m - 1.5) / 0.02).astype(int)
        in_box3 &= band_level3_region(i3, np.clip(k3, 0, 25))
    expected = np.where(in_box3, 2, np.where((1.0 <= m) & (m <= 2.5), 1, 0))
    np.testing.assert_array_equal(li, expected)
    assert set(np.unique(li)) == {0, 1, 2}
    for j, lv in enumerate(levels):
        sel = li == j
        assert np.all(covers(lv, pts[sel]))
        assert np.all(np.abs(lv.coords(vi[sel]) - pts[sel]) <= np.array(lv.grid.h) / 2 + 1e-12)


# ---- N-D ----------------------------------------------------------------------------------------
# By hand, g_f = 0.5, goal 0.2, bands 0.05, 0.025, 0.0125. The extra axes add at most
# 0.05 (p - 0.4)^2 <= 0.002 (3-D) and 2 pi a deg = 0.1096623 a (4-D, s = pi^2 / 90).
#
# 3-D, h1 = (1, 0.5, 0.1) on [10, 18] x [0, 5] x [0.2, 0.6]: level 1 is 9 x 11 x 5 = 495. Its
# goals are the camber rows m = 1.5, 2.0, whole in (t, p) (c_l 0.165 .. 0.183, 0.220 .. 0.238),
# so box 2 is m 1 .. 2.5, all t and p: at (0.5, 0.25, 0.05), 17 x 7 x 9 = 1071. Level-2 goals
# (band 0.175 .. 0.225) lie on m = 1.5 (t = 18 reaches 0.181), 1.75 (all, 0.1925 .. 0.2105) and
# 2.0 (t = 10, p = 0.4 gives 0.22), so box 3 is m 1.25 .. 2.25, all t and p: at (0.25, 0.125,
# 0.025), 33 x 9 x 17 = 5049. Eq. 8: 495 + 1071 + 5049 - 9 x 4 x 5 - 17 x 5 x 9 = 5670.
# Single resolution at the finest h: 33 x 41 x 17 = 23001.
#
# 4-D, h1 = (2, 0.5, 0.2, 1) on ... x [-2, 2]: level 1 is 5 x 11 x 3 x 5 = 825. Its goals are
# whole (t, p) planes at (a, m) = (-2; 3.5, 4), (-1; 2.5, 3), (0; 1.5, 2), (1; 0.5, 1), (2; 0)
# (e.g. a = 2, m = 0: 0.2193 .. 0.2373), so box 2 is m 0 .. 4.5, all else: at (1, 0.25, 0.1,
# 0.5), 9 x 19 x 5 x 9 = 7695. Level-2 goals reach m = 0 (a = 2, t = 10, p = 0.4: 0.2193) and
# m = 4.0 (a = -2: 0.44 - 0.2193 = 0.2207; m = 4.25 gives 0.2482), and cover all t, p, a (a = 0,
# m = 1.75 is 0.1925 .. 0.2105), so box 3 is m 0 .. 4.25: at (0.5, 0.125, 0.05, 0.25),
# 17 x 35 x 9 x 17 = 91035. Eq. 8: 825 + 7695 + 91035 - 5 x 10 x 3 x 5 - 9 x 18 x 5 x 9 = 91515.
# Single resolution: 17 x 41 x 9 x 17 = 106641.
#
# Band rule, 3-D: region 2 is box 2 (the goal rows are whole). Region 3 holds the fine rows
# m = 1.5 .. 2.0 whole (within 0.25 of the whole m = 1.75 goal row), 5 x 33 x 17 = 2805, and
# two rows each next to m = 1.5 and m = 2.0 restricted to within (0.5, 0.05) in (t, p) of that
# row's goals: m = 1.5 needs t >= 14, 14.5, 15, 15, 15 at p = 0.2, .25, .3, .35, .4 (mirror
# above 0.4), so the fine p rows reach down to t = 13.5 (6 rows, 19 t), 14 (4, 17), 14.5 (7, 15):
# 287; m = 2.0 allows t <= 11.5, 11.5, 12, 12, 12.5, so up to t = 12 (4 rows, 9 t), 12.5 (8, 11),
# 13 (5, 13): 189. 2805 + 2 x 287 + 2 x 189 = 3757. Shared with level 2 (t step 0.5, p step
# 0.05): 3 x 17 x 9 whole rows + 82 + 55 = 596, with level 1: 180. 495 + 1071 + 3757 - 180 - 596
# = 4547. 4-D: region 2 is every (t, p) for the (m, a) within (0.5, 1) of a level-1 goal pair:
# 11 + 11 + 15 + 11 + 15 + 11 + 11 + 7 + 7 = 99 (a = -2, -1.5, .., 2) of them, 99 x 9 x 5 = 4455.
ND_BY_HAND = {
    ("box", 3): ([495, 1071, 5049], 5670, 23001),
    ("box", 4): ([825, 7695, 91035], 91515, 106641),
    ("band", 3): ([495, 1071, 3757], 4547, 23001),
    ("band", 4): ([825, 4455, None], None, 106641),  # level 3 not worked out by hand
}


@pytest.mark.parametrize("rule", ["box", "band"])
def test_three_and_four_dimensional_hierarchies_build(rule):
    l3 = build_hierarchy(
        (10, 0, 0.2), (18, 5, 0.6), (1.0, 0.5, 0.1), 0.5, 3, 0.2, cl_fn=cl_3d, rule=rule
    )
    l4 = build_hierarchy(
        (10, 0, 0.2, -2), (18, 5, 0.6, 2), (2.0, 0.5, 0.2, 1.0), 0.5, 3, 0.2, cl_fn=cl_4d, rule=rule
    )
    box_shapes = {
        3: [(9, 11, 5), (17, 7, 9), (33, 9, 17)],
        4: [(5, 11, 3, 5), (9, 19, 5, 9), (17, 35, 9, 17)],
    }
    for levels, n in ((l3, 3), (l4, 4)):
        per_level, total, single = ND_BY_HAND[rule, n]
        assert all(lv.grid.ndim == n and lv.pseudo_goals.any() for lv in levels)
        assert [lv.grid.shape for lv in levels] == box_shapes[n]
        assert levels[-1].neighbors().shape == (levels[-1].n_states, 2 * n)
        states = [c.states for c in level_counts(levels)]
        for got, want in zip(states, per_level, strict=True):
            assert want is None or got == want
        counts = hierarchy_counts(levels)
        if total is not None:
            assert counts == (total, 2 * n * total)
        else:  # a strict subset of the box rule's last level (91035), and fewer states in all
            assert states[2] < 91035 and counts.states < 91515
        single_counts = single_resolution_counts(levels[0].domain_lower, levels[0].domain_upper,
                                                 levels[-1].grid.h)
        assert single_counts == (single, 2 * n * single)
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
