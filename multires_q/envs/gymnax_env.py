"""The morphing airfoil as gymnax environments: one grid level, and the continuous shape.

Both follow `gymnax.environments.environment.Environment`: static construction (tables, box,
spacing, c_l source), traced `*Params` (flax struct dataclasses, vmappable), `reset_env` /
`step_env` without auto-reset, and the base class's `step` resetting on `terminated` or
`truncated` (its key is split into a step key and a reset key).

- `GridAirfoil`: one level exactly as the tabular learner sees it -- `learning.level_env`'s
  `LevelTables`, Eq. 12 moves, Eq. 13 reward, a step out of the region is terminal, the step
  cap truncates. The observation is the vertex index. `reset_env(key)` is the internal
  `Env.reset(key)`, and `step(key, ...)` is the internal `Env.step(split(key)[1], ...)`.
- `ContinuousAirfoil`: the shape as a point x in the box, for function approximation. The
  observation is x normalised to [-1, 1] and the lift error c_l(x) - g; the actions are the
  same 2N steps (action 2i = +h_i, 2i+1 = -h_i) at a configurable spacing; c_l comes from a
  `LiftGrid` (the panel table, interpolated) or the panel solver. Success is |c_l - g| <=
  `goal_band`; a step out of the box is terminal (a failure), with Eq. 13's reward of
  staying (0) plus `boundary_penalty`, as on a grid. Starts are uniform over the non-goal
  points of the step lattice (`start="lattice"`: with the finest spacing h^M this is
  exactly the single-resolution grid's task) or of the whole box (`start="uniform"`).

Actions and parameters passed as concrete values are checked eagerly (a `ConfigError` naming
the value); traced ones cannot be, as in every gymnax environment.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from gymnax.environments import environment, spaces

from multires_q.core.errors import ConfigError
from multires_q.core.precision import default_float
from multires_q.discretization.grid import GridLevel
from multires_q.discretization.hierarchy import BAND_ATOL
from multires_q.envs.interpolation import (
    LiftGrid,
    finest_spacing,
    interpolation,
    solver_lift,
    table_lift,
)
from multires_q.learning import level_env
from multires_q.settings import adapter, schema
from multires_q.settings.validation import validate

if TYPE_CHECKING:
    from jax.typing import ArrayLike

START_MODES = ("lattice", "uniform")
CL_SOURCES = ("table", "solver")
_MAX_START_DRAWS = 10_000  # rejection sampling of a non-goal start (the band is thin)


@struct.dataclass
class GridState(environment.EnvState):
    """One episode on a grid level: the vertex and (base class) the steps taken, `time`."""

    vertex: jax.Array  # int32[]


@struct.dataclass
class GridParams(environment.EnvParams):
    """Traced parameters of a grid level (those of `multires_q.learning.level_env.EnvParams`)."""

    goal: float = 0.2  # g in Eq. 13 (the pseudo-goals themselves are part of the tables)
    boundary_penalty: float = 0.0
    max_steps_in_episode: int = 1


@struct.dataclass
class ShapeState(environment.EnvState):
    """One episode of the continuous shape: the point, its c_l, and the steps taken `time`."""

    x: jax.Array  # float64[N] shape parameters (thickness %, camber %, ... per config axes)
    cl: jax.Array  # float64[] c_l(x)


@struct.dataclass
class ShapeParams(environment.EnvParams):
    """Traced parameters of the continuous shape task."""

    goal: float = 0.2  # target c_l g
    goal_band: float = 0.002  # success: |c_l - g| <= goal_band (the final level's band)
    boundary_penalty: float = 0.0
    max_steps_in_episode: int = 1
    goal_reward: float = 0.0  # added on the step into the band (`env.goal_reward`, as a grid's)


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def check_action(action: ArrayLike, num_actions: int) -> None:
    """A concrete action must be an integer in [0, num_actions) (traced ones pass unchecked)."""
    if not _is_concrete(action):
        return
    a = np.asarray(action)
    if not np.issubdtype(a.dtype, np.integer) or np.any(a < 0) or np.any(a >= num_actions):
        raise ConfigError(f"action must be an integer in [0, {num_actions}), got {action!r}")


def _check_params(params) -> None:
    """Concrete parameters: a positive step cap, finite goal/penalty, a positive band."""
    def value(name: str) -> np.ndarray | None:
        v = getattr(params, name)
        return None if not _is_concrete(v) else np.asarray(v)

    cap = value("max_steps_in_episode")
    if cap is not None and (not np.issubdtype(cap.dtype, np.integer) or np.any(cap < 1)):
        raise ConfigError(f"max_steps_in_episode must be an integer >= 1, got {cap}")
    for name in ("goal", "boundary_penalty"):
        v = value(name)
        if v is not None and not np.all(np.isfinite(v)):
            raise ConfigError(f"{name} must be finite, got {v}")
    band = value("goal_band") if hasattr(params, "goal_band") else None
    if band is not None and not np.all(band > 0):
        raise ConfigError(f"goal_band must be > 0, got {band}")


class _Checked(environment.Environment):
    """Eager checks of concrete actions and parameters before the base class's jitted calls."""

    def step(self, key: jax.Array, state: environment.EnvState, action: int | float | jax.Array,
             params: environment.EnvParams | None = None
             ) -> tuple[jax.Array, environment.EnvState, jax.Array, jax.Array, jax.Array,
                        dict[str, jax.Array]]:
        """`Environment.step` (auto-reset), after checking a concrete action and params.

        Returns:
          (obs, state, reward float32[], terminated bool[], truncated bool[], info), the
          observation as the subclass's `get_obs` gives it.
        """
        check_action(action, self.num_actions)
        if params is not None:
            _check_params(params)
        return super().step(key, state, action, params)

    def reset(self, key: jax.Array, params: environment.EnvParams | None = None
              ) -> tuple[jax.Array, environment.EnvState]:
        """`Environment.reset`, after checking concrete params."""
        if params is not None:
            _check_params(params)
        return super().reset(key, params)


