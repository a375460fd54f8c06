"""The configured plant and its tables over the configured state box.

`make_plant(cfg)` builds the plant the config names (`plant.kind`: ``panel``, the default;
``neuralfoil``; ``function``, a dotted path resolved as Hydra resolves ``_target_``).
`plant_table(cfg, plant)` is the `plants.base.PlantTable` over `cfg.airfoil.axes`, the other
plant axes at their fixed values (the airfoil's `thickness`, `camber`, ... for NACA plants,
`plant.fixed` for others), cached under `panel.cache_dir`. `check_plant_settings` names the
setting behind every mismatch between the config and the plant (an unknown output, axes outside
the declared bounds) before any table is computed; `goal_fn` is the goal's output as the
hierarchy reads it, ``points[K, N] -> float64[K]``.
"""

from __future__ import annotations

import logging

from multires_q.core.errors import ConfigError
from multires_q.discretization.area import COSTS
from multires_q.plants import naca
from multires_q.plants.base import OutputFn, Plant, PlantTable
from multires_q.plants.neuralfoil import NeuralFoilPlant
from multires_q.plants.panel import PanelPlant
from multires_q.settings import schema

log = logging.getLogger("multires_q")

KINDS = ("panel", "neuralfoil", "function")  # `plant.kind`: what `make_plant` builds


def make_plant(cfg: schema.Config) -> Plant:
    """The plant `cfg.plant` names (a ConfigError naming the setting when it cannot be made)."""
    pc = cfg.plant
    if pc.kind == "panel":
        p = cfg.panel
        return PanelPlant(n_panels=p.n_panels, cache_dir=p.cache_dir if p.use_cache else None,
                          fit=p.fit, fit_tol=p.fit_tol, progress=cfg.progress)
    if pc.kind == "neuralfoil":
        return NeuralFoilPlant(reynolds=pc.reynolds, mach=pc.mach, model_size=pc.model_size)
    if pc.kind == "function":
        return function_plant(cfg)
    raise ConfigError(f"plant.kind must be one of {KINDS}, got {pc.kind!r}")


def function_plant(cfg: schema.Config) -> Plant:
    """`plant.target`: a `Plant` (an instance, or a class made with no arguments), or a plain
    function of the state.

    A plain function ``fn(points[K, N]) -> [K, n_outputs]`` is declared on the state box itself
    (`airfoil.axes`, `airfoil.lower/upper`) with outputs `plant.outputs`.
    """
    import inspect

    from multires_q.plants.function import FunctionPlant, load_function

    pc, a = cfg.plant, cfg.airfoil
    if pc.target is None:
        raise ConfigError("plant.kind=function needs plant.target='package.module.function'")
    fn = load_function(pc.target, "plant.target")
    if isinstance(fn, Plant):
        return fn
    if inspect.isclass(fn) and issubclass(fn, Plant):
        return fn()
    return FunctionPlant(fn, list(zip(a.axes, a.lower, a.upper, strict=True)),
                         list(pc.outputs), name=pc.target)


def fixed_values(cfg: schema.Config, plant: Plant) -> dict[str, float]:
    """Values of the plant's axes that are not state axes."""
    a = cfg.airfoil
    if set(plant.axis_names) == set(naca.AXIS_NAMES):
        return a.fixed_values()
    fixed = {k: float(v) for k, v in dict(cfg.plant.fixed).items()}
    return {k: v for k, v in fixed.items() if k not in a.axes}


def plant_outputs(kind: str) -> tuple[str, ...] | None:
    """The output names of a built-in airfoil plant (None for a function plant)."""
    plant = {"panel": PanelPlant, "neuralfoil": NeuralFoilPlant}.get(kind)
    return None if plant is None else tuple(o.name for o in plant.outputs)


def plant_table(cfg: schema.Config, plant: Plant | None = None) -> PlantTable:
    """The checked, cached and timed tables of `plant` (default: `make_plant(cfg)`)."""
    plant = make_plant(cfg) if plant is None else plant
    check_plant_settings(cfg, plant)
    p = cfg.panel
    return PlantTable(plant, cfg.airfoil.axes, fixed_values(cfg, plant),
                      cache_dir=p.cache_dir if p.use_cache else None)


def check_plant_settings(cfg: schema.Config, plant: Plant) -> None:
    """The config against the plant: axes, bounds, the goal's output and the area cost."""
    from multires_q.plants.base import check_domain, check_plant

    check_plant(plant)
    a, d = cfg.airfoil, cfg.discretization
    if cfg.plant.kind == "function":
        unknown = sorted(set(cfg.plant.fixed) - set(plant.axis_names))
        if unknown:
            raise ConfigError(f"plant.fixed: plant {plant.name!r} has no axes {unknown}; its "
                              f"axes are {list(plant.axis_names)}")
    check_domain(plant, a.axes, a.lower, a.upper, "airfoil")
    missing = [n for n in plant.axis_names if n not in a.axes
               and n not in fixed_values(cfg, plant)]
    if missing:
        raise ConfigError(f"plant {plant.name!r}: axes {missing} are neither in airfoil.axes "
                          f"nor given a value in plant.fixed")
    plant.output_index(cfg.goal.output, "goal.output")
    if d.area_cost == "moment" and "c_m" not in plant.output_names:
        raise ConfigError(f"discretization.area_cost=moment needs a c_m output; plant "
                          f"{plant.name!r} has {list(plant.output_names)}")
    if d.area_cost not in COSTS:  # else an output name of the plant
        plant.output_index(d.area_cost, "discretization.area_cost")


def goal_fn(cfg: schema.Config, table: PlantTable, *, direct: bool = False) -> OutputFn:
    """The goal's output (`goal.output`, c_l by default) as ``points[K, N] -> float64[K]``."""
    return table.output(cfg.goal.output, direct=direct)


def goal_table(cfg: schema.Config, plant: Plant | None = None) -> OutputFn:
    """`goal_fn` of a fresh `plant_table`: what the hierarchy's tables are made of (its
    `.table` is the `PlantTable`: its clock, `plant_points`, the other outputs)."""
    return goal_fn(cfg, plant_table(cfg, plant))


def airfoil_points(table: PlantTable):
    """`table.plant_points` for a NACA plant (state -> (t, m, p, alpha), for drawing the
    section), None for any other plant."""
    return table.plant_points if table.plant.axis_names == naca.AXIS_NAMES else None
