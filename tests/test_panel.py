"""Doublet panel solver against exact answers and an independent (Hess-Smith) reference."""

import itertools
import re

import jax

jax.config.update("jax_enable_x64", True)

import chex  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from multires_q.aero import (  # noqa: E402
    batches,
    panel,
    pool,  # noqa: E402
    solver,
)
from multires_q.aero.airfoil import naca4_nodes  # noqa: E402
from multires_q.core.errors import ConfigError  # noqa: E402

GOAL_BAND = 0.002  # the paper's final goal band: the accuracy the default method must meet


def hess_smith_cl(nodes, alpha_deg, chord=1.0):
    """Independent reference: constant sources + uniform vorticity (Hess-Smith), plain NumPy."""
    nodes = np.asarray(nodes, dtype=np.float64)
    a, b = nodes[:-1], nodes[1:]
    d = b - a
    length = np.hypot(d[:, 0], d[:, 1])
    cs, sn = d[:, 0] / length, d[:, 1] / length
    mid = 0.5 * (a + b)
    n = len(mid)
    ra, rb = a[None] - mid[:, None], b[None] - mid[:, None]
    cross = ra[..., 0] * rb[..., 1] - ra[..., 1] * rb[..., 0]
    angle = np.arctan2(cross, np.sum(ra * rb, axis=-1))
    np.fill_diagonal(angle, np.pi)  # own panel, limit from outside
    logr = np.log(np.hypot(ra[..., 0], ra[..., 1]) / np.hypot(rb[..., 0], rb[..., 1]))
    np.fill_diagonal(logr, 0.0)
    u, v = logr / (2 * np.pi), angle / (2 * np.pi)  # unit source panel, panel-local frame

    def project(ul, vl):  # local -> global -> (tangent_i, outward normal_i)
        gx, gy = ul * cs[None] - vl * sn[None], ul * sn[None] + vl * cs[None]
        return gx * cs[:, None] + gy * sn[:, None], -gx * sn[:, None] + gy * cs[:, None]

    src_t, src_n = project(u, v)
    vor_t, vor_n = project(v, -u)  # clockwise unit vortex sheet
    ua, va = np.cos(np.deg2rad(alpha_deg)), np.sin(np.deg2rad(alpha_deg))
    m, rhs = np.zeros((n + 1, n + 1)), np.zeros(n + 1)
    m[:n, :n], m[:n, n], rhs[:n] = src_n, vor_n.sum(1), ua * sn - va * cs
    # Kutta: equal and opposite tangential velocity on the two TE panels.
    m[n, :n], m[n, n] = src_t[0] + src_t[-1], vor_t[0].sum() + vor_t[-1].sum()
    rhs[n] = -((ua * cs[0] + va * sn[0]) + (ua * cs[-1] + va * sn[-1]))
    gamma = np.linalg.solve(m, rhs)[n]
    return 2.0 * gamma * length.sum() / chord


def hess_smith_reference(t, m, p, alpha, n=800):
    """Hess-Smith at n and 2n panels, extrapolated with its measured first-order convergence."""
    c1 = hess_smith_cl(naca4_nodes(t, m, p, n), alpha)
    c2 = hess_smith_cl(naca4_nodes(t, m, p, 2 * n), alpha)
    return 2 * c2 - c1


_solve = jax.jit(solver.solve_airfoil, static_argnames=("n_panels", "closed_te"))
doublet_reference = solver.reference_lift  # 640/1280 panels, Richardson with order 1.8


def karman_trefftz(zeta_c, n, n_panels, b=1.0):
    """Nodes (clockwise from lower TE), circle radius R, beta and circle angles of a K-T section."""
    radius = abs(b - zeta_c)
    beta = np.arctan2(zeta_c.imag, b - zeta_c.real)
    theta = -beta - np.linspace(0.0, 2 * np.pi, n_panels + 1)  # clockwise from the TE
    zeta = zeta_c + radius * np.exp(1j * theta)
    zeta[0] = zeta[-1] = b
    w = (zeta - b) / (zeta + b)
    z = n * b * (1 + w**n) / (1 - w**n)
    return np.stack([z.real, z.imag], axis=-1), radius, beta, theta


