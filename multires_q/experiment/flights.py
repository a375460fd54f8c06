"""The operational evaluation of a run: its composite agent flown through the morphing dynamics.

`evaluate(cfg, ...)` flies `operational.starts` runs per seed (the Monte Carlo's level-1
starts, epsilon = 0, `operational.flight`) with the configured actuator, measures each run
(`operational.summary`: settling into the final band, settling time, overshoot, travel), checks
the table c_l against the panel solver at sampled trajectory points, and keeps a few flights for
the figure.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from multires_q.core.rng import Purpose, purpose_keys
from multires_q.learning.level_env import level_tables
from multires_q.operational import flight, summary
from multires_q.settings import adapter, schema

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    import jax
    from jax.typing import ArrayLike

    from multires_q.discretization.crosslevel import LevelMaps
    from multires_q.discretization.hierarchy import Level
    from multires_q.drivers.training import LevelResult
    from multires_q.learning.level_env import EnvParams

log = logging.getLogger("multires_q")


class FlightReport(NamedTuple):
    """What a run keeps of its flights: the summary and the arrays of the plotted ones."""

    summary: dict
    times: np.ndarray  # float64[T]
    x: np.ndarray  # float64[K, T, N] shape of the plotted flights
    cmd: np.ndarray  # float64[K, T, N]
    cl: np.ndarray  # float64[K, T]
    goal: np.ndarray | float  # reference c_l (float[T] for a goal sequence)
    band: float
    segments: tuple[float, ...] = ()  # segment start times (goal sequence)


def check_cl(flights: summary.Flights, cfg: schema.Config,
             cl_fn: Callable[[np.ndarray], np.ndarray]) -> dict | None:
    """Table-vs-panel c_l at `operational.cl_check_points` samples, against cl_tolerance."""
    op = cfg.operational
    if not op.cl_check_points:
        return None
    check = summary.table_vs_panel(flights, cl_fn, op.cl_check_points)
    check["tolerance"] = op.cl_tolerance
    check["within_tolerance"] = bool(check["max_abs"] <= op.cl_tolerance)
    if not check["within_tolerance"]:
        log.warning("operational: table c_l differs from the panel solver by up to %.3g "
                    "(operational.cl_tolerance=%g)", check["max_abs"], op.cl_tolerance)
    return check


def fly_run(cfg: schema.Config, seeds: Sequence[int], levels: Sequence[Level], maps: LevelMaps,
            qs: Sequence[ArrayLike], level_params: Sequence[EnvParams]
            ) -> tuple[summary.Flights, jax.Array]:
    """Fly `operational.starts` runs per seed of the composite agent with final tables qs
    (one [seeds, S_j, A] per level) from the Monte Carlo's starts; returns (Flights, keys).

    Returns:
      (Flights with leaves [seeds, operational.starts, ...], the typed keys [seeds]).
    """
    op = cfg.operational
    ft = flight.flight_tables(levels, maps)
    keys = purpose_keys(seeds, Purpose.OPERATIONAL, 0)
    state, step_keys, n_start = flight.start_states(
        ft, level_tables(levels[0]), keys, op.starts, op.actuator)
    config, params = adapter.flight_settings(cfg, level_params, n_start)
    f = summary.fly_from(ft, flight.stack_q(qs), step_keys, state, params, config,
                         cfg.goal.value, levels[-1].goal_band)
    return f, keys


def evaluate(cfg: schema.Config, seeds: Sequence[int], levels: Sequence[Level],
             maps: LevelMaps, results: Sequence[LevelResult],
             level_params: Sequence[EnvParams],
             cl_fn: Callable[[np.ndarray], np.ndarray]) -> FlightReport:
    """Fly the run's composite agent (final Q of every level) and summarize the flights."""
    op = cfg.operational
    f, _ = fly_run(cfg, seeds, levels, maps, [r.q_final for r in results], level_params)
    doc = {"actuator": op.actuator, "decision": op.decision, "dt_s": op.dt_s,
           "horizon_s": float(f.times[-1]), "final_band": levels[-1].goal_band,
           **summary.summarize_flights(f), "cl_table_vs_panel": check_cl(f, cfg, cl_fn)}
    k = min(op.plot_runs, op.starts)
    h = f.history
    return FlightReport(doc, f.times, np.asarray(h.x[0, :k]), np.asarray(h.cmd[0, :k]),
                        np.asarray(h.cl[0, :k]), cfg.goal.value, levels[-1].goal_band)
