"""The one adapter from the typed config to the library's parameters.

The library layers (`qlearning`, `env`, `training`) take small static configs and traced
parameter pytrees and know nothing of Hydra; the experiment config (`multires_q.settings.schema`)
holds every default. These functions are the only place that maps one to the other, for
a grid level and for the single-resolution baseline alike.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp

from multires_q.core.errors import ConfigError, SizeLimitError
from multires_q.discretization import hierarchy
from multires_q.discretization.area import COSTS, make_cost
from multires_q.discretization.grid import GridLevel, single_resolution_counts
from multires_q.learning import level_env, qlearning
from multires_q.plants.base import PlantError
from multires_q.settings import schema

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    import numpy as np
    from jax.typing import ArrayLike

    from multires_q.discretization.hierarchy import LevelSize
    from multires_q.drivers import training
    from multires_q.operational.flight import FlightConfig, FlightParams


class LearnerSettings(NamedTuple):
    """Static learner config and traced parameters of one learner (a level or the baseline)."""

    config: qlearning.LearnerConfig
    agent: qlearning.AgentParams


def schedule(cfg: schema.Config) -> hierarchy.Schedule:
    """The configured levels' spacings h^j and goal bands delta^j (Sec. V), j = 1..M."""
    d = cfg.discretization
    return hierarchy.make_schedule(tuple(d.h), d.g_f, d.M, bands=d.bands, delta1=cfg.goal.band)


def level_bands(cfg: schema.Config) -> list[float]:
    """Goal band per level: explicit list, or delta^j = delta^1 g_f^(j-1) (0.05, 0.01, 0.002)."""
    return list(schedule(cfg).bands)


def seeds(cfg: schema.Config) -> list[int]:
    """The seeds of this job: seed, seed+1, ..., seed+num_seeds-1."""
    return [cfg.seed + i for i in range(cfg.num_seeds)]


def baseline_episodes(cfg: schema.Config) -> int:
    """Total episode budget of the single-resolution baseline (default: same as all levels)."""
    if cfg.baseline.episodes is not None:
        return cfg.baseline.episodes
    return cfg.discretization.M * cfg.agent.episodes_per_level


def baseline_num_envs(cfg: schema.Config) -> int:
    """Parallel environments of the single-resolution learner (default: num_envs)."""
    return cfg.baseline.num_envs if cfg.baseline.num_envs is not None else cfg.num_envs


def learner_settings(cfg: schema.Config, *, baseline: bool = False) -> LearnerSettings:
    """The learner of a grid level (or, with `baseline=True`, of the single-resolution grid)."""
    ag = cfg.agent
    episodes = baseline_episodes(cfg) if baseline else ag.episodes_per_level
    num_envs = baseline_num_envs(cfg) if baseline else cfg.num_envs
    # Epsilon anneals over a level's episodes (less its last eps_hold_episodes, held at
    # eps_end); the baseline's over a level's episodes by default.
    horizon = ag.episodes_per_level - (0 if baseline else ag.eps_hold_episodes)
    if baseline and cfg.baseline.eps_decay_episodes is not None:
        horizon = cfg.baseline.eps_decay_episodes
    config = qlearning.LearnerConfig(num_envs=num_envs, episodes=episodes,
                                     record_every=ag.record_every, q_dtype=ag.q_dtype,
                                     schedule_episodes=None if horizon == episodes else horizon,
                                     algorithm=ag.algorithm)
    agent = qlearning.AgentParams(learning_rate=ag.learning_rate, gamma=ag.gamma,
                                  eps_start=ag.eps_start, eps_end=ag.eps_end)
    return LearnerSettings(config, agent)


# The goal reward of a capped area of interest: the patches of a 3-D or 4-D goal surface are
# small against the goal set's extent, and Eq. 13's reward alone does not lead into them.
CAPPED_AREA_GOAL_REWARD = 1.0


def goal_reward(cfg: schema.Config) -> float:
    """`env.goal_reward`, or by default CAPPED_AREA_GOAL_REWARD under `discretization.area_cap`
    and 0 (Eq. 13 alone) without a cap."""
    if cfg.env.goal_reward is not None:
        return cfg.env.goal_reward
    return CAPPED_AREA_GOAL_REWARD if cfg.discretization.area_cap is not None else 0.0