def karman_trefftz_cp(zeta_c, n, theta, alpha, b=1.0):
    """Exact surface Cp at circle angles theta (complex velocity on the circle / dz/dzeta)."""
    radius = abs(b - zeta_c)
    beta = np.arctan2(zeta_c.imag, b - zeta_c.real)
    gamma = 4 * np.pi * radius * np.sin(alpha + beta)
    zp = radius * np.exp(1j * theta)
    dw = (
        np.exp(-1j * alpha) - radius**2 * np.exp(1j * alpha) / zp**2 + 1j * gamma / (2 * np.pi * zp)
    )
    zeta = zeta_c + zp
    w = (zeta - b) / (zeta + b)
    dz = 2 * n**2 * b * w ** (n - 1) / (1 - w**n) ** 2 * 2 * b / (zeta + b) ** 2
    return 1.0 - np.abs(dw / dz) ** 2


@pytest.mark.parametrize(
    "zeta_c, chord, cl_exact",
    [(-0.1 + 0j, 3.840339, 0.502166), (-0.08 + 0.08j, 3.827398, 1.018746)],
)
def test_karman_trefftz_lift_and_pressure_match_closed_form(zeta_c, chord, cl_exact):
    alpha = np.deg2rad(4.0)
    fine = karman_trefftz(zeta_c, 1.9, 200_000)[0][:, 0]
    c = fine.max() - fine.min()  # chord of the exact section (x extent)
    assert c == pytest.approx(chord, abs=2e-6)  # the section we meant to build
    errors = []
    for n_panels in (200, 400):
        nodes, radius, beta, theta = karman_trefftz(zeta_c, 1.9, n_panels)
        exact = 8 * np.pi * radius * np.sin(alpha + beta) / c
        assert exact == pytest.approx(cl_exact, abs=1e-6)
        sol = jax.jit(solver.solve_nodes)(jnp.asarray(nodes), 4.0, c)
        errors.append(abs(float(sol.cl) - exact))
    # Constant doublets converge at order ~1.8: 0.1 % at 400 panels; halving N quarters it roughly.
    assert errors[1] < 1e-3 * cl_exact
    assert errors[0] / errors[1] > 2.5
    # Cp away from the TE (x within the front 90 % of the chord), at the panel-midpoint angles.
    theta_mid = 0.5 * (theta[:-1] + theta[1:])
    cp_exact = karman_trefftz_cp(zeta_c, 1.9, theta_mid, alpha)
    x_mid = np.asarray(sol.x_mid)
    keep = x_mid < fine.min() + 0.9 * c
    np.testing.assert_allclose(np.asarray(sol.cp)[keep], cp_exact[keep], atol=0.02)
    assert float(sol.cl_pressure) == pytest.approx(float(sol.cl), rel=2e-3)


def test_symmetric_airfoil_has_no_lift_at_zero_alpha():
    for t in (10.0, 18.0):
        assert abs(float(panel.lift_coefficient(t, 0.0, 0.4, 0.0))) < 1e-12
        assert abs(float(_solve(t, 0.0, 0.4, 0.0, n_panels=100).cl)) < 1e-12


def test_lift_is_linear_in_alpha_with_thin_section_slope():
    alphas = np.array([-2.0, 0.0, 2.0])
    cl = panel.lift_coefficient(6.0, 0.0, 0.4, alphas)
    slope = (cl[2] - cl[0]) / np.deg2rad(4.0)
    assert slope == pytest.approx(2 * np.pi * (1 + 0.77 * 0.06), rel=0.01)
    assert cl[2] == pytest.approx(-cl[0], abs=1e-10)  # odd in alpha for a symmetric section
    # Positive camber gives positive lift at zero alpha; c_m about c/4 is nose-down.
    sol = _solve(12.0, 2.0, 0.4, 0.0, n_panels=200)
    assert float(sol.cl) > 0.2
    assert -0.07 < float(sol.cm_c4) < -0.04  # thin-airfoil theory: -0.053 for NACA 2412
    assert float(sol.cl_pressure) == pytest.approx(float(sol.cl), rel=1e-2)


def test_measured_convergence_order_is_about_1_8():
    t, m, p, a = 14.0, 3.0, 0.4, 2.0
    ref = doublet_reference(t, m, p, a)
    ns = np.array([80, 160, 320])
    err = np.array([abs(float(_solve(t, m, p, a, n_panels=int(n)).cl) - ref) for n in ns])
    order = -np.polyfit(np.log(ns), np.log(err), 1)[0]
    assert 1.5 < order < 2.1


