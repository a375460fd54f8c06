"""Eager validation of the typed config: the checks a user sees, before any work.

`from_dictconfig` converts the composed DictConfig once into `schema.Config` and validates it.
`validate(cfg)` checks everything that needs no grid or plant table; each message names the
setting and the value. The library layers keep only type and shape guards, and a check that
both need is defined once, in the library, and called here with the config's setting name.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.util
import itertools
import math
import os
import reprlib
import types
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from omegaconf import OmegaConf

from multires_q.aero.airfoil import validate_naca4
from multires_q.aero.fit import validate_fit
from multires_q.core.errors import ConfigError
from multires_q.discretization.area import COSTS, check_cap
from multires_q.discretization.hierarchy import check_g_f, check_M
from multires_q.discretization.refine import RULES
from multires_q.learning.learner import check_chunking
from multires_q.learning.td import check_algorithm
from multires_q.operational.flight import check_flight
from multires_q.plants.naca import AXIS_NAMES
from multires_q.plants.panel import panel_counts
from multires_q.settings.plant_table import KINDS, plant_outputs
from multires_q.settings.schema import (
    AgentConfig,
    AirfoilConfig,
    Config,
    ContinuousTaskConfig,
    DiscretizationConfig,
    DQNConfig,
    LimitsConfig,
    OperationalConfig,
    PlantConfig,
    PPOConfig,
    TrackerConfig,
)

if TYPE_CHECKING:
    from collections.abc import Callable

    from omegaconf import DictConfig

TRACKER_PACKAGES = {"none": None, "mlflow": "mlflow", "tensorboard": "tensorboard"}


def from_dictconfig(cfg: DictConfig) -> Config:
    """Convert a composed DictConfig into typed `Config` objects and validate them."""
    obj = OmegaConf.to_object(cfg)
    if not isinstance(obj, Config):  # composed without the schema (e.g. a bare yaml)
        obj = Config(**{k: v for k, v in obj.items()})
    validate(obj)
    return obj


def _positive_int(name: str, value) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
        raise ConfigError(f"{name} must be a positive integer, got {value!r}")


def _in_range(name: str, value, lo, hi, *, lo_open=False, hi_open=False) -> None:
    """lo <= value <= hi (or < at an open end), finite; the message names the setting."""
    ok = math.isfinite(value) and (lo < value if lo_open else lo <= value) and (
        value < hi if hi_open else value <= hi)
    if not ok:
        left, right = "(" if lo_open else "[", ")" if hi_open else "]"
        raise ConfigError(f"{name} must lie in {left}{lo}, {hi}{right}, got {value}")


def validate(cfg: Config) -> None:
    """Eager checks of everything that does not need a grid or a panel table.

    These are the checks a user sees (each message names the setting and the value); the
    library layers keep only type and shape guards, and a check that both need is defined
    once, in the library, and called here with the config's setting name.
    """
    check_types(cfg)
    _validate_plant(cfg.plant)
    _validate_state(cfg.airfoil, cfg.discretization, naca=cfg.plant.kind != "function")
    _validate_discretization(cfg)
    _validate_agent(cfg.agent)
    _validate_run(cfg)
    if cfg.plant.kind != "function":
        _validate_airfoil_box(cfg.airfoil)
    _validate_limits(cfg.limits)
    _validate_dqn(cfg.dqn)
    _validate_ppo(cfg.ppo)
    _validate_operational(cfg.operational, len(cfg.airfoil.axes))
    if cfg.operational.goals is not None and cfg.learner != "hierarchy":
        # The sequence is flown by the hierarchy's composite agents, one hierarchy per goal.
        raise ConfigError(f"operational.goals (a goal sequence) needs learner=hierarchy, got "
                          f"learner={cfg.learner!r}")
    _validate_tracker(cfg.tracker)


@functools.cache
def setting_types(cls: type) -> dict[str, Any]:
    """{setting: its declared type} of a config dataclass (`schema.AgentConfig`, ...)."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def check_types(node: Any, prefix: str = "") -> None:
    """Every setting of the config tree `node` holds a value of its declared type."""
    for name, kind in setting_types(type(node)).items():
        value = getattr(node, name)
        typed_value(f"{prefix}{name}", value, kind)
        if dataclasses.is_dataclass(value):
            check_types(value, f"{prefix}{name}.")