class GridAirfoil(_Checked):
    """One grid level with the tabular learner's exact dynamics (`learning.level_env`)."""

    def __init__(self, tables: level_env.LevelTables, params: level_env.EnvParams,
                 coords: np.ndarray | None = None, airfoil_points: Callable | None = None):
        """Args: the level's tables, its default `EnvParams`, and (for rendering) the
        vertices' coordinates [S, N] and a map from them to (t, m, p, alpha) [S, 4]."""
        super().__init__()
        self.tables = tables
        self._defaults = params
        self._env = level_env.make_env(tables)
        self.coords = None if coords is None else np.asarray(coords, np.float64)
        self.airfoil_points = airfoil_points

    @property
    def default_params(self) -> GridParams:
        p = self._defaults
        return GridParams(goal=p.goal, boundary_penalty=p.boundary_penalty,
                          max_steps_in_episode=int(p.max_steps))

    @staticmethod
    def level_params(params: GridParams) -> level_env.EnvParams:
        """The internal `EnvParams` of these gymnax parameters."""
        return level_env.EnvParams(goal=params.goal, boundary_penalty=params.boundary_penalty,
                                   max_steps=params.max_steps_in_episode)

    def reset_env(self, key: jax.Array, params: GridParams) -> tuple[jax.Array, GridState]:
        """The internal `Env.reset(key)`: a uniformly random start vertex."""
        s = self._env.reset(key, self.level_params(params))
        state = GridState(time=s.t, vertex=s.vertex)
        return self.get_obs(state, params), state

    def step_env(self, key: jax.Array, state: GridState, action: int | jax.Array,
                 params: GridParams
                 ) -> tuple[jax.Array, GridState, jax.Array, jax.Array, dict[str, jax.Array]]:
        """One Eq. 12 step with the Eq. 13 reward (`learning.level_env.step_to`), no reset.

        Returns:
          (vertex int32[], state, reward float32[], terminated bool[],
          {"success": bool[], "left_domain": bool[]}).
        """
        del key
        internal = level_env.EnvState(vertex=state.vertex, t=state.time)
        _, tr = level_env.step_to(self.tables, internal, action, self.level_params(params),
                                  internal)
        new = GridState(time=state.time + 1, vertex=tr.next_obs)
        info = {"success": tr.success, "left_domain": tr.left_domain}
        return self.get_obs(new, params), new, tr.reward, tr.terminated, info

    def get_obs(self, state: GridState, params: GridParams | None = None,
                key: jax.Array | None = None) -> jax.Array:
        """The vertex index."""
        return state.vertex

    def is_terminal(self, state: GridState, params: GridParams) -> jax.Array:
        """At a pseudo-goal (a boundary step is terminal too, but leaves the state where it is)."""
        return self.tables.goal[state.vertex]

    @property
    def name(self) -> str:
        return "MorphingAirfoil-v0"

    @property
    def num_actions(self) -> int:
        return int(self.tables.neighbors.shape[1])

    def action_space(self, params: GridParams | None = None) -> spaces.Discrete:
        return spaces.Discrete(self.num_actions)

    def observation_space(self, params: GridParams | None = None) -> spaces.Discrete:
        return spaces.Discrete(int(self.tables.goal.shape[0]))


