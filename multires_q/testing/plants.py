"""Toy plants for tests: a closed-form goal set, and plants that fail in each way a plant can.

`plane(points) = x_0 + x_1`: on [0, 1]^2 its goal set x_0 + x_1 = g is a diagonal, so every
level's pseudo-goals can be written down by hand. The others return NaN, a wrong shape, or
raise, for the one-line errors a bad plant gets before any learning.
"""

from __future__ import annotations

import numpy as np

from multires_q.plants.function import FunctionPlant


def plane(points: np.ndarray) -> np.ndarray:
    """x_0 + x_1 at points [K, N] -> [K]."""
    return points[:, 0] + points[:, 1]


def lift_like(points: np.ndarray) -> np.ndarray:
    """c_l-like values over (thickness %, camber %): 0.115 m + 0.002 (t - 14)."""
    return 0.115 * points[:, 1] + 0.002 * (points[:, 0] - 14.0)


def returns_nan(points: np.ndarray) -> np.ndarray:
    """`lift_like`, with NaN wherever camber is 2.5 % (a solver that failed there)."""
    out = lift_like(points)
    out[np.isclose(points[:, 1], 2.5)] = np.nan
    return out


def wrong_shape(points: np.ndarray) -> np.ndarray:
    """Two columns where one output is declared."""
    return np.stack([lift_like(points)] * 2, axis=1)


def raises(points: np.ndarray) -> np.ndarray:
    """A plant whose solver fails."""
    raise RuntimeError("the solver diverged")


# A Plant declared on the unit square (for a state box outside its declared bounds).
UNIT_SQUARE = FunctionPlant(plane, axes=[("x", 0.0, 1.0), ("y", 0.0, 1.0)], outputs=["s"],
                            name="unit_square")