def check_arguments(where: str, fn: Callable, arguments: Mapping[str, Any]) -> None:
    """`arguments` of `fn` against its annotations: a ConfigError naming the first that fails."""
    hints = typing.get_type_hints(fn)
    for name, value in arguments.items():
        typed_value(f"{where}: {name}", value, hints[name])


def typed_value(name: str, value: Any, kind: Any) -> Any:
    """`value` as the setting `name` of type `kind` holds it, or a ConfigError naming the
    setting, the value and the type expected.

    Integers (NumPy's too) pass where a number is expected and become floats; a float is never
    an integer (2.5 is not truncated) and a bool is neither; tuples and arrays pass as lists,
    paths as strings.
    """
    if not _conforms(value, kind):
        hint = ""
        if dataclasses.is_dataclass(kind):  # a whole group, most likely meant as one setting
            hint = (f"; set its settings by their dotted names, such as "
                    f"{name}.{dataclasses.fields(kind)[0].name}")
        raise ConfigError(f"{name} must be {_describe(kind)}, got {reprlib.repr(value)} "
                          f"({type(value).__name__}){hint}")
    return _normalized(value, kind)


_SCALARS = {  # type: (a value of it, values of it)
    bool: ("true or false", "true/false values"), int: ("an integer", "integers"),
    float: ("a number", "numbers"), str: ("a string", "strings"), Path: ("a path", "paths"),
    Any: ("anything", "anything")}


def _members(kind: Any) -> tuple | None:
    """The alternatives of a union type (``int | None``), None for any other type."""
    is_union = isinstance(kind, types.UnionType) or typing.get_origin(kind) is typing.Union
    return typing.get_args(kind) if is_union else None


def _conforms(value: Any, kind: Any) -> bool:
    """True if `value` is a `kind` (the config's types: scalars, lists, dicts, groups, unions)."""
    members, origin, args = _members(kind), typing.get_origin(kind), typing.get_args(kind)
    is_bool = isinstance(value, bool | np.bool_)
    if kind is Any:
        return True
    if members is not None:
        return any(_conforms(value, m) for m in members)
    if kind is type(None):
        return value is None
    if kind is str:  # a folder's setting may be a pathlib.Path
        return isinstance(value, str | os.PathLike)
    if kind is bool:
        return is_bool
    if kind is int:
        return isinstance(value, int | np.integer) and not is_bool
    if kind is float:
        return isinstance(value, int | float | np.integer | np.floating) and not is_bool
    if origin in (list, Sequence):
        sequence = isinstance(value, list | tuple) or (isinstance(value, np.ndarray)
                                                        and value.ndim > 0)
        return sequence and all(_conforms(v, args[0]) for v in value)
    if origin in (dict, Mapping):
        return isinstance(value, Mapping) and all(
            _conforms(k, args[0]) and _conforms(v, args[1]) for k, v in value.items())
    return isinstance(value, typing.get_origin(kind) or kind)


def _normalized(value: Any, kind: Any) -> Any:
    """A conforming `value` as plain Python: int, float, list, dict (the group itself)."""
    members, origin, args = _members(kind), typing.get_origin(kind), typing.get_args(kind)
    if members is not None:
        return _normalized(value, next(m for m in members if _conforms(value, m)))
    if kind in (bool, int, float, str):
        return kind(value)
    if origin in (list, Sequence):
        return [_normalized(v, args[0]) for v in value]
    if origin in (dict, Mapping):
        return {_normalized(k, args[0]): _normalized(v, args[1]) for k, v in value.items()}
    return value


def _describe(kind: Any, plural: bool = False) -> str:
    """`kind` in words: ``list[float] | None`` -> "a list of numbers or null"."""
    members, origin, args = _members(kind), typing.get_origin(kind), typing.get_args(kind)
    if members is not None:
        words = [_describe(m, plural) for m in members if m is not type(None)]
        return " or ".join(words + (["null"] if type(None) in members else []))
    if origin in (list, Sequence):
        return f"{'lists' if plural else 'a list'} of {_describe(args[0], True)}"
    if origin in (dict, Mapping):
        return (f"{'mappings' if plural else 'a mapping'} of {_describe(args[0], True)} to "
                f"{_describe(args[1], True)}")
    if kind in _SCALARS:
        return _SCALARS[kind][plural]
    name = getattr(kind, "__name__", str(kind))
    if dataclasses.is_dataclass(kind):
        name = f"group of settings ({name})"
    return f"{name}s" if plural else f"a {name}"