def test_doublet_reference_agrees_with_independent_hess_smith_solver():
    for point in [(18.0, 5.0, 0.6, -3.0), (12.0, 0.0, 0.4, 4.0)]:
        assert doublet_reference(*point) == pytest.approx(hess_smith_reference(*point), abs=1e-4)


@pytest.mark.parametrize("point", [(10.0, 5.0, 0.6, 5.0), (18.0, 5.0, 0.2, -3.0)])
def test_default_method_is_within_goal_band_of_hess_smith_at_corners(point):
    cl = float(panel.lift_coefficient(*point))
    assert abs(cl - hess_smith_reference(*point)) < GOAL_BAND / 2


def test_default_method_is_within_goal_band_over_the_whole_box():
    pts = solver.accuracy_points()
    assert pts.shape == (24, 4) and {tuple(r) for r in pts[:16]} == set(
        itertools.product([10.0, 18.0], [0.0, 5.0], [0.2, 0.6], [-3.0, 5.0]))
    cl = panel.lift_table(pts)
    ref = np.array([doublet_reference(*row) for row in pts])
    err = np.max(np.abs(cl - ref))
    assert err < GOAL_BAND / 2
    assert err == pytest.approx(6.6e-4, abs=5e-5)  # the figure README and panel.json quote


def test_vmap_equals_a_loop():
    t, m, p, a = (
        jnp.array(v)
        for v in ([10.0, 14.0, 18.0], [0.0, 2.5, 5.0], [0.2, 0.4, 0.6], [-3.0, 1.0, 5.0])
    )
    batch = solver.solve_airfoils(t, m, p, a, n_panels=64)
    for i in range(3):
        one = _solve(t[i], m[i], p[i], a[i], n_panels=64)
        np.testing.assert_allclose(batch.cl[i], one.cl, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(batch.cp[i], one.cp, rtol=1e-10, atol=1e-12)


def test_jitted_solver_traces_once():
    @jax.jit
    @chex.assert_max_traces(n=1)
    def cl(t, m, p, a):
        return solver.solve_airfoil(t, m, p, a, n_panels=32).cl

    cl(12.0, 2.0, 0.4, 1.0)
    cl(15.0, 1.0, 0.3, -2.0)  # new values, same shapes: no retrace


def test_lift_coefficient_broadcasts_and_returns_numpy():
    scalar = panel.lift_coefficient(12.0, 2.0)
    assert isinstance(scalar, np.ndarray) and scalar.shape == ()
    grid = panel.lift_coefficient(np.array([10.0, 12.0])[:, None], np.array([0.0, 1.0, 2.0]))
    assert grid.shape == (2, 3)
    assert grid[1, 2] == pytest.approx(float(scalar), abs=1e-12)
    table = panel.lift_table(np.array([[12.0, 2.0, 0.4, 0.0], [10.0, 0.0, 0.4, 0.0]]))
    assert table[0] == pytest.approx(float(scalar), abs=1e-12) and abs(table[1]) < 1e-12


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"n_panels": 63}, "n_panels"),
        ({"n_panels": (128, 64)}, "n_panels"),
        ({"order": -1.0}, "order"),
        ({"chunk": 0}, "chunk"),
        ({"chunk": 2.5}, "chunk"),
        ({"workers": 0}, "workers"),
    ],
)
def test_bad_solver_settings_raise_config_error(kwargs, word):
    with pytest.raises(ConfigError, match=word):
        panel.lift_table(np.array([[12.0, 2.0, 0.4, 0.0]]), **kwargs)


def test_bad_points_raise_config_error_before_solving():
    with pytest.raises(ConfigError, match="shape"):
        panel.lift_table(np.zeros((3, 3)))
    with pytest.raises(ConfigError, match="thickness"):
        panel.lift_table(np.array([[-1.0, 2.0, 0.4, 0.0]]))
    with pytest.raises(ConfigError, match="alpha"):
        panel.lift_table(np.array([[12.0, 2.0, 0.4, np.nan]]))


