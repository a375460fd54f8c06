"""The viscous plant: c_l, c_d and c_m,c/4 of NACA 4-digit sections by NeuralFoil.

NeuralFoil (Sharpe and Hansman, 2025) is a neural network trained on XFOIL's viscous analyses;
it takes a section as 8 + 8 Kulfan weights, a leading-edge weight and a TE thickness. Each
distinct (t, m, p) is fitted once (`plants.kulfan`, in NumPy over all shapes), then every point
goes through the network in one batched call, with the alpha, Reynolds and moment corrections
of `neuralfoil.get_aero_from_airfoil`. `confidence` is the network's `analysis_confidence`.
neuralfoil and aerosandbox are imported only when a table is evaluated (`pip install -e
'.[viscous]'`).
"""

from __future__ import annotations

import importlib.util
import math
from importlib import metadata

import numpy as np

from multires_q.core.errors import ConfigError
from multires_q.plants import kulfan, naca
from multires_q.plants.base import Output, Plant

MODEL_SIZES = ("xxsmall", "xsmall", "small", "medium", "large", "xlarge", "xxlarge", "xxxlarge")
CHUNK = 50_000  # points per network call: its hidden layers are [CHUNK, width] arrays
MISSING = "plant=neuralfoil needs the neuralfoil package: pip install -e '.[viscous]'"


def _positive(setting: str, value) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{setting} must be a number, got {value!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise ConfigError(f"{setting} must be finite and > 0, got {value!r}")
    return x


def _require_package() -> None:
    if importlib.util.find_spec("neuralfoil") is None:
        raise ConfigError(MISSING)


class NeuralFoilPlant(Plant):
    """c_l, c_d, c_m,c/4 and NeuralFoil's confidence at (t %, m %, p, alpha deg) points.

    Args:
      reynolds: the chord Reynolds number.
      mach: 0 only: NeuralFoil 0.3.3 has no Mach input (its networks are incompressible).
      model_size: one of `MODEL_SIZES` (larger: slower, closer to XFOIL).
      n_crit: the e^N transition amplification factor (9: XFOIL's "average wind tunnel").
    """

    name = "neuralfoil"
    axes = naca.AXES
    outputs = (Output("c_l"), Output("c_d"), Output("c_m"), Output("confidence"))

    def __init__(self, reynolds: float = 1e6, mach: float = 0.0, model_size: str = "large",
                 n_crit: float = 9.0):
        self.reynolds = _positive("plant.reynolds", reynolds)
        try:
            self.mach = float(mach)
        except (TypeError, ValueError):
            raise ConfigError(f"plant.mach must be a number, got {mach!r}") from None
        if self.mach != 0.0:
            raise ConfigError(f"plant.mach={mach!r}: NeuralFoil 0.3.3 has no Mach input (its "
                              "networks are incompressible); only plant.mach=0 is supported")
        if model_size not in MODEL_SIZES:
            raise ConfigError(f"plant.model_size={model_size!r} is not one of {list(MODEL_SIZES)}")
        self.model_size = model_size
        self.n_crit = _positive("plant.n_crit", n_crit)
        _require_package()

    def evaluate(self, points: np.ndarray) -> np.ndarray:
        """float64[K, 4] (c_l, c_d, c_m, confidence) at points [K, 4] (t %, m %, p, alpha deg)."""
        points = np.asarray(points, dtype=np.float64)
        if not len(points):
            return np.empty((0, len(self.outputs)))
        shapes, which = np.unique(points[:, :3], axis=0, return_inverse=True)
        fit = kulfan.fit_naca(shapes[:, 0] / 100, shapes[:, 1] / 100, shapes[:, 2])
        which = which.reshape(-1)
        return np.concatenate([self._network(fit, which[s], points[s, 3])
                               for s in _chunks(len(points))])

    def _network(self, fit: kulfan.KulfanShapes, which: np.ndarray, alpha: np.ndarray
                 ) -> np.ndarray:
        """One batched NeuralFoil call at K points, shape `which[K]` of `fit`, alpha [K]."""
        try:
            import neuralfoil
        except ImportError:
            raise ConfigError(MISSING) from None
        params = {k: (v[:, which] if v.ndim == 2 else v[which])
                  for k, v in fit.parameters().items()}
        rot, scale = fit.rotation_deg[which], fit.scale[which]
        out = neuralfoil.get_aero_from_kulfan_parameters(
            kulfan_parameters=params, alpha=alpha + rot, Re=self.reynolds / scale,
            n_crit=self.n_crit, model_size=self.model_size)
        # c_m about the original section's quarter chord (get_aero_from_airfoil's correction)
        rad = np.radians(rot)
        x_qc = -fit.x_translation[which] + 0.25 * np.cos(rad) / scale - 0.25
        y_qc = -fit.y_translation[which] + 0.25 * np.sin(-rad) / scale
        c_m = out["CM"] - out["CL"] * x_qc + out["CD"] * y_qc
        return np.stack([out["CL"], out["CD"], c_m, out["analysis_confidence"]], axis=1)

    def identity(self) -> str:
        return (f"neuralfoil(neuralfoil={metadata.version('neuralfoil')}, "
                f"aerosandbox={metadata.version('aerosandbox')}, model_size={self.model_size}, "
                f"reynolds={self.reynolds!r}, mach={self.mach!r}, n_crit={self.n_crit!r}, "
                f"xtr_upper=1.0, xtr_lower=1.0, kulfan=({kulfan.SETTINGS}))")


def _chunks(k: int) -> list[slice]:
    return [slice(i, min(i + CHUNK, k)) for i in range(0, k, CHUNK)]