def env_params(grid: GridLevel, cfg: schema.Config) -> level_env.EnvParams:
    """The environment parameters of one grid: goal (Eq. 13), boundary penalty, step cap."""
    return level_env.EnvParams(goal=cfg.goal.value, boundary_penalty=cfg.env.boundary_penalty,
                               max_steps=level_env.step_cap(grid.shape, cfg.env.step_cap_factor),
                               goal_reward=goal_reward(cfg))


def eval_settings(cfg: schema.Config) -> training.EvalSettings:
    """The Monte Carlo test of every snapshot (runs, random actions)."""
    # Imported here: the environments read this module for the schedule, and importing them
    # loads no driver (tests/test_import_effects.py).
    from multires_q.drivers import training

    return training.EvalSettings(cfg.evaluation.runs, cfg.evaluation.random_action_prob)


def initial_q(tables: level_env.LevelTables, cfg: schema.Config,
              coarse_q: ArrayLike | None = None,
              down: ArrayLike | None = None) -> jax.Array | None:
    """A level's initial table: [S, A] every entry `agent.q_init` (None: the learner's zero
    table), or with `agent.init_from_coarser` and the coarser level's final Q [seeds, S_c, A]
    its rows at each vertex's nearest coarse vertex `down` [S] ([seeds, S, A])."""
    if cfg.agent.init_from_coarser and coarse_q is not None:
        return qlearning.init_from_coarser(jnp.asarray(coarse_q), jnp.asarray(down))
    if cfg.agent.q_init == 0:
        return None
    return jnp.full(tables.neighbors.shape, cfg.agent.q_init, cfg.agent.q_dtype)


def build_levels(cfg: schema.Config, cl_fn: Callable[[np.ndarray], np.ndarray] | None = None,
                 check_size: Callable[[LevelSize], None] | None = None
                 ) -> list[hierarchy.Level]:
    """The configured hierarchy (Sections III-IV): every level's c_l table, pseudo-goals, region.

    `cl_fn(points[K, N]) -> c_l[K]` defaults to the configured plant's goal output
    (`plant_table.goal_fn`). A
    bad setting raises a ConfigError naming the config settings, before any learning;
    `check_size` (`limits.SizeGuard`) sees every level's size before its c_l table exists.
    """
    d = cfg.discretization
    return _hierarchy(cfg, cl_fn, tuple(d.h), d.M, level_bands(cfg), check_size,
                      area=d.area_cap is not None)


def single_resolution_grid(cfg: schema.Config, levels: Sequence[hierarchy.Level]) -> GridLevel:
    """The baseline's grid: the finest spacing h^M over the whole domain (Eqs. 10-11).

    Raises ConfigError when h^M does not divide the domain (possible for non-integer 1/g_f).
    """
    a = cfg.airfoil
    return GridLevel(tuple(a.lower), tuple(a.upper), levels[-1].grid.h)


def build_single_resolution(cfg: schema.Config, levels: Sequence[hierarchy.Level],
                            cl_fn: Callable[[np.ndarray], np.ndarray] | None
                            ) -> hierarchy.Level:
    """The single-resolution baseline as a one-level hierarchy: finest spacing, final band."""
    return _hierarchy(cfg, cl_fn, levels[-1].grid.h, 1, [levels[-1].goal_band])[0]


def area_cost(cfg: schema.Config, table=None) -> Callable[[np.ndarray], np.ndarray]:
    """The configured cost of `area.choose_area`, ``points[K, N] -> float[K]``.

    ``moment``: |c_m| of the plant at the state points (the panel plant: c_m,c/4 by
    `panel.moment_table`); ``shape_distance``: to `discretization.area_reference`, each axis
    scaled by the domain's extent; any output name of the plant (``c_d``): that output, lower
    is better. `table`: the run's `PlantTable` (default: the configured plant's).
    """
    from multires_q.settings.plant_table import plant_table

    a, d = cfg.airfoil, cfg.discretization
    table = plant_table(cfg) if table is None else table

    def moment(points: np.ndarray) -> np.ndarray:
        """c_m at state points [K, N]."""
        return table(points, ("c_m",))[:, 0]

    if d.area_cost not in COSTS:
        name = d.area_cost
        table.plant.output_index(name, "discretization.area_cost")

        def output(points: np.ndarray) -> np.ndarray:
            return table(points, (name,))[:, 0]

        return output
    scale = [hi - lo for lo, hi in zip(a.lower, a.upper, strict=True)]
    return make_cost(d.area_cost, moment_fn=moment, reference=d.area_reference,
                     scale=scale, setting="discretization.area_cost")


