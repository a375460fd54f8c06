"""multires_q: multiresolution state-space discretization for tabular Q-learning, in JAX.

Reproduces "Multiresolution State-Space Discretization Method for Q-Learning" (morphing
NACA airfoil; thickness and camber learned on progressively finer grids). Public API only,
loaded lazily: importing the package changes nothing in the process (no JAX flags, no
matplotlib backend) and imports no module until one of its names is used.

Layers, bottom up (each imports only those below it; `docs/architecture.md`): core, xla,
aero and discretization, plants, learning and agents, drivers, settings, envs, reporting,
experiment.
"""

from multires_q.core.exports import lazy_exports

_EXPORTS = {
    "AgentParams": "learning.learner",
    "Axis": "plants.base",
    "FunctionPlant": "plants.function",
    "LearnResult": "experiment.api",
    "Output": "plants.base",
    "PanelPlant": "plants.panel",
    "Plant": "plants.base",
    "PlantError": "plants.base",
    "Config": "settings.schema",
    "ConfigError": "core.errors",
    "EnvParams": "learning.level_env",
    "GridLevel": "discretization.grid",
    "LearnerConfig": "learning.learner",
    "Level": "discretization.hierarchy",
    "LevelTables": "learning.level_env",
    "build_hierarchy": "discretization.hierarchy",
    "composite_success": "learning.composite",
    "float64": "core.precision",
    "hierarchy_counts": "discretization.hierarchy",
    "init_learner": "learning.qlearning",
    "learn": "experiment.api",
    "level_maps": "discretization.crosslevel",
    "lift_coefficient": "aero.panel",
    "lift_table": "aero.panel",
    "locate": "discretization.crosslevel",
    "make_env": "learning.level_env",
    "make_tables": "learning.level_env",
    "optimal_q": "learning.planning",
    "pseudo_goals": "discretization.hierarchy",
    "refine": "discretization.refine",
    "single_resolution_counts": "discretization.grid",
    "solve_airfoil": "aero.solver",
    "solve_airfoils": "aero.solver",
    "success_rate": "learning.evaluate",
    "summarize_over_seeds": "core.stats",
    "train_chunks": "learning.qlearning",
    "train_level": "drivers.training",
    "value_and_policy": "learning.planning",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
__version__ = "0.1.0"