def _validate_limits(lim: LimitsConfig) -> None:
    """Positive limits; the memory fraction in (0, 1]."""
    _positive_int("limits.max_states_per_level", lim.max_states_per_level)
    if lim.max_memory_gib is not None and not (math.isfinite(lim.max_memory_gib)
                                               and lim.max_memory_gib > 0):
        raise ConfigError(f"limits.max_memory_gib must be > 0 (or null), got "
                          f"{lim.max_memory_gib}")
    _in_range("limits.memory_fraction", lim.memory_fraction, 0, 1, lo_open=True)


def _validate_plant(p: PlantConfig) -> None:
    """A known plant kind; the settings a plant needs that no plant object is needed to check."""
    if p.kind not in KINDS:
        raise ConfigError(f"plant.kind must be one of {KINDS}, got {p.kind!r}")
    if p.kind == "function" and not p.target:
        raise ConfigError("plant.kind=function needs plant.target='package.module.name' (a "
                          "function of points[K, N], or a multires_q Plant)")
    if p.kind == "function" and not p.outputs:
        raise ConfigError("plant.outputs must name at least one output, got []")


def _validate_state(a: AirfoilConfig, d: DiscretizationConfig, naca: bool = True) -> None:
    """The state variables, their box and their coarsest spacing (NACA axes for an airfoil)."""
    n = len(a.axes)
    if n == 0:
        raise ConfigError("airfoil.axes must name at least one state variable, got []")
    for axis in a.axes:
        if naca and axis not in AXIS_NAMES:
            raise ConfigError(f"airfoil.axes: unknown axis {axis!r}; choose from {AXIS_NAMES}")
    if len(set(a.axes)) != n:
        raise ConfigError(f"airfoil.axes must not repeat an axis, got {a.axes}")
    check_state_box(a.axes, a.lower, a.upper, d.h)


def check_state_box(axes: Sequence[str], lower: Sequence[float], upper: Sequence[float],
                    h: Sequence[float], box: str = "airfoil.",
                    spacing: str = "discretization.h") -> None:
    """One finite lower < upper and one spacing h > 0 per state axis; the messages name the
    settings `box` + lower/upper and `spacing` (`learn`'s arguments: "" and "h")."""
    for key, seq in ((f"{box}lower", lower), (f"{box}upper", upper), (spacing, h)):
        if len(seq) != len(axes):
            raise ConfigError(f"{key} needs one value per axis {list(axes)}, got {list(seq)}")
    for axis, lo, hi in zip(axes, lower, upper, strict=True):
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo >= hi:
            raise ConfigError(f"{box}lower/upper for {axis}: need lower < upper, got [{lo}, {hi}]")
    for axis, step in zip(axes, h, strict=True):
        if not (step > 0 and math.isfinite(step)):
            raise ConfigError(f"{spacing} for {axis} must be > 0, got {step}")


def _validate_discretization(cfg: Config) -> None:
    """g_f, M, the region rule, the goal and its bands."""
    d = cfg.discretization
    check_g_f(d.g_f, name="discretization.g_f")
    check_M(d.M, name="discretization.M")
    if d.rule not in RULES:
        raise ConfigError(f"discretization.rule must be one of {RULES}, got {d.rule!r}")
    _validate_area(cfg)
    if d.bands is not None:
        if len(d.bands) != d.M:
            raise ConfigError(
                f"discretization.bands needs M = {d.M} values, got {len(d.bands)}: {list(d.bands)}"
            )
        for j, b in enumerate(d.bands, start=1):
            if not b > 0:
                raise ConfigError(f"discretization.bands[{j}] must be > 0, got {b}")
    if not (cfg.goal.band > 0 and math.isfinite(cfg.goal.band)):
        raise ConfigError(f"goal.band must be > 0, got {cfg.goal.band}")
    if not math.isfinite(cfg.goal.value):
        raise ConfigError(f"goal.value must be finite, got {cfg.goal.value}")


