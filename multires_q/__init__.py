"""multires_q: multiresolution state-space discretization for tabular Q-learning, in JAX.

Reproduces "Multiresolution State-Space Discretization Method for Q-Learning" (morphing
NACA airfoil; thickness and camber learned on progressively finer grids). The top level holds
one kind of name: what runs the method on a system (`learn`, `LearnResult`, `Config`, the
plants and their interface, `ConfigError`, the `float64` scope). The paper's building blocks
are in their subpackages (`multires_q.discretization.hierarchy.build_hierarchy`).

Loaded lazily (PEP 562): importing the package changes nothing in the process (no JAX flags,
no matplotlib backend) and imports no module until one of its names is used. The
`TYPE_CHECKING` block below names the same imports for editors and type checkers
(`tests/test_api.py` keeps it equal to `_EXPORTS`).

Layers, bottom up (each imports only those below it; `docs/architecture.md`): core, xla,
aero and discretization, plants, learning and agents, drivers, settings, envs, reporting,
experiment.
"""

from typing import TYPE_CHECKING

from multires_q.core.exports import lazy_exports

_EXPORTS = {
    "Axis": "plants.base",
    "Config": "settings.schema",
    "ConfigError": "core.errors",
    "FunctionPlant": "plants.function",
    "LearnResult": "experiment.api",
    "NeuralFoilPlant": "plants.neuralfoil",
    "Output": "plants.base",
    "PanelPlant": "plants.panel",
    "Plant": "plants.base",
    "PlantError": "plants.base",
    "float64": "core.precision",
    "learn": "experiment.api",
}

if TYPE_CHECKING:  # the same names, imported eagerly for tools only (`x as x`: re-exported)
    from multires_q.core.errors import ConfigError as ConfigError
    from multires_q.core.precision import float64 as float64
    from multires_q.experiment.api import LearnResult as LearnResult
    from multires_q.experiment.api import learn as learn
    from multires_q.plants.base import Axis as Axis
    from multires_q.plants.base import Output as Output
    from multires_q.plants.base import Plant as Plant
    from multires_q.plants.base import PlantError as PlantError
    from multires_q.plants.function import FunctionPlant as FunctionPlant
    from multires_q.plants.neuralfoil import NeuralFoilPlant as NeuralFoilPlant
    from multires_q.plants.panel import PanelPlant as PanelPlant
    from multires_q.settings.schema import Config as Config
else:
    __getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

__all__ = sorted(_EXPORTS)
__version__ = "0.1.0"