class ContinuousAirfoil(_Checked):
    """The shape as a continuous point, c_l from a lift table or the solver."""

    def __init__(self, lower: Sequence[float], upper: Sequence[float], spacing: Sequence[float],
                 cl_fn: Callable, params: ShapeParams,
                 start: str = "lattice", cl_range: tuple[float, float] | None = None,
                 airfoil_points: Callable | None = None, lift: LiftGrid | None = None):
        """Args:
          lower, upper: the box [N]; spacing: the step h_i per axis (must divide the box for
            lattice starts); cl_fn: traceable x[N] -> c_l; params: default `ShapeParams`;
          start: "lattice" or "uniform"; cl_range: bounds of c_l for the observation space;
          airfoil_points, lift: what `render` draws (optional).
        """
        super().__init__()
        if start not in START_MODES:
            raise ConfigError(f"start must be one of {START_MODES}, got {start!r}")
        lattice = GridLevel(tuple(map(float, lower)), tuple(map(float, upper)),
                            tuple(map(float, spacing)))  # validates the box and spacing
        self.lower = np.array(lattice.lower)
        self.upper = np.array(lattice.upper)
        self.h = np.array(lattice.h)
        self.shape = lattice.shape
        self.start = start
        self.cl_fn = cl_fn
        self.cl_range = cl_range
        self._defaults = params
        self.airfoil_points = airfoil_points
        self.lift = lift
        _check_params(params)

    @property
    def default_params(self) -> ShapeParams:
        return self._defaults

    def _draw(self, key) -> jax.Array:
        """A candidate start: a lattice point or a uniform point of the box."""
        lower, upper = jnp.asarray(self.lower), jnp.asarray(self.upper)
        if self.start == "lattice":
            k = jax.random.randint(key, (len(self.shape),), 0, jnp.array(self.shape))
            return jnp.minimum(lower + k * jnp.asarray(self.h), upper)
        return jax.random.uniform(key, (len(self.shape),), default_float(), lower, upper)

    def _in_band(self, cl, params) -> jax.Array:
        return jnp.abs(cl - params.goal) <= params.goal_band + BAND_ATOL

    def reset_env(self, key: jax.Array, params: ShapeParams) -> tuple[jax.Array, ShapeState]:
        """A uniformly random non-goal start (rejection sampling)."""
        def cond(c: tuple[jax.Array, jax.Array, jax.Array, jax.Array]) -> jax.Array:
            i, _, _, cl = c
            return self._in_band(cl, params) & (i < _MAX_START_DRAWS)

        def body(c: tuple[jax.Array, jax.Array, jax.Array, jax.Array]
                 ) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
            i, k, _, _ = c
            k, draw_key = jax.random.split(k)
            x = self._draw(draw_key)
            return i + 1, k, x, self.cl_fn(x)

        key, first = jax.random.split(key)
        x0 = self._draw(first)
        _, _, x, cl = jax.lax.while_loop(cond, body, (jnp.int32(1), key, x0, self.cl_fn(x0)))
        state = ShapeState(time=jnp.zeros((), jnp.int32), x=x, cl=jnp.asarray(cl, default_float()))
        return self.get_obs(state, params), state

    def step_env(self, key: jax.Array, state: ShapeState, action: int | jax.Array,
                 params: ShapeParams
                 ) -> tuple[jax.Array, ShapeState, jax.Array, jax.Array, dict[str, jax.Array]]:
        """One +-h_i step, the Eq. 13 reward |g - c_l(x)| - |g - c_l(x')| (plus `goal_reward` on
        the step into the band), no reset.

        Returns:
          (obs float32[N + 1], state, reward float32[], terminated bool[],
          {"success": bool[], "left_domain": bool[]}).
        """
        del key
        action = jnp.asarray(action, jnp.int32)
        n = len(self.shape)
        sign = jnp.where(action % 2 == 0, 1.0, -1.0)
        target = state.x + sign * jnp.asarray(self.h) * (jnp.arange(n) == action // 2)
        tol = 1e-9 * jnp.asarray(self.h)
        outside = jnp.any((target < self.lower - tol) | (target > self.upper + tol))
        x = jnp.where(outside, state.x, target)
        cl = jnp.where(outside, state.cl, self.cl_fn(jnp.clip(target, self.lower, self.upper)))
        g = params.goal
        eq13 = jnp.abs(g - state.cl) - jnp.abs(g - cl)  # Eq. 13
        # float32 like the grid's rewards (and gymnax's wrappers' return accumulators).
        success = ~outside & self._in_band(cl, params)
        reward = jnp.where(outside, params.boundary_penalty,
                           eq13 + jnp.where(success, params.goal_reward, 0.0)).astype(jnp.float32)
        new = ShapeState(time=state.time + 1, x=x, cl=cl)
        info = {"success": success, "left_domain": outside}
        return self.get_obs(new, params), new, reward, outside | success, info

    def get_obs(self, state: ShapeState, params: ShapeParams | None = None,
                key: jax.Array | None = None) -> jax.Array:
        """float32[N + 1]: the shape mapped to [-1, 1] per axis, then c_l - g."""
        goal = self._defaults.goal if params is None else params.goal
        unit = 2.0 * (state.x - self.lower) / (self.upper - self.lower) - 1.0
        return jnp.concatenate([unit, (state.cl - goal)[None]]).astype(jnp.float32)

    def is_terminal(self, state: ShapeState, params: ShapeParams) -> jax.Array:
        """In the goal band (a boundary step is terminal too, but leaves the state as it is)."""
        return self._in_band(state.cl, params)

    @property
    def name(self) -> str:
        return "MorphingAirfoilContinuous-v0"

    @property
    def num_actions(self) -> int:
        return 2 * len(self.shape)

    def action_space(self, params: ShapeParams | None = None) -> spaces.Discrete:
        return spaces.Discrete(self.num_actions)

    def observation_space(self, params: ShapeParams | None = None) -> spaces.Box:
        n = len(self.shape)
        goal = self._defaults.goal if params is None else params.goal
        lo_cl, hi_cl = self.cl_range if self.cl_range is not None else (-np.inf, np.inf)
        low = np.array([-1.0] * n + [lo_cl - goal], np.float32)
        high = np.array([1.0] * n + [hi_cl - goal], np.float32)
        return spaces.Box(low, high, (n + 1,), jnp.float32)


# ----------------------------------------------------------------------------- construction


def grid_airfoil(config: schema.Config | None = None, level: int = 1,
                 cl_fn: Callable[[np.ndarray], np.ndarray] | None = None,
                 tables: level_env.LevelTables | None = None,
                 params: level_env.EnvParams | None = None) -> GridAirfoil:
    """Level `level` (1..M) of the configured hierarchy, or the given `tables` and `params`.

    `cl_fn(points[K, N]) -> c_l[K]` defaults to the configured plant's goal output (cached in
    `panel.cache_dir`).
    """
    from multires_q.settings.plant_table import airfoil_points, goal_table

    if tables is not None:
        if params is None:
            raise ConfigError("grid_airfoil: tables given without params (EnvParams)")
        return GridAirfoil(tables, params)
    cfg = config if config is not None else schema.Config()
    validate(cfg)
    M = cfg.discretization.M
    if isinstance(level, bool) or not isinstance(level, int) or not 1 <= level <= M:
        raise ConfigError(f"level must be an integer in [1, {M}] (discretization.M), got {level!r}")
    lift = goal_table(cfg)
    lv = adapter.build_levels(cfg, cl_fn if cl_fn is not None else lift)[level - 1]
    return GridAirfoil(level_env.level_tables(lv), adapter.env_params(lv.grid, cfg),
                       coords=lv.coords(), airfoil_points=airfoil_points(lift.table))


def continuous_airfoil(config: schema.Config | None = None,
                       spacing: float | Sequence[float] | None = None,
                       cl_source: str = "table",
                       cl_fn: Callable[[np.ndarray], np.ndarray] | None = None,
                       table_spacing: Sequence[float] | None = None,
                       start: str = "lattice",
                       cl_interpolation: str = "linear") -> ContinuousAirfoil:
    """The continuous-shape task on the configured box and goal (final band, step cap rule).

    Args:
      config: the experiment config (default `Config()`): box, goal g, final band delta^M,
        boundary penalty, step-cap factor, panel settings.
      spacing: the step per axis (default: the finest level's h^M).
      cl_source: "table" (the panel table at `table_spacing`, default h^M, interpolated) or
        "solver" (the panel method on every step).
      cl_fn: for "table", `points[K, N] -> c_l[K]` replacing the cached panel table.
      table_spacing: for "table", the table's lattice spacing per axis (default: the finest
        h^M); a coarser lattice with `cl_interpolation="cubic"` serves where h^M's is too big.
      start: "lattice" or "uniform" (see the module docstring).
      cl_interpolation: for "table", "linear" (multilinear) or "cubic" (tensor-cubic).
    """
    from multires_q.settings.plant_table import airfoil_points, plant_table

    cfg = config if config is not None else schema.Config()
    validate(cfg)
    if cl_source not in CL_SOURCES:
        raise ConfigError(f"cl_source must be one of {CL_SOURCES}, got {cl_source!r}")
    if cl_source == "solver" and (cfg.plant.kind != "panel" or cfg.goal.output != "c_l"):
        raise ConfigError(f"cl_source='solver' solves the panel method's c_l on every step: it "
                          f"needs plant.kind=panel and goal.output=c_l, got plant.kind="
                          f"{cfg.plant.kind!r}, goal.output={cfg.goal.output!r}")
    table = plant_table(cfg)
    a = cfg.airfoil
    spacing = finest_spacing(cfg) if spacing is None else tuple(np.broadcast_to(
        np.asarray(spacing, np.float64), (len(a.axes),)))
    band = adapter.level_bands(cfg)[-1]
    cap = level_env.step_cap(GridLevel(tuple(a.lower), tuple(a.upper), spacing).shape,
                             cfg.env.step_cap_factor)
    params = ShapeParams(goal=cfg.goal.value, goal_band=band,
                         boundary_penalty=cfg.env.boundary_penalty, max_steps_in_episode=cap,
                         goal_reward=adapter.goal_reward(cfg))
    lift, cl_range = None, None
    if cl_source == "table":
        lift = table_lift(cfg, table_spacing, cl_fn if cl_fn is not None
                          else table.output(cfg.goal.output))
        values = np.asarray(lift.values)
        cl_range = (float(values.min()), float(values.max()))
        if not np.any(np.abs(values - cfg.goal.value) <= band + BAND_ATOL):
            raise ConfigError(f"goal.value={cfg.goal.value}: no table vertex within the final "
                              f"band {band:g}")
        fn = interpolation(cl_interpolation, lift)
    else:
        fn = solver_lift(cfg)
    return ContinuousAirfoil(a.lower, a.upper, spacing, fn, params, start=start,
                             cl_range=cl_range, airfoil_points=airfoil_points(table),
                             lift=lift)


ENVS = {"MorphingAirfoil-v0": grid_airfoil,
        "MorphingAirfoilContinuous-v0": continuous_airfoil}


def make(name: str, **kwargs: Any
         ) -> tuple[GridAirfoil, GridParams] | tuple[ContinuousAirfoil, ShapeParams]:
    """`(env, env.default_params)` by name, like `gymnax.make`; kwargs go to the builder
    (`grid_airfoil` or `continuous_airfoil`)."""
    if name not in ENVS:
        raise ConfigError(f"unknown environment {name!r}; choose from {sorted(ENVS)}")
    env = ENVS[name](**kwargs)
    return env, env.default_params
