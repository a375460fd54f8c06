"""Tests of the intervals over seeds."""

import numpy as np

from multires_q import stats as S


def test_summarize_over_seeds_gives_a_student_t_interval_or_min_max():
    success = np.array([[0.5, 1.0], [0.7, 1.0], [0.9, 1.0]])
    mean, lower, upper = S.summarize_over_seeds(success)
    half = 4.303 * 0.2 / np.sqrt(3)  # t_{0.975, 2} * sd / sqrt(n)
    np.testing.assert_allclose(mean, [0.7, 1.0])
    np.testing.assert_allclose(lower, [0.7 - half, 1.0])
    np.testing.assert_allclose(upper, [min(0.7 + half, 1.0), 1.0])
    _, lo, hi = S.summarize_over_seeds(success, method="minmax")
    np.testing.assert_allclose(lo, [0.5, 1.0])
    np.testing.assert_allclose(hi, [0.9, 1.0])
    m1, l1, u1 = S.summarize_over_seeds(success[:1])
    np.testing.assert_allclose([m1, l1, u1], [[0.5, 1.0]] * 3)
