"""Tests of the intervals: exact Student-t and normal quantiles, checked without scipy."""

import math

import numpy as np
import pytest

from multires_q.core import stats


def t_cdf(t: float, df: int) -> float:
    """Student-t CDF by integrating its density (Simpson's rule), independent of scipy."""
    c = math.exp(math.lgamma((df + 1) / 2) - math.lgamma(df / 2)) / math.sqrt(df * math.pi)
    u = np.linspace(0.0, t, 200_001)
    f = c * (1 + u**2 / df) ** (-(df + 1) / 2)
    h = u[1] - u[0]
    return 0.5 + h / 3 * (f[0] + f[-1] + 4 * f[1:-1:2].sum() + 2 * f[2:-1:2].sum())


def half_width_factor(n: int) -> float:
    """The t quantile the band of n seeds uses: half-width / (sd / sqrt(n))."""
    x = np.zeros((n, 1))
    x[0, 0] = 1e-3  # a small spread: the band stays inside [0, 1], unclipped
    mean, lower, upper = stats.summarize_over_seeds(x + 0.5)
    return float((upper[0] - mean[0]) / (x[:, 0].std(ddof=1) / math.sqrt(n)))


def test_summarize_over_seeds_gives_a_student_t_interval_or_min_max():
    success = np.array([[0.5, 1.0], [0.7, 1.0], [0.9, 1.0]])
    mean, lower, upper = stats.summarize_over_seeds(success)
    t2 = 0.95 / math.sqrt(2 * 0.975 * 0.025)  # closed form for 2 df: (2p - 1) / sqrt(2p(1-p))
    half = t2 * 0.2 / np.sqrt(3)  # t_{0.975, 2} * sd / sqrt(n), sd = 0.2
    np.testing.assert_allclose(mean, [0.7, 1.0])
    np.testing.assert_allclose(lower, [0.7 - half, 1.0], rtol=1e-12)
    np.testing.assert_allclose(upper, [min(0.7 + half, 1.0), 1.0], rtol=1e-12)
    _, lo, hi = stats.summarize_over_seeds(success, method="minmax")
    np.testing.assert_allclose(lo, [0.5, 1.0])
    np.testing.assert_allclose(hi, [0.9, 1.0])
    m1, l1, u1 = stats.summarize_over_seeds(success[:1])
    np.testing.assert_allclose([m1, l1, u1], [[0.5, 1.0]] * 3)


@pytest.mark.parametrize("n", [2, 5, 31, 40])
def test_the_seed_band_uses_the_exact_t_quantile_at_every_seed_count(n):
    """The quantile t has CDF 0.975 at n - 1 degrees of freedom, also past 30 (not 1.96)."""
    t = half_width_factor(n)
    assert t_cdf(t, n - 1) == pytest.approx(0.975, abs=1e-9)
    if n == 2:
        assert t == pytest.approx(math.tan(0.475 * math.pi), rel=1e-12)  # closed form, 1 df
    if n == 40:
        assert t > 2.02  # the table this replaced used 1.96 here


def test_binomial_interval_uses_the_normal_quantile():
    lo, hi = stats.binomial_interval(0.99, 10_000)
    half = (hi - lo) / 2
    z = half / math.sqrt(0.99 * 0.01 / 10_000)
    assert 0.5 * (1 + math.erf(z / math.sqrt(2))) == pytest.approx(0.975, abs=1e-12)
    assert stats.binomial_interval(1.0, 100) == (1.0, 1.0)


@pytest.mark.parametrize("df", [1, 2, 4, 9, 29, 39, 199, 1999])
def test_the_quantiles_are_scipy_stats_ppf_to_the_bit(df):
    """scipy.special's stdtrit/ndtri are what scipy.stats' ppf evaluates: the same bits, with
    a tenth of the import time (the summary's intervals are pinned by the golden run)."""
    from scipy import stats as scipy_stats

    assert stats._t_quantile(df) == float(scipy_stats.t.ppf(0.975, df))
    assert stats._normal_quantile() == float(scipy_stats.norm.ppf(0.975))
