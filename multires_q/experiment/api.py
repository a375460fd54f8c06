"""The method on a researcher's own system: `learn(plant, goal=..., ...)` in one call.

`learn` builds the same typed `Config` the command line composes, checks it the same way, and
runs the same pipeline as `experiments/run.py` (`pipeline.run_experiment`) on the given plant,
in float64 inside a scope (`multires_q.float64`) that leaves the caller's JAX settings as they
were. It returns a `LearnResult`: the levels, the learned Q tables, the composite agent's
Monte Carlo success with the Q* policy's score and the exact bound beside it, whether each
level converged, and the run directory holding summary.json, the checkpoints and (with
``figures=True``) the figures.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from multires_q.core import trust
from multires_q.core.errors import ConfigError
from multires_q.plants.base import Plant, check_domain, check_plant
from multires_q.settings import schema
from multires_q.settings.validation import (
    check_arguments,
    check_state_box,
    setting_types,
    typed_value,
    validate,
)


class LearnResult(NamedTuple):
    """What `learn` found.

    Attributes:
      success: the composite agent's mean Monte Carlo success over seeds (the paper's test).
      optimal_policy_success: the same test of the levels' optimal policies (Q*): where the
        learned success goes with more episodes, a limit of Q-learning, not a bound (the
        agent may score above it); None when `evaluation.ceiling_runs=0` or a level is too
        large for value iteration.
      levels: the hierarchy (`discretization.hierarchy.Level`: states, goal output, goals).
      q_tables: each level's learned Q, float[seeds, S_j, 2N].
      summary: summary.json as a dict (per-seed rates, intervals, state counts, timings).
      run_dir: the run's directory (summary.json, checkpoints, tables, figures).
      max_success: the most any policy can score under the test, exactly
        (`learning.bounds.max_success`): an upper bound on `success`; None when skipped.
      converged: per level, whether its final success is within `reporting.convergence`'s
        margin of its Q* score (True/False; None: no verdict); summary['convergence'] has
        the numbers. An unconverged level also logs one warning naming the setting to raise.
      optimum: summary['optimum'] with `evaluation.optimum` (the agent's end points against
        the goal set's minimum), else None.
    """

    success: float
    optimal_policy_success: float | None
    levels: list
    q_tables: list
    summary: dict
    run_dir: Path
    max_success: float | None = None
    converged: tuple[bool | None, ...] = ()
    optimum: dict | None = None

    @property
    def ceiling(self) -> float | None:
        """Deprecated name of `optimal_policy_success` (Q*'s score, not an upper bound:
        that is `max_success`)."""
        import warnings

        warnings.warn("LearnResult.ceiling is the Q* policy's score, not an upper bound; use "
                      "optimal_policy_success (or max_success for the bound)",
                      DeprecationWarning, stacklevel=2)
        return self.optimal_policy_success


def _setting(overrides: Mapping[str, Any], cfg: schema.Config) -> schema.Config:
    """`cfg` with dotted overrides (``{"agent.gamma": 0.99}``) set; unknown keys and values of
    the wrong type name themselves."""
    for key, value in overrides.items():
        *parents, leaf = key.split(".")
        node = cfg
        for part in parents:
            if not dataclasses.is_dataclass(node) or not hasattr(node, part):
                raise ConfigError(f"learn: unknown setting {key!r}")
            node = getattr(node, part)
        if not dataclasses.is_dataclass(node) or leaf not in {f.name for f in
                                                              dataclasses.fields(node)}:
            raise ConfigError(f"learn: unknown setting {key!r}")
        setattr(node, leaf, typed_value(key, value, setting_types(type(node))[leaf]))
    return cfg


def make_config(plant: Plant, *, goal: float, band: float | None = None,
                bands: Sequence[float] | None = None, output: str | None = None,
                axes: Sequence[str] | None = None, lower: Sequence[float] | None = None,
                upper: Sequence[float] | None = None, h: float | Sequence[float] | None = None,
                g_f: float = 0.2, M: int = 3, seeds: int | Sequence[int] = 5,
                fixed: Mapping[str, float] | None = None, area_cost: str | None = None,
                area_cap: int | None = None, figures: bool = False, progress: bool = False,
                overrides: Mapping[str, Any] | None = None) -> schema.Config:
    """The `Config` that `learn` runs (see `learn` for the arguments), validated."""
    arguments = dict(locals())
    from multires_q.plants import naca

    if not isinstance(plant, Plant):
        raise ConfigError(f"learn: plant must be a multires_q Plant (see multires_q.plants), got "
                          f"{type(plant).__name__}; wrap a function in FunctionPlant(fn, axes, "
                          f"outputs)")
    check_plant(plant)
    del arguments["plant"]
    check_arguments("learn", make_config, arguments)  # every type, before any value
    if (band is None) == (bands is None):
        raise ConfigError("learn: give the goal band as band= (the first level's; each finer "
                          "level's is g_f times smaller) or bands= (one per level), not both")
    axes = list(plant.axis_names if axes is None else axes)
    decl = {a.name: a for a in plant.axes}
    unknown = [a for a in axes if a not in decl]
    if unknown:
        raise ConfigError(f"learn: axes {unknown} are not axes of plant {plant.name!r} "
                          f"({list(decl)})")
    if not axes or len(set(axes)) != len(axes):
        raise ConfigError(f"learn: axes must name at least one axis of plant {plant.name!r} "
                          f"{list(decl)}, each once, got {axes}")
    lower = [decl[a].lower for a in axes] if lower is None else [float(v) for v in lower]
    upper = [decl[a].upper for a in axes] if upper is None else [float(v) for v in upper]
    if h is None:  # ten intervals per axis
        h = [(hi - lo) / 10 for lo, hi in zip(lower, upper, strict=False)]
    h = [float(h)] * len(axes) if np.ndim(h) == 0 else [float(v) for v in h]
    try:  # by learn's own names (the config's are airfoil.lower/upper, discretization.h)
        check_state_box(axes, lower, upper, h, box="", spacing="h")
        check_domain(plant, axes, lower, upper, "")
    except ConfigError as err:
        raise ConfigError(f"learn: {err}") from None
    if isinstance(seeds, int | np.integer):
        first, count = 0, int(seeds)
    else:
        seeds = [int(s) for s in seeds]
        if not seeds or seeds != list(range(seeds[0], seeds[0] + len(seeds))):
            raise ConfigError(f"learn: seeds must be a count or consecutive integers, got {seeds}")
        first, count = seeds[0], len(seeds)
    cfg = schema.Config()
    cfg.name = f"learn-{plant.name}"
    cfg.airfoil.axes, cfg.airfoil.lower, cfg.airfoil.upper = axes, lower, upper
    is_naca = plant.axis_names == naca.AXIS_NAMES
    if type(plant).__module__ in ("multires_q.plants.panel", "multires_q.plants.neuralfoil"):
        cfg.plant.kind = plant.name  # a built-in airfoil plant
    else:
        cfg.plant.kind = "function"
        # The object itself is run; its identity keeps resumes and fingerprints honest.
        cfg.plant.target = f"<object {plant.name}: {plant.identity()}>"
        cfg.plant.outputs = list(plant.output_names)
    for name, value in dict(fixed or {}).items():
        if is_naca and name in naca.AXIS_NAMES:
            setattr(cfg.airfoil, name, float(value))
        elif name in decl:
            cfg.plant.fixed[name] = float(value)
        else:
            raise ConfigError(f"learn: fixed={{{name!r}: ...}} is not an axis of plant "
                              f"{plant.name!r} ({list(decl)})")
        if not decl[name].lower <= value <= decl[name].upper:
            raise ConfigError(f"learn: fixed={{{name!r}: {value}}} is outside the bounds plant "
                              f"{plant.name!r} declares, [{decl[name].lower:g}, "
                              f"{decl[name].upper:g}]")
    missing = [n for n in decl if n not in axes and n not in cfg.plant.fixed]
    if not is_naca and missing:
        raise ConfigError(f"learn: plant {plant.name!r}: axes {missing} are neither state axes "
                          f"(axes=) nor given a value (fixed=)")
    cfg.goal.value = float(goal)
    cfg.goal.output = output if output is not None else plant.output_names[0]
    if band is not None:
        cfg.goal.band = float(band)
    else:
        cfg.discretization.bands = [float(b) for b in bands]
    d = cfg.discretization
    d.h, d.g_f, d.M = h, float(g_f), int(M)
    if area_cost is not None:
        d.area_cost = area_cost
    d.area_cap = area_cap
    cfg.seed, cfg.num_seeds = first, count
    cfg.figures, cfg.progress = bool(figures), bool(progress)
    cfg.operational.enabled = False
    cfg.baseline.enabled = False
    home = trust.user_cache_dir()  # a library call's caches: per user, not per working folder
    cfg.panel.cache_dir, cfg.compile_cache_dir = str(home / "panel"), str(home / "jax")
    _setting(dict(overrides or {}), cfg)
    validate(cfg)
    return cfg


def learn(plant: Plant, *, goal: float, band: float | None = None,
          bands: Sequence[float] | None = None, output: str | None = None,
          axes: Sequence[str] | None = None, lower: Sequence[float] | None = None,
          upper: Sequence[float] | None = None, h: float | Sequence[float] | None = None,
          g_f: float = 0.2, M: int = 3, seeds: int | Sequence[int] = 5,
          fixed: Mapping[str, float] | None = None, area_cost: str | None = None,
          area_cap: int | None = None, figures: bool = False, progress: bool = False,
          run_dir: str | Path | None = None, **overrides: Any) -> LearnResult:
    """Learn to drive `plant`'s `output` to `goal` on progressively finer grids (the paper).

    Args:
      plant: a `multires_q.plants.base.Plant` (`PanelPlant`, `NeuralFoilPlant`,
        `FunctionPlant(fn, axes, outputs)` or your own subclass).
      goal: the target value of `output` (Eq. 13's g); output: default the plant's first.
      band: delta^1, the first level's +-band (delta^j = band g_f^(j-1)); or bands: one per
        level.
      axes, lower, upper: the state (default: every plant axis over its declared bounds);
        fixed: values of the plant axes not in the state.
      h: the coarsest spacing (scalar or per axis; default a tenth of each axis); g_f, M: the
        refinement factor and the number of levels (Table I).
      seeds: a count (seeds 0..n-1) or consecutive integers, learned in parallel (vmapped).
      area_cost, area_cap: rank the pseudo-goals by a cost (a plant output such as ``"c_d"``,
        or constant, moment, shape_distance) and cap each refined level's states: each finer
        level then sits where the goal set is cheapest (a capped run rewards reaching a goal:
        `env.goal_reward` defaults to 1 under a cap, `settings.adapter.goal_reward`).
      figures: also draw the run's figures into run_dir.
      progress: the command line's progress bars on stderr (each level's episodes, the
        ceiling; a `PanelPlant(progress=True)` adds its long tables'). The log lines (tables,
        levels, the result) go to the ``multires_q`` logger, shown once logging is configured
        (``logging.basicConfig(level=logging.INFO)``).
      run_dir: where summary.json, checkpoints and figures go (default: a new directory
        ``multires_q-learn-*`` in the system's temporary folder, Python's tempfile.gettempdir(),
        kept after a success); a rerun in the same directory resumes from its checkpoints. A call
        that fails before it has written a result removes the directory it made.
      **overrides: any other setting by its dotted name, e.g. ``**{"agent.gamma": 0.99}``.

    Caches, per user (`core.trust.user_cache_dir`: ``$MULTIRES_Q_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/multires_q``, else ``~/.cache/multires_q``), never the working folder:
    plant tables in its ``panel/`` (`panel.cache_dir`; ``**{"panel.use_cache": False}`` turns
    it off; a `FunctionPlant` is cached only under an ``identity=``), and compiled programs in
    its ``jax/`` (`compile_cache_dir`; None turns it off), switched on for this call only
    (`xla.compile_cache.scope`), so a second process skips most compile time.

    Every argument and setting is checked before any table is computed; a value of the wrong
    type or a bad value raises `ConfigError` naming the setting, the value and what it needs.
    """
    arguments = dict(locals())
    from multires_q.core.precision import float64
    from multires_q.experiment import pipeline
    from multires_q.xla import compile_cache

    check_arguments("learn", learn, {k: v for k, v in arguments.items()
                                     if k not in ("plant", "overrides")})
    cfg = make_config(plant, goal=goal, band=band, bands=bands, output=output, axes=axes,
                      lower=lower, upper=upper, h=h, g_f=g_f, M=M, seeds=seeds, fixed=fixed,
                      area_cost=area_cost, area_cap=area_cap, figures=figures,
                      progress=progress, overrides=overrides)
    made = run_dir is None or not Path(run_dir).exists()
    run_dir = Path(tempfile.mkdtemp(prefix="multires_q-learn-") if run_dir is None
                   else run_dir)
    try:
        with float64(), compile_cache.scope(cfg.compile_cache_dir):
            doc, levels, q_tables = pipeline.run(cfg, run_dir, plant)
    except BaseException:
        if made:
            _remove_if_empty(run_dir)
        raise
    optimal = ((doc.get("optimal_policy") or {}).get("composite") or {}).get("mean")
    bound = (doc.get("max_success") or {}).get("composite")
    verdicts = doc.get("convergence") or {"levels": []}
    return LearnResult(float(doc["composite_success"]["mean"]),
                       None if optimal is None else float(optimal), levels, q_tables, doc,
                       run_dir, None if bound is None else float(bound),
                       tuple(v["converged"] for v in verdicts["levels"]), doc.get("optimum"))


def _remove_if_empty(run_dir: Path) -> None:
    """Remove `run_dir` if it holds no file (its empty folders go with it): nothing is lost."""
    tree = list(os.walk(run_dir, topdown=False))  # the deepest folders first
    if any(files for _, _, files in tree):
        return
    for folder, _, _ in tree:
        with contextlib.suppress(OSError):  # a file written meanwhile: that folder stays
            os.rmdir(folder)
