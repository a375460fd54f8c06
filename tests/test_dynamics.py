"""The morphing dynamics: RK4 order, the lag and its rate limit, batching."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from multires_q.core.errors import ConfigError
from multires_q.operational import dynamics

LAG = dynamics.first_order_lag()
SECOND = dynamics.second_order()


def _lag(tau, rate):
    return dynamics.LagParams(jnp.asarray(tau, jnp.float64), jnp.asarray(rate, jnp.float64))


def test_rk4_converges_at_fourth_order_on_an_unsaturated_lag_and_a_damped_oscillator():
    """Measured slope of log(error at T) vs log(dt) on closed-form solutions."""
    x0, cmd, T = jnp.array([0.0]), jnp.array([1.0]), 1.0
    # Lag with an unreachable rate limit: x(t) = cmd + (x0 - cmd) exp(-t / tau).
    lag = _lag([0.3], [1e9])
    # Underdamped second order from rest: closed form of e'' + 2 zeta w e' + w^2 e = 0.
    w, z = 4.0, 0.3
    osc = dynamics.SecondOrderParams(jnp.array([w]), jnp.array([z]), jnp.array([1e9]))
    wd = w * np.sqrt(1 - z**2)
    exact = {
        "lag": 1.0 - np.exp(-T / 0.3),
        "second_order": 1.0 - np.exp(-z * w * T) * (np.cos(wd * T) + z * w / wd * np.sin(wd * T)),
    }
    for name, act, p in (("lag", LAG, lag), ("second_order", SECOND, osc)):
        steps = np.array([10, 20, 40, 80])
        err = [abs(float(dynamics.respond(act, p, x0, cmd, T / n, int(n))[-1, 0]) - exact[name])
               for n in steps]
        slope = np.polyfit(np.log(T / steps), np.log(err), 1)[0]
        assert 3.8 < slope < 4.2, (name, slope, err)


def test_saturated_lag_slews_at_exactly_r_max_then_reaches_the_command_within_tolerance():
    """|e| > r tau: dx/dt = r exactly (RK4 is exact on a constant rate), until |e| = r tau at
    t1 = (|dx| - r tau) / r; then e = r tau exp(-(t - t1) / tau), so |e| <= tol at
    t1 + tau ln(r tau / tol)."""
    tau, r, dx, dt = 0.2, 1.0, 2.0, 0.01
    p = _lag([tau], [r])
    xs = np.asarray(dynamics.respond(LAG, p, jnp.array([0.0]), jnp.array([dx]), dt, 600))[:, 0]
    t = np.arange(len(xs)) * dt
    t1 = (dx - r * tau) / r
    slewing = t <= t1 - dt
    np.testing.assert_allclose(xs[slewing], r * t[slewing], rtol=0, atol=1e-12)
    tol = 0.001
    t_arrive = t1 + tau * np.log(r * tau / tol)
    err = np.abs(dx - xs)
    assert np.all(err[t >= t_arrive + 2 * dt] <= tol)
    assert np.all(err[t <= t_arrive - 2 * dt] > tol)  # and not long before the formula says
    assert err[-1] < 1e-9


@pytest.mark.parametrize("name", dynamics.ACTUATORS)
def test_the_rate_limit_is_never_exceeded(name):
    rng = np.random.default_rng(0)
    x0 = jnp.asarray(rng.uniform(10, 18, (64, 2)))
    cmd = jnp.asarray(rng.uniform(10, 18, (64, 2)))
    rate = np.array([0.7, 1.3])
    dt = 0.02
    act = dynamics.make_actuator(name)
    p = (_lag([0.2, 0.05], rate) if name == "lag" else
         dynamics.SecondOrderParams(jnp.array([10.0, 30.0]), jnp.array([0.7, 0.2]),
                                    jnp.asarray(rate)))
    xs = np.asarray(dynamics.respond_batch(act, p, x0, cmd, dt, 400))
    speed = np.abs(np.diff(xs, axis=1)) / dt
    assert speed.max() <= rate.max() + 1e-9
    assert np.all(speed <= rate + 1e-9)
    assert speed[..., 0].max() > 0.99 * rate[0]  # the limit is reached, so it was tested


@pytest.mark.parametrize("name", dynamics.ACTUATORS)
def test_respond_batch_equals_a_loop_of_respond(name):
    act = dynamics.make_actuator(name)
    p = (_lag([0.2, 0.1], [1.0, 2.0]) if name == "lag" else
         dynamics.SecondOrderParams(jnp.array([10.0, 5.0]), jnp.array([0.7, 1.1]),
                                    jnp.array([1.0, 2.0])))
    x0 = jnp.array([[12.0, 1.0], [15.0, 4.0], [10.0, 0.0]])
    cmd = jnp.array([[14.0, 2.0], [15.0, 0.5], [18.0, 5.0]])
    batch = dynamics.respond_batch(act, p, x0, cmd, 0.02, 100)
    for k in range(3):
        np.testing.assert_array_equal(batch[k], dynamics.respond(act, p, x0[k], cmd[k], 0.02, 100))


def test_second_order_actuator_overshoots_when_underdamped_and_not_when_overdamped():
    def peak(zeta):
        p = dynamics.SecondOrderParams(jnp.array([10.0]), jnp.array([zeta]), jnp.array([1e9]))
        return float(jnp.max(dynamics.respond(SECOND, p, jnp.array([0.0]), jnp.array([1.0]), 0.01,
                                              500)))

    assert peak(0.3) > 1.3  # 1 + exp(-pi zeta / sqrt(1 - zeta^2)) = 1.37
    assert peak(1.5) <= 1.0 + 1e-12


def test_unknown_actuator_is_a_config_error_naming_the_setting():
    with pytest.raises(ConfigError, match="operational.actuator"):
        dynamics.make_actuator("bang_bang")


def test_rk4_step_works_on_any_pytree():
    y = {"a": jnp.array(1.0), "b": (jnp.array([2.0, 3.0]),)}
    out = dynamics.rk4_step(lambda s: jax.tree.map(lambda v: -v, s), y, 0.1)
    np.testing.assert_allclose(out["b"][0], np.array([2.0, 3.0]) * (1 - 0.1 + 0.005 - 0.1**3 / 6
                                                                    + 0.1**4 / 24))