def _validate_area(cfg: Config) -> None:
    """The cost-chosen area of interest: a known cost, its reference, a cap >= one patch."""
    d = cfg.discretization
    outputs = plant_outputs(cfg.plant.kind)  # None: a function plant, checked once it is made
    if not (isinstance(d.area_cost, str) and d.area_cost) or (
            outputs is not None and d.area_cost not in COSTS + outputs):
        raise ConfigError(f"discretization.area_cost must be one of {COSTS} or an output of "
                          f"plant={cfg.plant.kind} {list(outputs or ())}, got {d.area_cost!r}")
    if outputs is not None and cfg.goal.output not in outputs:
        raise ConfigError(f"goal.output must be an output of plant={cfg.plant.kind} "
                          f"{list(outputs)}, got {cfg.goal.output!r}")
    n = len(cfg.airfoil.axes)
    if d.area_cost == "shape_distance" and (d.area_reference is None
                                            or len(d.area_reference) != n):
        raise ConfigError(
            f"discretization.area_cost=shape_distance needs discretization.area_reference with "
            f"one value per state axis ({n}), got {d.area_reference}"
        )
    h = [float(x) for x in d.h]
    if not isinstance(d.area_final, bool):
        raise ConfigError(f"discretization.area_final must be true or false, got "
                          f"{d.area_final!r}")
    for _ in range(d.M - (0 if d.area_final else 1)):  # each refinement's cap against one
        # patch (h^j -> h^(j+1)); area_final: the finest level's goals too
        h_next = [x * d.g_f for x in h]
        check_cap(d.area_cap, h, h_next, name="discretization.area_cap")
        h = h_next


def _validate_agent(ag: AgentConfig) -> None:
    """Eq. 1's parameters, the epsilon schedule, the fresh table and the episode budget."""
    _positive_int("agent.episodes_per_level", ag.episodes_per_level)
    _positive_int("agent.record_every", ag.record_every)
    check_chunking(ag.episodes_per_level, ag.record_every,
                   names=("agent.episodes_per_level", "agent.record_every"))
    _in_range("agent.learning_rate", ag.learning_rate, 0, 1, lo_open=True)
    _in_range("agent.gamma", ag.gamma, 0, 1, hi_open=True)
    _in_range("agent.eps_start", ag.eps_start, 0, 1)
    _in_range("agent.eps_end", ag.eps_end, 0, 1)
    if not (math.isfinite(ag.q_init) and ag.q_init >= 0):
        # Negative would rank an untried action below a learned exit (Q = 0 with the default
        # boundary penalty): the opposite of what q_init is for (README, "Initial Q").
        raise ConfigError(f"agent.q_init must be a finite number >= 0, got {ag.q_init}")
    if ag.q_dtype not in ("float32", "float64"):
        raise ConfigError(f"agent.q_dtype must be 'float32' or 'float64', got {ag.q_dtype!r}")
    _positive_int("agent.snapshot_max_states", ag.snapshot_max_states)
    check_algorithm(ag.algorithm, name="agent.algorithm")
    hold = ag.eps_hold_episodes
    if not isinstance(hold, int) or isinstance(hold, bool) or not 0 <= hold < ag.episodes_per_level:
        raise ConfigError(f"agent.eps_hold_episodes must be an integer in [0, "
                          f"agent.episodes_per_level = {ag.episodes_per_level}), got {hold!r}")


