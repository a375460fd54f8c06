"""Flights measured: each run's settling, settling time and overshoot, and their statistics.

`fly_from` flies a batch (`flight.fly_batch`) and measures every run (`cl_metrics`): settled
(in the final band |c_l - g| <= delta^M at the end and from the settling time on), settling
time, overshoot past g; `summarize_flights` reports these and the actuator travel with
intervals over seeds (`seed_stats`, `fraction_stats`), and `table_vs_panel` checks the
interpolated c_l against the plant at sampled points.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from multires_q.core import stats
from multires_q.operational.flight import (
    FlightConfig,
    FlightParams,
    FlightState,
    FlightTables,
    History,
    fly_batch,
)
from multires_q.xla import aot

if TYPE_CHECKING:
    import numpy.typing as npt


def cl_metrics(times: jax.Array, cl: jax.Array, goal: float | jax.Array,
               band: float | jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Settling, settling time and overshoot of one c_l history (samples at `times` [T]).

    settled: |c_l - g| <= band at the last sample; settling time: the first sample time from
    which every later sample is in the band (inf if not settled); overshoot: how far c_l went
    past g on the far side from where it started, max(0, max_t s (c_l - g)), s = sign(g - c_l0).
    """
    out = jnp.abs(cl - goal) > band
    idx = jnp.arange(cl.shape[0])
    last_out = jnp.max(jnp.where(out, idx, -1))
    settled = ~out[-1]
    settle = jnp.where(settled, times[jnp.minimum(last_out + 1, cl.shape[0] - 1)], jnp.inf)
    settle = jnp.where(last_out < 0, times[0], settle)
    side = jnp.sign(goal - cl[0])
    overshoot = jnp.maximum(0.0, jnp.max(side * (cl - goal)))
    return settled, settle, overshoot


class Flights(NamedTuple):
    """A batch of flights [B seeds, R runs] and their per-run metrics."""

    final: FlightState
    history: History  # leaves [B, R, T, ...]
    times: np.ndarray  # float64[T] sample times (s)
    settled: np.ndarray  # bool[B, R]
    settling_time: np.ndarray  # float64[B, R] (inf where not settled)
    overshoot: np.ndarray  # float64[B, R]


@aot.jit
def _batch_metrics(cl, times, goal, band):
    return jax.vmap(jax.vmap(lambda c: cl_metrics(times, c, goal, band)))(cl)


def batch_metrics(history: History, times: np.ndarray, goal: float,
                  band: float) -> tuple[np.ndarray, ...]:
    """`cl_metrics` of every history [B, R, T]: (settled, settling time, overshoot) [B, R]."""
    out = _batch_metrics(history.cl, jnp.asarray(times), jnp.float64(goal), jnp.float64(band))
    return tuple(np.asarray(a) for a in out)


def fly_from(ft: FlightTables, q: jax.Array, step_keys: jax.Array, state: FlightState,
             p: FlightParams, config: FlightConfig, goal: float, band: float) -> Flights:
    """Fly a batch from given states (leaves [B, R, ...]) and measure every run.

    Args:
      q: float[B, M, S_max, A] stacked tables (`stack_q`); step_keys: [B, R] run keys.
    """
    final, hist = fly_batch(ft, q, step_keys, state, p, config)
    times = (np.arange(config.n_records) + 1) * config.record_every * float(p.dt)
    return Flights(final, hist, times, *batch_metrics(hist, times, goal, band))


def seed_stats(per_seed: npt.ArrayLike) -> dict:
    """Mean and 95 % t-interval over seeds of one number per seed, float[B] (seeds without
    one: NaN, left out)."""
    per_seed = np.asarray(per_seed, np.float64)
    finite = per_seed[np.isfinite(per_seed)]
    mean, lower, upper = stats.mean_interval(finite) if finite.size else (None,) * 3
    return {"mean": mean, "lower": lower, "upper": upper,
            "per_seed": [float(v) if np.isfinite(v) else None for v in per_seed]}


def fraction_stats(per_seed: npt.ArrayLike) -> dict:
    """`seed_stats` of a fraction float[B], its interval clipped to [0, 1]
    (`stats.summarize_over_seeds`)."""
    per_seed = np.asarray(per_seed, np.float64)
    mean, lower, upper = stats.summarize_over_seeds(per_seed[:, None])
    return {"mean": float(mean[0]), "lower": float(lower[0]), "upper": float(upper[0]),
            "per_seed": [float(v) for v in per_seed]}


def _quantiles(x) -> dict:
    x = np.asarray(x, np.float64)
    x = x[np.isfinite(x)]
    if not x.size:
        return {"median": None, "p90": None, "max": None}
    return {"median": float(np.median(x)), "p90": float(np.quantile(x, 0.9)),
            "max": float(x.max())}


def summarize_flights(f: Flights) -> dict:
    """Success, settling time, overshoot and actuator effort, with intervals over seeds."""
    num_seeds, runs = f.settled.shape
    pooled = float(f.settled.mean())
    settle = np.where(f.settled, f.settling_time, np.nan)
    with np.errstate(invalid="ignore"):
        settle_seed = np.array([np.nanmean(s) if np.isfinite(s).any() else np.nan
                                for s in settle])
    travel = np.asarray(f.final.travel)  # [B, R, N]
    return {
        "runs_per_seed": int(runs), "seeds": int(num_seeds),
        "success": fraction_stats(f.settled.mean(axis=1)),
        "success_pooled": pooled,
        "success_pooled_interval": list(stats.binomial_interval(pooled, f.settled.size)),
        "agent_success": fraction_stats(np.asarray(f.final.success).mean(axis=1)),
        "settling_time_s": {**seed_stats(settle_seed), **_quantiles(settle)},
        "overshoot": {**seed_stats(f.overshoot.mean(axis=1)), **_quantiles(f.overshoot)},
        "travel": {**seed_stats(travel.sum(-1).mean(axis=1)), **_quantiles(travel.sum(-1)),
                   "per_axis_mean": [float(v) for v in travel.mean(axis=(0, 1))]},
        "decisions": seed_stats(np.asarray(f.final.decisions).mean(axis=1)),
        "sample_interval_s": float(f.times[0]),
    }


def table_vs_panel(f: Flights, cl_fn: Callable[[np.ndarray], npt.ArrayLike],
                   points: int) -> dict:
    """Interpolated c_l against the panel solver `cl_fn` at `points` evenly spaced samples.

    `cl_fn(x)` maps shapes float64[K, N] to c_l [K].
    """
    x = np.asarray(f.history.x).reshape(-1, f.history.x.shape[-1])
    table = np.asarray(f.history.cl).reshape(-1)
    idx = np.unique(np.linspace(0, len(x) - 1, min(points, len(x))).astype(np.int64))
    err = np.abs(np.asarray(cl_fn(x[idx]), np.float64) - table[idx])
    return {"points": int(len(idx)), "max_abs": float(err.max()),
            "mean_abs": float(err.mean())}

