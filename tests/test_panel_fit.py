"""The lattice fit of lift tables (`multires_q.aero.fit`): exact pieces, verification,
fallback, and the real panel table against direct solves."""

import numpy as np
import pytest

from multires_q.aero import cache, panel
from multires_q.aero import fit as panel_fit
from multires_q.core.errors import ConfigError


def _lattice(t_range, m_range, nt, nm, p=0.4):
    t, m = np.meshgrid(np.linspace(*t_range, nt), np.linspace(*m_range, nm), indexing="ij")
    return np.column_stack([t.ravel(), m.ravel(), np.full(t.size, p)])


def _solver(a_cos, a_sin, calls):
    """A fake direct solver: closed-form coefficients, recording every shape it is asked for."""
    def solve(shapes):
        calls.append(len(shapes))
        k = len(shapes)
        return (a_cos(shapes), a_sin(shapes), np.full(k, 10.0), np.full(k, 1e-15))
    return solve


def test_chebyshev_points_and_weights_interpolate_polynomials_exactly():
    nodes = panel_fit.chebyshev_points(9, 10.0, 18.0)
    assert nodes[0] == 10.0 and nodes[-1] == 18.0 and np.all(np.diff(nodes) > 0)
    x = np.linspace(10.0, 18.0, 101)
    b = panel_fit.basis(x, nodes, panel_fit._chebyshev_weights(9))
    np.testing.assert_allclose(b.sum(axis=1), 1.0, rtol=0, atol=1e-14)
    poly = np.polynomial.Polynomial([3.0, -1.0, 0.5, 0.01, -2e-3, 1e-4, 0, 0, 1e-7])  # degree 8
    np.testing.assert_allclose(b @ poly(nodes), poly(x), rtol=1e-12)
    # Exact at the nodes themselves (the barycentric formula's 0/0 is replaced by the node).
    assert np.array_equal(panel_fit.basis(nodes, nodes, panel_fit._chebyshev_weights(9)),
                          np.eye(9))


def test_an_axis_with_few_values_uses_them_as_nodes():
    values = np.array([1.3, 1.5, 1.3, 1.7, 1.5])
    nodes, weights = panel_fit.axis_nodes(np.unique(values), 9)
    assert np.array_equal(nodes, [1.3, 1.5, 1.7])
    # General barycentric weights of 3 points reproduce a parabola.
    x = np.linspace(1.3, 1.7, 7)
    np.testing.assert_allclose(panel_fit.basis(x, nodes, weights) @ (nodes**2), x**2, rtol=1e-13)
    assert len(panel_fit.axis_nodes(np.linspace(0, 1, 50), 9)[0]) == 9


def test_a_smooth_table_is_fitted_within_tol_from_few_solves():
    shapes = _lattice((10.0, 18.0), (0.0, 5.0), 81, 26)  # 2,106 shapes
    f_cos = lambda s: np.sin(0.1 * s[:, 0]) * np.exp(0.05 * s[:, 1])  # noqa: E731
    f_sin = lambda s: 6.0 + 0.04 * s[:, 0] * s[:, 1]  # noqa: E731
    calls = []
    a_cos, a_sin, piv, berr, report = panel_fit.fitted_coefficients(
        shapes, _solver(f_cos, f_sin, calls))
    assert calls == [9 * 9 + panel_fit.FIT_CHECKS] and report.solves == calls[0]
    assert report.fitted_shapes == len(shapes) and report.groups_fitted == 1
    assert report.points_per_axis == ((9, 9),)
    err = np.abs(a_cos - f_cos(shapes)) + np.abs(a_sin - f_sin(shapes))
    assert np.max(err) <= panel_fit.FIT_TOL and report.max_check_error <= panel_fit.FIT_TOL
    assert np.all(piv == 10.0) and np.all(berr == 1e-15)