def _validate_run(cfg: Config) -> None:
    """Seeds, parallel episodes, evaluation, episode rules, baseline, panel counts."""
    if not isinstance(cfg.seed, int) or cfg.seed < 0:
        raise ConfigError(f"seed must be an integer >= 0, got {cfg.seed!r}")
    _positive_int("num_seeds", cfg.num_seeds)
    _positive_int("num_envs", cfg.num_envs)
    ev, b = cfg.evaluation, cfg.baseline
    _positive_int("evaluation.runs", ev.runs)
    if not isinstance(ev.ceiling_runs, int) or ev.ceiling_runs < 0:
        raise ConfigError(f"evaluation.ceiling_runs must be an integer >= 0, got "
                          f"{ev.ceiling_runs!r}")
    _in_range("evaluation.random_action_prob", ev.random_action_prob, 0, 1)
    if ev.optimum_h is not None:
        if len(ev.optimum_h) != len(cfg.airfoil.axes) or not all(
                math.isfinite(h) and h > 0 for h in ev.optimum_h):
            raise ConfigError(f"evaluation.optimum_h needs one spacing > 0 per axis "
                              f"{cfg.airfoil.axes}, got {list(ev.optimum_h)}")
    if not cfg.env.step_cap_factor > 0:
        raise ConfigError(f"env.step_cap_factor must be > 0, got {cfg.env.step_cap_factor}")
    r = cfg.env.goal_reward
    if r is not None and not (math.isfinite(r) and r >= 0):
        raise ConfigError(f"env.goal_reward must be a finite number >= 0 (or null), got {r}")
    if not math.isfinite(cfg.env.boundary_penalty):
        raise ConfigError(f"env.boundary_penalty must be finite, got {cfg.env.boundary_penalty}")
    if b.episodes is not None:
        _positive_int("baseline.episodes", b.episodes)
        check_chunking(b.episodes, cfg.agent.record_every,
                       names=("baseline.episodes", "agent.record_every"))
    if b.num_envs is not None:
        _positive_int("baseline.num_envs", b.num_envs)
    if b.eps_decay_episodes is not None:
        _positive_int("baseline.eps_decay_episodes", b.eps_decay_episodes)
    _positive_int("baseline.max_states", b.max_states)
    if cfg.panel.n_panels is not None:
        panel_counts(cfg.panel.n_panels, name="panel.n_panels")
    if not isinstance(cfg.panel.fit, bool):
        raise ConfigError(f"panel.fit must be true or false, got {cfg.panel.fit!r}")
    validate_fit(cfg.panel.fit_tol)
    if cfg.learner == "single_resolution" and not b.enabled:
        raise ConfigError("learner=single_resolution needs baseline.enabled=true: nothing to "
                          "train")


def _validate_tracker(t: TrackerConfig) -> None:
    """A known tracker kind whose package is installed: found now, not after the run."""
    if t.kind not in TRACKER_PACKAGES:
        raise ConfigError(f"tracker.kind must be one of {sorted(TRACKER_PACKAGES)}, got "
                          f"{t.kind!r}")
    package = TRACKER_PACKAGES[t.kind]
    if package and importlib.util.find_spec(package) is None:
        raise ConfigError(f"tracker={t.kind} needs the {package} package: "
                          f"pip install -e '.[track]'")


def _validate_airfoil_box(a: AirfoilConfig) -> None:
    """Every corner of the state box (and the fixed parameters) is a valid NACA 4-digit section."""
    fixed = a.fixed_values()
    ranges = {name: ((a.lower[a.axes.index(name)], a.upper[a.axes.index(name)])
                     if name in a.axes else (fixed[name],)) for name in AXIS_NAMES}
    corners = np.array(list(itertools.product(*ranges.values())), dtype=np.float64)
    where = "airfoil.lower/upper" if a.axes else "airfoil"
    try:
        validate_naca4(corners[:, 0], corners[:, 1], corners[:, 2])
    except ConfigError as err:
        raise ConfigError(f"{where} (axes {a.axes}): {err}") from None
    alpha = corners[:, 3]
    if np.any(np.abs(alpha) > 30.0) or not np.all(np.isfinite(alpha)):
        raise ConfigError(f"{where}: alpha_deg must lie in [-30, 30], got range "
                          f"[{alpha.min()}, {alpha.max()}]")


def _validate_dqn(q: DQNConfig) -> None:
    """The DQN's settings that need no environment (the rest: `multires_q.agents.dqn`)."""
    _in_range("dqn.learning_rate", q.learning_rate, 0, 1, lo_open=True)
    _in_range("dqn.gamma", q.gamma, 0, 1, hi_open=True)
    _in_range("dqn.eps_start", q.eps_start, 0, 1)
    _in_range("dqn.eps_end", q.eps_end, 0, 1)
    _in_range("dqn.eps_decay_fraction", q.eps_decay_fraction, 0, 1)
    _in_range("dqn.tau", q.tau, 0, 1, lo_open=True)
    if not (math.isfinite(q.reward_scale) and q.reward_scale > 0):
        raise ConfigError(f"dqn.reward_scale must be > 0, got {q.reward_scale}")
    _validate_task("dqn", q)