def test_unusable_results_are_reported_with_their_shape_parameters():
    pts = np.array([[12.0, 2.0, 0.4, 0.0], [13.0, 3.0, 0.5, 1.0]])
    cl = np.array([0.25, np.nan])
    with pytest.raises(ConfigError, match=r"t=13, m=3, p=0.5, alpha=1"):
        solver.check_results(pts, cl, np.array([10.0, 10.0]), np.array([1e-16, 1e-16]))
    with pytest.raises(ConfigError, match=r"t=12"):
        solver.check_results(pts, np.array([0.2, 0.3]), np.array([1e12, 10.0]), np.zeros(2))
    solver.check_results(pts, np.array([0.2, 0.3]), np.array([1e3, 1e3]), np.zeros(2))


def test_diagnostics_of_a_normal_solve_are_healthy():
    sol = _solve(18.0, 5.0, 0.2, 5.0, n_panels=128)
    assert float(sol.pivot_ratio) < 1e6
    assert float(sol.backward_error) < 1e-13


def test_worker_folders_of_dead_runs_are_removed_and_live_ones_kept(tmp_path):
    import os
    import subprocess
    import sys

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    dead_pid = int(dead.stdout)  # exited: its pid names no process now (unless reused)
    stale = tmp_path / f"multires_q_lift_{dead_pid}_abc"
    live = tmp_path / f"multires_q_lift_{os.getpid()}_def"
    other = tmp_path / "multires_q_lift_notapid"
    for d in (stale, live, other):
        d.mkdir()
        (d / "in0.npy").write_bytes(b"x")
    assert pool.remove_stale_worker_dirs(str(tmp_path)) == [str(stale)]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([live.name, other.name])


def _live_workers_of(parent_pid: int) -> list[int]:
    """Pids of live (not zombie) panel workers started by `parent_pid`: their command line
    names the temporary folder `multires_q_lift_<parent_pid>_...`."""
    import os

    tag = f"{pool.WORKER_DIR_PREFIX}{parent_pid}_".encode()
    found = []
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/cmdline", "rb") as f:
                cmdline = f.read()
            with open(f"/proc/{name}/stat") as f:
                state = f.read().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if tag in cmdline and state not in ("Z", "X"):
            found.append(int(name))
    return found


@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="reads /proc")
def test_panel_workers_die_within_two_seconds_of_a_sigkilled_parent():
    """A table big enough for two workers; SIGKILL only the parent: no worker 2 s later."""
    import os
    import signal
    import subprocess
    import sys
    import time

    script = ("import numpy as np; from multires_q.aero import panel; "
              "pts = np.tile([[12.0, 2.0, 0.4, 0.0]], (4096, 1)); "
              "pts[:, 0] = np.linspace(10, 18, 4096); "
              "panel.lift_table(pts, chunk=64, workers=2, fit=False)")
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while len(_live_workers_of(parent.pid)) < 2 and time.monotonic() < deadline:
            assert parent.poll() is None, "the table finished before its workers were seen"
            time.sleep(0.05)
        workers = _live_workers_of(parent.pid)
        assert len(workers) == 2
        time.sleep(0.5)  # let them get into their work (JAX import, compilation)
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait()
        time.sleep(2.0)
        assert _live_workers_of(parent.pid) == []
    finally:
        if parent.poll() is None:
            parent.kill()
        for pid in _live_workers_of(parent.pid):  # never leave them behind, even on failure
            os.kill(pid, signal.SIGKILL)


def _points(k: int) -> np.ndarray:
    pts = np.tile([[12.0, 2.0, 0.4, 0.0]], (k, 1))
    pts[:, 0] = np.linspace(10, 18, k)
    return pts


@pytest.mark.parametrize("progress", [True, False])
def test_a_table_shows_a_progress_bar_with_its_rate_unless_turned_off(progress, monkeypatch,
                                                                      capsys):
    monkeypatch.setattr(panel, "PROGRESS_DELAY_S", 0.0)  # the bar of a long table, at once
    monkeypatch.setattr(panel, "HOST_MAX_SOLVES", 0)  # compiled batches, as a big table's
    panel.lift_table(_points(8), chunk=4, workers=1, progress=progress, fit=False)
    err = capsys.readouterr().err
    # tqdm's bar: points done of 8, elapsed<ETA and the rate in airfoil/s (s/airfoil while
    # slow). Two chunks of a compiled shape can finish within its refresh interval, so the
    # count it last drew may still be 0.
    assert bool(re.search(r"c_l table: .* \d/8 \[\d\d:\d\d<.*airfoil", err)) is progress, err