def test_a_rough_table_falls_back_to_direct_solves_exactly():
    shapes = _lattice((10.0, 18.0), (0.0, 5.0), 81, 26)
    f = lambda s: np.abs(s[:, 0] - 14.03)  # noqa: E731  a kink: no polynomial verifies
    calls = []
    a_cos, a_sin, _, _, report = panel_fit.fitted_coefficients(shapes, _solver(f, f, calls))
    # 9, 17 and 33 points per axis tried (each verified by 32 checks), then every shape.
    checks = panel_fit.FIT_CHECKS
    assert calls == [81 + checks, 17 * 17 + checks, 33 * 26 + checks, len(shapes)]
    assert report.fitted_shapes == 0 and report.groups_direct == 1
    assert np.array_equal(a_cos, f(shapes)) and np.array_equal(a_sin, f(shapes))


def test_groups_are_per_p_and_small_groups_are_solved_directly():
    big = _lattice((10.0, 18.0), (1.0, 2.0), 64, 17, p=0.4)  # 1,088 shapes
    small = _lattice((10.0, 18.0), (1.0, 2.0), 10, 5, p=0.5)  # 50 shapes
    shapes = np.concatenate([small, big])
    f = lambda s: np.cos(0.2 * s[:, 0]) + s[:, 1] * s[:, 2]  # noqa: E731
    calls = []
    a_cos, _, _, _, report = panel_fit.fitted_coefficients(shapes, _solver(f, f, calls))
    assert report.groups_fitted == 1 and report.groups_direct == 1
    assert report.fitted_shapes == len(big)
    assert np.array_equal(a_cos[: len(small)], f(small))  # solved, not fitted
    assert np.max(np.abs(a_cos[len(small):] - f(big))) <= panel_fit.FIT_TOL


@pytest.mark.parametrize("kwargs, name", [({"tol": 0.0}, "panel.fit_tol"),
                                          ({"tol": float("nan")}, "panel.fit_tol"),
                                          ({"checks": 0}, "panel.fit_checks"),
                                          ({"min_shapes": True}, "panel.fit_min_shapes"),
                                          ({"points": (9, 5)}, "points per axis")])
def test_bad_fit_settings_name_the_setting(kwargs, name):
    with pytest.raises(ConfigError, match=name):
        panel_fit.fitted_coefficients(np.zeros((1, 3)), lambda s: None, **kwargs)


def test_the_panel_table_fit_matches_direct_solves_on_a_lattice():
    """1,071 shapes of a level-3-like box at two angles: fit vs direct solve of every shape."""
    shapes = _lattice((10.0, 18.0), (1.3, 1.7), 153, 7)
    pts = np.concatenate([np.column_stack([shapes, np.full(len(shapes), a)]) for a in (0.0, 4.0)])
    fitted, report = panel.lift_table_report(pts)
    direct, none = panel.lift_table_report(pts, fit=False)
    assert none is None and report.fitted_shapes == len(shapes) == report.shapes
    assert report.solves == 9 * 7 + panel_fit.FIT_CHECKS  # m has 7 values: its own nodes
    assert np.max(np.abs(fitted - direct)) <= panel_fit.FIT_TOL
    assert 0.0 < report.max_check_error <= panel_fit.FIT_TOL


# Max |fit - direct c_l| on the default level-3 box, measured: 6.1e-11 (alpha 0), 1.1e-10
# (4 deg), 3.4e-11 (-3 deg) at the test's 64 held-out shapes; over all 8,421 vertices against
# the compiled direct solver 7.6e-11, 1.3e-10, 4.9e-11 (the direct solves' own noise floor,
# cond(A) ~ 1e4). FIT_TOL (1e-9) bounds |a_cos err| + |a_sin err| at the verification
# solves, any alpha; this pins what the fit actually gives, with under 2x headroom.
LEVEL3_FIT_BOUND = 2e-10