def _validate_task(group: str, q: ContinuousTaskConfig) -> None:
    """The continuous task's settings and the tuning sweep's seeds and runs of `group`."""
    if q.cl_source not in ("table", "solver"):
        raise ConfigError(f"{group}.cl_source must be 'table' or 'solver', got {q.cl_source!r}")
    if q.start not in ("lattice", "uniform"):
        raise ConfigError(f"{group}.start must be 'lattice' or 'uniform', got {q.start!r}")
    if q.cl_interpolation not in ("linear", "cubic"):
        raise ConfigError(f"{group}.cl_interpolation must be 'linear' or 'cubic', got "
                          f"{q.cl_interpolation!r}")
    for name in ("spacing", "table_spacing"):
        v = getattr(q, name)
        if v is not None and not all(isinstance(h, int | float) and not isinstance(h, bool)
                                     and math.isfinite(h) and h > 0 for h in v):
            raise ConfigError(f"{group}.{name} must be null or positive numbers, got {v!r}")
    _positive_int(f"{group}.tuning.runs", q.tuning.runs)
    if not q.tuning.seeds:
        raise ConfigError(f"{group}.tuning.seeds must list at least one seed, got []")


def _validate_ppo(q: PPOConfig) -> None:
    """PPO's settings that need no environment (the rest: `multires_q.agents.ppo`)."""
    _in_range("ppo.learning_rate", q.learning_rate, 0, 1, lo_open=True)
    _in_range("ppo.gamma", q.gamma, 0, 1, hi_open=True)
    _in_range("ppo.gae_lambda", q.gae_lambda, 0, 1)
    _in_range("ppo.clip_eps", q.clip_eps, 0, 10, lo_open=True)
    _in_range("ppo.ent_coef", q.ent_coef, 0, 10)
    _in_range("ppo.vf_coef", q.vf_coef, 0, 100, lo_open=True)
    _in_range("ppo.max_grad_norm", q.max_grad_norm, 0, 1e6, lo_open=True)
    if not (math.isfinite(q.reward_scale) and q.reward_scale > 0):
        raise ConfigError(f"ppo.reward_scale must be > 0, got {q.reward_scale}")
    _validate_task("ppo", q)


def _validate_operational(op: OperationalConfig, n_axes: int) -> None:
    """The dynamics, the decision rule, the horizon and the goal sequence."""
    # The flight's static settings, checked where the flights are (n_records: from horizon_s).
    check_flight(op.decision, op.actuator, None, op.record_every, op.cl_interpolation,
                 prefix="operational.")
    for name in ("tau_s", "rate_max", "omega", "zeta"):
        values = list(getattr(op, name))
        if len(values) not in (1, n_axes):
            raise ConfigError(f"operational.{name} needs 1 or {n_axes} values (one per axis), "
                              f"got {values}")
        for v in values:
            _in_range(f"operational.{name}", v, 0, math.inf, lo_open=True, hi_open=True)
    _positive_int("operational.starts", op.starts)
    _positive_int("operational.plot_runs", op.plot_runs)
    if not isinstance(op.tabu, int) or op.tabu < 0:
        raise ConfigError(f"operational.tabu must be an integer >= 0, got {op.tabu!r}")
    if not isinstance(op.cl_check_points, int) or op.cl_check_points < 0:
        raise ConfigError(f"operational.cl_check_points must be an integer >= 0, got "
                          f"{op.cl_check_points!r}")
    for name in ("dt_s", "horizon_s", "arrival_tol", "decision_interval_s", "cl_tolerance"):
        _in_range(f"operational.{name}", getattr(op, name), 0, math.inf, lo_open=True,
                  hi_open=True)
    if op.arrival_tol >= 0.5:  # within tolerance must mean "nearest to the commanded vertex"
        raise ConfigError(f"operational.arrival_tol must be < 0.5 spacings, got {op.arrival_tol}")
    if op.horizon_s < op.dt_s * op.record_every:
        raise ConfigError(f"operational.horizon_s={op.horizon_s} is shorter than one sample "
                          f"(dt_s x record_every = {op.dt_s * op.record_every})")
    if op.goals is not None:
        if len(op.goals) == 0:
            raise ConfigError("operational.goals must list at least one goal, got []")
        for k, g in enumerate(op.goals):
            if not math.isfinite(g):
                raise ConfigError(f"operational.goals[{k}] must be finite, got {g}")
        if op.dwell_s is not None:
            if len(op.dwell_s) != len(op.goals):
                raise ConfigError(f"operational.dwell_s needs one value per goal "
                                  f"({len(op.goals)}), got {list(op.dwell_s)}")
            for k, d in enumerate(op.dwell_s):
                if not (math.isfinite(d) and d >= op.dt_s * op.record_every):
                    raise ConfigError(f"operational.dwell_s[{k}] must be at least one sample "
                                      f"({op.dt_s * op.record_every} s), got {d}")