def _hierarchy(cfg, cl_fn, h1, M, bands, check_size=None, area=False) -> list[hierarchy.Level]:
    """`hierarchy.build_hierarchy` on the configured domain, errors naming the config settings.

    `area`: refine by the cost-chosen area of interest (`discretization.area_*`).
    """
    from multires_q.settings.plant_table import goal_fn, plant_table

    a, d = cfg.airfoil, cfg.discretization
    if cl_fn is None:
        cl_fn = goal_fn(cfg, plant_table(cfg))
    extra = dict(cost=area_cost(cfg, getattr(cl_fn, "table", None)), cap=d.area_cap,
                 final_area=d.area_final) if area else {}
    try:
        return hierarchy.build_hierarchy(
            tuple(a.lower), tuple(a.upper), h1, d.g_f, M, cfg.goal.value,
            bands=bands, cl_fn=cl_fn, rule=d.rule, check_size=check_size,
            output=cfg.goal.output, **extra)
    except (SizeLimitError, PlantError):  # a plant's error names the plant and the point
        raise
    except ConfigError as err:  # name the config settings behind the function's arguments
        raise ConfigError(
            f"{err} [settings: discretization.h={list(d.h)}, discretization.g_f={d.g_f}, "
            f"discretization.M={d.M}, goal.value={cfg.goal.value}, goal.band/discretization."
            f"bands -> bands={[float(f'{b:.6g}') for b in level_bands(cfg)]}]"
        ) from None


def flight_settings(cfg: schema.Config, level_params: Sequence[level_env.EnvParams],
                    n_start: int | jax.Array, duration_s: float | None = None
                    ) -> tuple[FlightConfig, FlightParams]:
    """The operational stage's static `FlightConfig` and traced `FlightParams`.

    Args:
      level_params: the levels' `EnvParams` (the decision cap is the composite's, their sum).
      n_start: level-1 start vertices; duration_s: flight length (None: operational.horizon_s).
    """
    from multires_q.operational import dynamics, flight

    op, n = cfg.operational, len(cfg.airfoil.axes)

    def per_axis(values: float | Sequence[float]) -> jax.Array:
        return jnp.broadcast_to(jnp.asarray(values, jnp.float64), (n,))

    if op.actuator == "lag":
        act = dynamics.LagParams(per_axis(op.tau_s), per_axis(op.rate_max))
    else:
        act = dynamics.SecondOrderParams(per_axis(op.omega), per_axis(op.zeta),
                                         per_axis(op.rate_max))
    duration = op.horizon_s if duration_s is None else duration_s
    n_records = max(1, int(round(duration / (op.dt_s * op.record_every))))
    config = flight.FlightConfig(op.actuator, op.decision, n_records, op.record_every,
                                 op.tabu, op.cl_interpolation)
    flight.check_flight(config.decision, config.actuator, config.n_records,
                        config.record_every, config.cl_interpolation, prefix="operational.")
    params = flight.FlightParams(
        dt=op.dt_s, arrival_tol=op.arrival_tol, decision_interval=op.decision_interval_s,
        actuator=act, cap=int(sum(int(p.max_steps) for p in level_params)), n_start=n_start)
    return config, params


def baseline_skip_reason(cfg: schema.Config, levels: Sequence[hierarchy.Level]) -> dict | None:
    """Why the baseline is not trained, as summary.json records it: {reason, states, limit}."""
    a = cfg.airfoil
    n = single_resolution_counts(tuple(a.lower), tuple(a.upper), levels[-1].grid.h).states
    if not cfg.baseline.enabled:
        return {"reason": "baseline.enabled=false", "states": n, "limit": None}
    try:
        grid = single_resolution_grid(cfg, levels)
    except ConfigError as err:
        return {"reason": f"finest spacing does not divide the domain: {err}", "states": n,
                "limit": None}
    if grid.n_vertices > cfg.baseline.max_states:
        return {"reason": "states > baseline.max_states", "states": grid.n_vertices,
                "limit": cfg.baseline.max_states}
    return None
