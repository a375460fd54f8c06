"""NACA 4-digit sections as NeuralFoil's Kulfan (CST) parameters, fitted for many shapes at once.

The same numbers as aerosandbox 4.2's `get_NACA_coordinates` (cosine spacing, 200 points per
side, the open 0.1015 trailing edge), `aerosandbox.Airfoil.normalize(return_dict=True)` and
`to_kulfan_airfoil(n_weights_per_side=8, normalize_coordinates=False)` (a linear least-squares
fit on the CST basis with Kulfan's leading-edge modification and a trailing-edge thickness), as
`neuralfoil.get_aero_from_airfoil` chains them; here in NumPy over a batch of shapes instead of
one aerosandbox object per shape (`tests/test_neuralfoil.py` checks them against aerosandbox).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

POINTS_PER_SIDE = 200  # aerosandbox's default for get_NACA_coordinates
WEIGHTS_PER_SIDE = 8  # what NeuralFoil's networks take
N1, N2 = 0.5, 1.0  # the class function of a round-nosed, sharp-tailed section
SETTINGS = (f"naca_points_per_side={POINTS_PER_SIDE}, weights_per_side={WEIGHTS_PER_SIDE}, "
            f"N1={N1}, N2={N2}, leading_edge_modification=True, least_squares")


class KulfanShapes(NamedTuple):
    """Kulfan parameters of S normalized sections and the normalization that made them.

    Weights are [8, S] (NeuralFoil indexes the weight first); the rest [S]. `rotation_deg` is
    added to alpha, `scale` divides the Reynolds number, and the translations move c_m to the
    original quarter chord, as `neuralfoil.get_aero_from_airfoil` does.
    """

    upper_weights: np.ndarray
    lower_weights: np.ndarray
    leading_edge_weight: np.ndarray
    TE_thickness: np.ndarray
    rotation_deg: np.ndarray
    scale: np.ndarray
    x_translation: np.ndarray
    y_translation: np.ndarray

    def parameters(self) -> dict[str, np.ndarray]:
        """The dict `neuralfoil.get_aero_from_kulfan_parameters` takes."""
        return {"upper_weights": self.upper_weights, "lower_weights": self.lower_weights,
                "leading_edge_weight": self.leading_edge_weight,
                "TE_thickness": self.TE_thickness}


def _cosspace(num: int) -> np.ndarray:
    """aerosandbox's `cosspace(0, 1, num)`, endpoints exact."""
    x = 0.5 + 0.5 * np.cos(np.linspace(np.pi, 0.0, num))
    x[0], x[-1] = 0.0, 1.0
    return x


def naca_coordinates(thickness: np.ndarray, camber: np.ndarray, position: np.ndarray
                     ) -> np.ndarray:
    """float64[S, 399, 2]: upper TE -> LE -> lower TE, from fractions of chord [S] each."""
    t, m = np.asarray(thickness, float)[:, None], np.asarray(camber, float)[:, None]
    p = np.asarray(position, float)[:, None]
    p = np.where(p == 0, 0.5, p)  # aerosandbox's guard for 00xx names
    x = _cosspace(POINTS_PER_SIDE)[None, :]
    y_t = 5 * t * (0.2969 * x ** 0.5 - 0.1260 * x - 0.3516 * x ** 2 + 0.2843 * x ** 3
                   - 0.1015 * x ** 4)
    fore = x <= p
    y_c = np.where(fore, m / p ** 2 * (2 * p * x - x ** 2),
                   m / (1 - p) ** 2 * ((1 - 2 * p) + 2 * p * x - x ** 2))
    slope = np.where(fore, 2 * m / p ** 2 * (p - x), 2 * m / (1 - p) ** 2 * (p - x))
    theta = np.arctan(slope)
    x_u, y_u = x - y_t * np.sin(theta), y_c + y_t * np.cos(theta)
    x_l, y_l = x + y_t * np.sin(theta), y_c - y_t * np.cos(theta)
    xs = np.concatenate([x_u[:, ::-1], x_l[:, 1:]], axis=1)
    ys = np.concatenate([y_u[:, ::-1], y_l[:, 1:]], axis=1)
    return np.stack([xs, ys], axis=2)


def normalize(coords: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """LE (the point farthest from the TE midpoint) at 0, TE at (1, 0), as
    `aerosandbox.Airfoil.normalize` does."""
    rows = np.arange(len(coords))
    te = (coords[:, 0] + coords[:, -1]) / 2
    dist = np.linalg.norm(coords - te[:, None], axis=2)
    le = np.argmax(dist, axis=1)
    shift = -coords[rows, le]
    scale = 1 / dist[rows, le]
    moved = (coords + shift[:, None]) * scale[:, None, None]
    te = (moved[:, 0] + moved[:, -1]) / 2
    angle = -np.arctan2(te[:, 1], te[:, 0])
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    x, y = moved[..., 0], moved[..., 1]
    out = np.stack([c * x - s * y, s * x + c * y], axis=2)
    return out, {"rotation_deg": np.degrees(angle), "scale": scale, "x_translation": shift[:, 0],
                 "y_translation": shift[:, 1]}


def _design(coords: np.ndarray) -> np.ndarray:
    """float64[S, P, 18]: the CST basis (lower, upper), the LE mode and the TE thickness."""
    x = coords[..., 0]
    upper = np.arange(x.shape[1])[None, :] <= np.argmin(x, axis=1)[:, None]
    n = WEIGHTS_PER_SIDE - 1
    ones = np.ones((*x.shape, 1))
    # x**k and (1 - x)**(n - k) by running products: float pow is most of the fit's time
    xk = np.cumprod(np.concatenate([ones, np.repeat(x[..., None], n, axis=2)], axis=2), axis=2)
    rk = np.cumprod(np.concatenate([ones, np.repeat(1 - x[..., None], n, axis=2)], axis=2),
                    axis=2)[..., ::-1]
    bern = np.array([math.comb(n, k) for k in range(n + 1)], float) * xk * rk
    basis = (np.sqrt(x) * (1 - x))[..., None] * bern  # the class function, N1 = 0.5, N2 = 1
    le_mode = x * np.maximum(1 - x, 0) ** (WEIGHTS_PER_SIDE + 0.5)
    te = np.where(upper, x / 2, -x / 2)
    return np.concatenate([np.where(upper[..., None], 0, basis),
                           np.where(upper[..., None], basis, 0), le_mode[..., None],
                           te[..., None]], axis=2)


def _least_squares(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-shape least squares [S, P, n], [S, P] -> [S, n] by a batched QR."""
    q, r = np.linalg.qr(a)
    return np.linalg.solve(r, np.einsum("spn,sp->sn", q, b)[..., None])[..., 0]


def fit_naca(thickness: np.ndarray, camber: np.ndarray, position: np.ndarray) -> KulfanShapes:
    """Kulfan parameters of NACA sections (fractions of chord, [S] each), normalized first.

    A fit whose TE thickness comes out negative is redone with it fixed at 0, as aerosandbox does.
    """
    coords, norm = normalize(naca_coordinates(thickness, camber, position))
    a, b = _design(coords), coords[..., 1]
    sol = _least_squares(a, b)
    closed = sol[:, -1] < 0
    if closed.any():
        sol[closed, :-1] = _least_squares(a[closed, :, :-1], b[closed])
        sol[closed, -1] = 0.0
    w = WEIGHTS_PER_SIDE
    return KulfanShapes(upper_weights=sol[:, w:2 * w].T, lower_weights=sol[:, :w].T,
                        leading_edge_weight=sol[:, -2], TE_thickness=sol[:, -1], **norm)