def test_the_fit_on_the_default_level_3_box_matches_held_out_direct_solves():
    """The default run's level 3 as the golden run pins it (t 10-18, m 1.3-1.7 at 0.02: 8,421
    vertices; p and alpha = 0 from the default config, and alpha = 4, -3 deg): one fitted
    table for the three angles (9 x 9 nodes, the angles share each shape's solve), against
    direct solves of 64 shapes drawn from the box off the interpolation nodes (the fit is not
    built from them: the 32 verification solves only accept or reject it)."""
    import json
    from pathlib import Path

    from multires_q.discretization.grid import GridLevel
    from multires_q.settings import schema

    golden = Path(__file__).resolve().parent / "golden" / "default_run.json"
    lv3 = json.loads(golden.read_text())["levels"][2]
    grid = GridLevel(tuple(lv3["lower"]), tuple(lv3["upper"]), tuple(lv3["spacing"]))
    tm = grid.vertices()
    assert len(tm) == lv3["states"] == 401 * 21  # a whole box (the default rule)
    airfoil = schema.Config().airfoil
    alphas = (airfoil.alpha_deg, 4.0, -3.0)
    assert alphas[0] == 0.0

    def points(rows):  # [angles * rows, 4], angle-major
        p = np.full(len(rows), airfoil.camber_position)
        return np.concatenate([np.column_stack([tm[rows], p, np.full(len(rows), a)])
                               for a in alphas])

    fitted, report = panel.lift_table_report(points(np.arange(len(tm))))
    assert report.fitted_shapes == len(tm) and report.points_per_axis == ((9, 9),)
    t_nodes = panel_fit.chebyshev_points(9, lv3["lower"][0], lv3["upper"][0])
    m_nodes = panel_fit.chebyshev_points(9, lv3["lower"][1], lv3["upper"][1])
    on_node = (np.isclose(tm[:, 0, None], t_nodes, rtol=0, atol=1e-9).any(1)
               & np.isclose(tm[:, 1, None], m_nodes, rtol=0, atol=1e-9).any(1))
    held = np.random.default_rng(1).choice(np.flatnonzero(~on_node), 64, replace=False)
    direct, _ = panel.lift_table_report(points(held), fit=False)
    err = np.abs(fitted.reshape(len(alphas), -1)[:, held] - direct.reshape(len(alphas), -1))
    assert err.max() <= LEVEL3_FIT_BOUND, dict(zip(alphas, err.max(axis=1), strict=True))
    assert err.max() > 0  # held out: the fit is not the direct solve itself there


def test_angles_share_one_solve_per_shape_bit_for_bit():
    shapes = _lattice((10.0, 18.0), (0.0, 5.0), 3, 3)
    per_angle = [np.column_stack([shapes, np.full(9, a)]) for a in (-3.0, 0.0, 5.0)]
    together = panel.lift_table(np.concatenate(per_angle), fit=False)
    alone = np.concatenate([panel.lift_table(p, fit=False) for p in per_angle])
    assert np.array_equal(together, alone)


def _old_direct_key(points):
    """cache.cache_key of a direct table as it was before host solves existed."""
    import hashlib
    import json

    pts = np.ascontiguousarray(points, dtype=np.float64)
    h = hashlib.sha256()
    h.update(cache.CACHE_FORMAT.encode())
    h.update(json.dumps(panel.method_description(fit=False), sort_keys=True).encode())
    h.update(str(pts.shape).encode())
    h.update(pts.tobytes())
    return h.hexdigest()


def test_the_cache_key_separates_fitted_from_direct_tables_and_keeps_old_direct_keys():
    pts = np.array([[12.0, 2.0, 0.4, 0.0]])
    direct = cache.cache_key(pts, n_panels=(64, 128), fit=False)
    assert direct != cache.cache_key(pts, n_panels=(64, 128))  # fit=True by default
    assert direct != cache.cache_key(pts, n_panels=(64, 128), fit_tol=1e-8)
    assert "fit" not in panel.method_description(fit=False)  # the key direct tables had
    # ... and still have unless the host solves them (a few shapes: a new key)
    big = panel.HOST_MAX_SOLVES + 1
    assert panel.method_description(fit=False, shapes=big) == panel.method_description(fit=False)
    assert panel.method_description(fit=False, shapes=3)["solver"] == "host/v1"
    many = np.column_stack([np.linspace(10, 18, big), np.full(big, 2.0), np.full(big, 0.4),
                            np.zeros(big)])
    assert cache.cache_key(many, fit=False) == _old_direct_key(many)
    assert cache.cache_key(pts, fit=False) != _old_direct_key(pts)


def test_config_rejects_a_bad_fit_setting():
    import dataclasses

    from multires_q.settings import schema, validation

    cfg = schema.Config()
    bad = dataclasses.replace(cfg, panel=dataclasses.replace(cfg.panel, fit_tol=-1.0))
    with pytest.raises(ConfigError, match="panel.fit_tol"):
        validation.validate(bad)