@pytest.mark.slow
def test_the_progress_bar_follows_the_worker_processes(monkeypatch, capsys):
    monkeypatch.setattr(panel, "PROGRESS_DELAY_S", 0.0)
    monkeypatch.setattr(panel, "HOST_MAX_SOLVES", 0)  # compiled, over the workers
    pts = _points(256)
    cl = panel.lift_table(pts, chunk=32, workers=2, progress=True, fit=False)
    err = capsys.readouterr().err
    assert re.search(r"c_l table: .* [1-9]\d*/256 .*airfoil", err), err  # a worker's chunks
    assert np.array_equal(cl[:32], panel.lift_table(pts[:32], chunk=32, workers=1, fit=False))


def test_moment_table_is_the_solvers_quarter_chord_moment_and_vanishes_for_symmetric_sections():
    pts = np.array([[12.0, 2.0, 0.4, 0.0], [12.0, 0.0, 0.4, 3.0], [15.0, 4.0, 0.3, -2.0]])
    cm = panel.moment_table(pts, n_panels=64)
    assert cm.shape == (3,)
    for row, got in zip(pts, cm, strict=True):
        assert got == pytest.approx(float(_solve(*row, n_panels=64).cm_c4), rel=1e-10, abs=1e-14)
    assert -0.07 < cm[0] < -0.04  # thin-airfoil theory: -0.053 for NACA 2412
    assert abs(cm[1]) < 0.01  # a symmetric section has (nearly) no moment about c/4
    with pytest.raises(ConfigError, match=r"points must have shape \[K, 4\]"):
        panel.moment_table(pts[:, :3])


def _random_shapes(k, seed):
    rng = np.random.default_rng(seed)
    shapes = np.column_stack([rng.uniform(10, 18, k), rng.uniform(0, 5, k),
                              rng.uniform(0.2, 0.6, k)])
    shapes[:3, 1] = 0.0  # symmetric sections too
    return shapes


@pytest.mark.parametrize("n_panels, closed_te", [(64, True), (128, True), (48, False)])
def test_the_host_solver_matches_the_compiled_one_to_its_noise_floor(n_panels, closed_te):
    """Same formulas through NumPy/SciPy (panel.HOST_MAX_SOLVES' bound of 1e-10 on c_l)."""
    shapes = _random_shapes(40, seed=n_panels)
    host = solver.coefficients_host(shapes, n_panels, closed_te)
    compiled = batches.coefficient_chunks(shapes, (n_panels,), 1.6, closed_te, (16,))
    for got, want in zip(host[:2], compiled[:2], strict=True):
        assert np.max(np.abs(got - want)) < 1e-10
    np.testing.assert_allclose(host.pivot_ratio, compiled[2], rtol=1e-9)
    assert np.all(host.backward_error < 1e-14) and np.all(compiled[3] < 1e-14)


def test_the_host_solvers_numbers_do_not_depend_on_its_blocks(monkeypatch):
    shapes = _random_shapes(9, seed=1)
    blocked = solver.coefficients_host(shapes, 64)  # 8 airfoils per block, then 1
    monkeypatch.setattr(solver, "HOST_BLOCK_BYTES", 1 << 30)  # one block
    for a, b in zip(blocked, solver.coefficients_host(shapes, 64), strict=True):
        assert np.array_equal(a, b)


def test_tables_solve_small_rounds_on_the_host_and_big_ones_compiled(monkeypatch):
    """A round of at most HOST_MAX_SOLVES solves compiles nothing, with the fit or without."""
    def no_compiling(keys):
        raise AssertionError(f"compiled solvers asked for: {keys}")

    pts = np.column_stack([_random_shapes(5, seed=2), np.linspace(-3, 5, 5)])
    monkeypatch.setattr(panel, "HOST_MAX_SOLVES", 0)
    compiled = panel.lift_table(pts, fit=False)  # (before compiling is forbidden)
    monkeypatch.setattr(panel, "HOST_MAX_SOLVES", 5)
    monkeypatch.setattr(batches, "compiled_solvers", no_compiling)
    for fit in (True, False):
        assert np.max(np.abs(panel.lift_table(pts, fit=fit) - compiled)) < 1e-10
    monkeypatch.setattr(panel, "HOST_MAX_SOLVES", 4)  # 5 shapes: one round of 5 > 4
    for fit in (True, False):
        with pytest.raises(AssertionError, match="compiled solvers asked for"):
            panel.lift_table(pts, fit=fit)
