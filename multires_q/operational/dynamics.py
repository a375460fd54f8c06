"""Morphing dynamics of the operational stage: pluggable actuator models and a fixed-step RK4.

The paper moves the airfoil between learned shapes under "simple nonlinear differential
equations" it does not print. Here each state variable (thickness, camber, ...) is driven
toward its commanded value by an actuator model, a pair of pure functions over a named state:

- `first_order_lag` (the default): dx/dt = clip((x_cmd - x) / tau, -r_max, r_max), a
  first-order lag whose rate saturates at r_max (a slew-rate-limited actuator);
- `second_order`: a damped second-order actuator, dv/dt = omega^2 (x_cmd - x) - 2 zeta omega v,
  dx/dt = clip(v, -r_max, r_max) (the rate limit acts on the position, v is the drive).

Both are written for one airfoil (float[N] per variable) and integrated by `rk4_step`
(classical 4th-order Runge-Kutta, fixed step), written once for any pytree; `respond` runs one
trajectory under a constant command and `respond_batch = vmap(respond)` a batch. A fixed step
suits this problem: decisions happen on the time grid, the right-hand side is cheap and
nonsmooth only where the rate saturates, and the step (tau / 10 by default) is far below the
stability limit; an adaptive solver (diffrax) would add a dependency and data-dependent step
counts for no accuracy the metrics can see.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import NamedTuple, TypeVar

import jax
import jax.numpy as jnp

from multires_q.core.errors import ConfigError

_Tree = TypeVar("_Tree")  # any pytree (the RK4 state)

ACTUATORS = ("lag", "second_order")


class ActuatorState(NamedTuple):
    """One airfoil's actuator state: position x float[N] and drive velocity v float[N]."""

    x: jax.Array
    v: jax.Array  # second_order: the internal velocity; lag: unused (stays 0)


class LagParams(NamedTuple):
    """First-order lag with rate saturation, per state variable."""

    tau: jax.Array  # float[N] time constant (s)
    rate_max: jax.Array  # float[N] largest |dx/dt| (units of x per s)


class SecondOrderParams(NamedTuple):
    """Damped second-order actuator, per state variable."""

    omega: jax.Array  # float[N] natural frequency (rad/s)
    zeta: jax.Array  # float[N] damping ratio
    rate_max: jax.Array  # float[N] largest |dx/dt|


class Actuator(NamedTuple):
    """An actuator model as a pure function pair (optax-style init/update)."""

    init: Callable[[jax.Array], ActuatorState]  # x0 float[N] -> state at rest
    deriv: Callable[[ActuatorState, jax.Array, NamedTuple], ActuatorState]  # d(state)/dt


def _at_rest(x0) -> ActuatorState:
    x0 = jnp.asarray(x0, jnp.float64)
    return ActuatorState(x0, jnp.zeros_like(x0))


def _lag_deriv(s: ActuatorState, cmd, p: LagParams) -> ActuatorState:
    rate = jnp.clip((cmd - s.x) / p.tau, -p.rate_max, p.rate_max)
    return ActuatorState(rate, jnp.zeros_like(s.v))


def _second_order_deriv(s: ActuatorState, cmd, p: SecondOrderParams) -> ActuatorState:
    accel = p.omega**2 * (cmd - s.x) - 2.0 * p.zeta * p.omega * s.v
    return ActuatorState(jnp.clip(s.v, -p.rate_max, p.rate_max), accel)


# One object per model, so a jitted caller that takes the model as a static argument
# compiles once per model, not once per call of the factory.
_LAG = Actuator(_at_rest, _lag_deriv)
_SECOND_ORDER = Actuator(_at_rest, _second_order_deriv)


def first_order_lag() -> Actuator:
    """dx/dt = clip((x_cmd - x) / tau, -r_max, r_max): a lag that slews at most at r_max."""
    return _LAG


def second_order() -> Actuator:
    """dv/dt = omega^2 (x_cmd - x) - 2 zeta omega v; dx/dt = clip(v, -r_max, r_max)."""
    return _SECOND_ORDER


def make_actuator(name: str) -> Actuator:
    """The actuator model called `name` (one of `ACTUATORS`)."""
    if name == "lag":
        return first_order_lag()
    if name == "second_order":
        return second_order()
    raise ConfigError(f"operational.actuator must be one of {ACTUATORS}, got {name!r}")


def rk4_step(f: Callable[[_Tree], _Tree], y: _Tree, dt: float | jax.Array) -> _Tree:
    """One classical Runge-Kutta step of dy/dt = f(y) for any pytree y (4th order)."""
    def axpy(a: float | jax.Array, dy: _Tree) -> _Tree:
        return jax.tree.map(lambda u, du: u + a * du, y, dy)

    k1 = f(y)
    k2 = f(axpy(dt / 2, k1))
    k3 = f(axpy(dt / 2, k2))
    k4 = f(axpy(dt, k3))
    return jax.tree.map(lambda u, a, b, c, d: u + dt / 6 * (a + 2 * b + 2 * c + d),
                        y, k1, k2, k3, k4)


def actuator_step(actuator: Actuator, params: NamedTuple, state: ActuatorState, cmd: jax.Array,
                  dt: float | jax.Array) -> ActuatorState:
    """Advance one airfoil's actuator by dt under a constant command (RK4).

    Args:
      actuator: the model; params: its parameters (float[N] leaves); state: leaves float[N];
      cmd: float[N]; dt: step (s).
    """
    return rk4_step(lambda s: actuator.deriv(s, cmd, params), state, dt)


@partial(jax.jit, static_argnames=("actuator", "n_steps"))
def respond(actuator: Actuator, params: NamedTuple, x0: jax.typing.ArrayLike,
            cmd: jax.typing.ArrayLike, dt: float, n_steps: int) -> jax.Array:
    """Positions float[n_steps + 1, N] of one airfoil from rest at x0 under a constant command.

    Args:
      actuator: the model; params: its parameters (float[N] leaves); x0, cmd: float[N].
      dt: step (s); n_steps: number of RK4 steps (static).
    """
    def body(s: ActuatorState, _: None) -> tuple[ActuatorState, jax.Array]:
        s = actuator_step(actuator, params, s, cmd, dt)
        return s, s.x

    s0 = actuator.init(x0)
    _, xs = jax.lax.scan(body, s0, None, length=n_steps)
    return jnp.concatenate([s0.x[None], xs])


@partial(jax.jit, static_argnames=("actuator", "n_steps"))
def respond_batch(actuator: Actuator, params: NamedTuple, x0: jax.typing.ArrayLike,
                  cmd: jax.typing.ArrayLike, dt: float, n_steps: int) -> jax.Array:
    """`respond` for a batch: x0, cmd float[B, N] -> positions float[B, n_steps + 1, N]."""
    return jax.vmap(lambda a, b: respond(actuator, params, a, b, dt, n_steps))(x0, cmd)
