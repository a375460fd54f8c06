"""Intervals over seeds: the 95 % band of a success curve."""

from __future__ import annotations

import math

import numpy as np

from multires_q.errors import ConfigError

# Two-sided 95 % Student-t quantiles t_{0.975, df}, df = 1..30 (beyond: normal 1.96).
_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179,
         2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064,
         2.060, 2.056, 2.052, 2.048, 2.045, 2.042)


def summarize_over_seeds(success, method: str = "t"):
    """Mean and 95 % band over seeds (axis 0) of success rates [seeds, R].

    method "t": mean +- t_{0.975, n-1} * sd / sqrt(n) (sample sd, ddof=1), a 95 % Student-t
    interval for the mean over seeds, clipped to [0, 1]; one seed gives a zero-width band.
    method "minmax": the band is the min and max over seeds.

    Returns:
      (mean, lower, upper) NumPy float64 arrays of shape [R].
    """
    x = np.asarray(success, dtype=np.float64)
    if x.ndim < 1 or x.shape[0] < 1:
        raise ConfigError(f"success must have a leading seed axis, got shape {x.shape}")
    mean = x.mean(axis=0)
    if method == "minmax":
        return mean, x.min(axis=0), x.max(axis=0)
    if method != "t":
        raise ConfigError(f"method must be 't' or 'minmax', got {method!r}")
    n = x.shape[0]
    if n == 1:
        return mean, mean.copy(), mean.copy()
    t = _T975[n - 2] if n - 1 <= len(_T975) else 1.96
    half = t * x.std(axis=0, ddof=1) / math.sqrt(n)
    return mean, np.clip(mean - half, 0.0, 1.0), np.clip(mean + half, 0.0, 1.0)


def binomial_interval(p: float, n: int) -> tuple[float, float]:
    """95 % interval of a success fraction p from n independent runs (normal approximation)."""
    half = 1.96 * math.sqrt(p * (1 - p) / n)
    return max(0.0, p - half), min(1.0, p + half)
