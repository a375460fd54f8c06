"""The plant interface: what the hierarchy learns to morph, as a table over state points.

A plant declares its state axes (name, declared bounds, unit) and its outputs (name, unit) and
evaluates points ``float64[K, N] -> float64[K, n_outputs]`` in batches. Everything above it (the
hierarchy's tables, the goal and the area-of-interest cost, the operational stage, the
gymnax/Gymnasium environments) reads only this interface, through `PlantTable`, which adds the
checks (shape, finite values, points inside the declared bounds, a failing plant named with its
point), the on-disk cache keyed by the plant's `identity`, a clock, and one log line per table.

Subclass `Plant` (set `name`, `axes`, `outputs`, implement `evaluate`) or wrap a function with
`plants.function.FunctionPlant`. `identity` must change whenever the numbers would: return None
to never cache.
"""

from __future__ import annotations

import hashlib
import logging
import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from multires_q.core.errors import ConfigError

if TYPE_CHECKING:
    import numpy.typing as npt

log = logging.getLogger("multires_q")


class PlantError(ConfigError):
    """A plant failed or returned bad values; the message names the plant, point and output."""


@dataclass(frozen=True)
class Axis:
    """One state variable of a plant: its name, the bounds it is defined on, and its unit."""

    name: str
    lower: float
    upper: float
    unit: str = ""

    def __post_init__(self):
        if not (isinstance(self.name, str) and self.name):
            raise ConfigError(f"a plant axis needs a non-empty name, got {self.name!r}")
        lo, hi = float(self.lower), float(self.upper)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ConfigError(f"plant axis {self.name!r}: bounds must be finite with lower < "
                              f"upper, got [{self.lower}, {self.upper}]")


@dataclass(frozen=True)
class Output:
    """One output of a plant: its name (what goals and costs refer to) and its unit."""

    name: str
    unit: str = ""

    def __post_init__(self):
        if not (isinstance(self.name, str) and self.name):
            raise ConfigError(f"a plant output needs a non-empty name, got {self.name!r}")


class Plant:
    """Base class of plants. Subclasses set `name`, `axes`, `outputs` and define `evaluate`.

    `evaluate(points)` takes float64[K, N] in the order of `axes` and returns
    float64[K, len(outputs)]. A plant whose outputs cost differently may also override
    `evaluate_outputs` to compute only the outputs asked for.
    """

    name: str = "plant"
    axes: tuple[Axis, ...] = ()
    outputs: tuple[Output, ...] = ()

    def evaluate(self, points: np.ndarray) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def evaluate_outputs(self, points: np.ndarray, names: Sequence[str]) -> np.ndarray:
        """float64[K, len(names)]: the named outputs only (default: all of them, then select)."""
        values = np.asarray(self.evaluate(points))
        check_values(self, points, values, self.output_names)
        return values[:, [self.output_index(n) for n in names]]

    def identity(self) -> str | None:
        """A string that fixes every number the plant returns (its cache key); None: no cache."""
        return None

    @property
    def axis_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.axes)

    @property
    def output_names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.outputs)

    def output_index(self, name: str, setting: str = "output") -> int:
        """The column of output `name`; a ConfigError naming `setting` when there is none."""
        if name not in self.output_names:
            raise ConfigError(f"{setting}={name!r}: plant {self.name!r} has no output {name!r}; "
                              f"its outputs are {list(self.output_names)}")
        return self.output_names.index(name)

    def describe(self) -> dict:
        """The plant as summary.json records it: name, axes with bounds and units, outputs."""
        return {"name": self.name, "identity": self.identity(),
                "axes": [{"name": a.name, "lower": float(a.lower), "upper": float(a.upper),
                          "unit": a.unit} for a in self.axes],
                "outputs": [{"name": o.name, "unit": o.unit} for o in self.outputs]}


def check_plant(plant: Plant) -> None:
    """The declarations: axes and outputs present, names unique."""
    for what, items in (("axes", plant.axes), ("outputs", plant.outputs)):
        if not items:
            raise ConfigError(f"plant {plant.name!r} declares no {what}")
        names = [i.name for i in items]
        if len(set(names)) != len(names):
            raise ConfigError(f"plant {plant.name!r}: {what} names must be unique, got {names}")


def check_domain(plant: Plant, axes: Sequence[str], lower: Sequence[float],
                 upper: Sequence[float], setting: str = "airfoil") -> None:
    """The state box [lower, upper] over `axes` lies inside the plant's declared bounds.

    `setting`: the group of the box's settings in messages (`airfoil.lower/upper`); "" names
    the bare `axes`, `lower/upper` (`learn`'s arguments).
    """
    group = f"{setting}." if setting else ""
    for k, name in enumerate(axes):
        if name not in plant.axis_names:
            raise ConfigError(f"{group}axes: plant {plant.name!r} has no axis {name!r}; its "
                              f"axes are {list(plant.axis_names)}")
        ax = plant.axes[plant.axis_names.index(name)]
        lo, hi = float(lower[k]), float(upper[k])
        if lo < ax.lower or hi > ax.upper:
            raise ConfigError(
                f"{group}lower/upper: axis {name!r} spans [{lo:g}, {hi:g}], outside the bounds "
                f"plant {plant.name!r} declares, [{ax.lower:g}, {ax.upper:g}] {ax.unit}".rstrip())


def check_values(plant: Plant, points: np.ndarray, values: np.ndarray,
                 names: Sequence[str]) -> None:
    """Shape [K, len(names)] and finite values, or a PlantError naming the point and output."""
    k = len(points)
    if values.shape != (k, len(names)):
        raise PlantError(f"plant {plant.name!r} returned shape {tuple(values.shape)} for {k} "
                         f"points; expected ({k}, {len(names)}) (outputs {list(names)})")
    bad = ~np.isfinite(values)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        point = dict(zip(plant.axis_names, (float(v) for v in points[i]), strict=True))
        raise PlantError(f"plant {plant.name!r} returned {values[i, j]} for output "
                         f"{names[j]!r} at {point} ({int(bad.sum())} non-finite values in "
                         f"{k} points)")


class PlantTable:
    """`table(points[K, N], names) -> float64[K, len(names)]` over a state box of a plant.

    The state box's axes are a subset of the plant's (`state_axes`, in order); the plant's
    other axes stay at `fixed` (a value per plant axis not in the state). Every table is
    checked (`check_values`), cached under `cache_dir` when the plant has an `identity`, timed
    (`seconds`, all threads) and logged in one line.
    """

    def __init__(self, plant: Plant, state_axes: Sequence[str],
                 fixed: dict[str, float] | None = None,
                 cache_dir: str | None = None):
        check_plant(plant)
        self.plant = plant
        self.state_axes = tuple(state_axes)
        fixed = dict(fixed or {})
        missing = [a.name for a in plant.axes if a.name not in self.state_axes
                   and a.name not in fixed]
        if missing:
            raise ConfigError(f"plant {plant.name!r}: axes {missing} are neither state axes nor "
                              f"given a fixed value")
        self._fixed = fixed
        self._columns = [self.state_axes.index(a.name) if a.name in self.state_axes else None
                         for a in plant.axes]
        self._cache_dir = cache_dir
        self._lock = threading.Lock()
        self._seconds = 0.0

    @property
    def seconds(self) -> float:
        """Wall seconds spent in this table's plant evaluations and cache reads so far."""
        return self._seconds

    def plant_points(self, points: npt.ArrayLike) -> np.ndarray:
        """State points [K, N] -> the plant's full points [K, len(plant.axes)]."""
        points = np.asarray(points, dtype=np.float64)
        full = np.empty((len(points), len(self.plant.axes)))
        for k, (ax, col) in enumerate(zip(self.plant.axes, self._columns, strict=True)):
            full[:, k] = points[:, col] if col is not None else self._fixed[ax.name]
        return full

    def check_box(self, lower: Sequence[float], upper: Sequence[float],
                  setting: str = "airfoil") -> None:
        """The state box and the fixed values inside the plant's declared bounds."""
        check_domain(self.plant, self.state_axes, lower, upper, setting)
        for ax in self.plant.axes:
            if ax.name in self._fixed and not ax.lower <= self._fixed[ax.name] <= ax.upper:
                raise ConfigError(f"{setting}.{ax.name}={self._fixed[ax.name]:g} is outside "
                                  f"the bounds plant {self.plant.name!r} declares, "
                                  f"[{ax.lower:g}, {ax.upper:g}]")

    def __call__(self, points: npt.ArrayLike, names: Sequence[str], *,
                 direct: bool = False) -> np.ndarray:
        """float64[K, len(names)] at state points [K, N].

        `direct`: for plants with an approximation of their own (the panel plant's lattice
        fit), every point evaluated by the plant itself.
        """
        full = self.plant_points(points)
        names = tuple(names)
        for n in names:
            self.plant.output_index(n)
        t0 = time.perf_counter()
        values, hit = self._cached(full, names, direct)
        seconds = time.perf_counter() - t0
        with self._lock:
            self._seconds += seconds
        if getattr(self.plant, "logs_tables", False):
            return values
        label = ", ".join(names)
        if hit:
            log.info("%s table (%s): %s points from the cache (%.2f s)", self.plant.name, label,
                     f"{len(full):,}", seconds)
        else:
            log.info("%s table (%s): %s points, %s points/s, %.1f s", self.plant.name, label,
                     f"{len(full):,}", f"{len(full) / seconds:,.0f}" if seconds > 0 else "-",
                     seconds)
        return values

    def evaluate(self, points: npt.ArrayLike, names: Sequence[str]) -> np.ndarray:
        """float64[K, len(names)] at state points [K, N], checked and timed like a table but
        neither cached nor logged (an optimiser's many small batches: `experiment.optimum`)."""
        t0 = time.perf_counter()
        values = self._evaluate(self.plant_points(points), tuple(names), False)
        with self._lock:
            self._seconds += time.perf_counter() - t0
        return values

    def output(self, name: str, *, direct: bool = False) -> OutputFn:
        """`fn(points[K, N]) -> float64[K]`: one output of the plant over the state box."""
        return OutputFn(self, name, direct)

    def _evaluate(self, full: np.ndarray, names: tuple[str, ...], direct: bool) -> np.ndarray:
        try:
            if direct and getattr(self.plant, "has_direct", False):
                values = self.plant.evaluate_outputs(full, names, direct=True)
            else:
                values = self.plant.evaluate_outputs(full, names)
        except (PlantError, KeyboardInterrupt):
            raise
        except ConfigError:
            raise
        except Exception as err:
            point = dict(zip(self.plant.axis_names, (float(v) for v in full[0]), strict=True)) \
                if len(full) else {}
            raise PlantError(f"plant {self.plant.name!r} raised {type(err).__name__}: {err} "
                             f"(evaluating outputs {list(names)} at {len(full)} points, the "
                             f"first {point})") from err
        values = np.asarray(values, dtype=np.float64)
        check_values(self.plant, full, values, names)
        return values

    def _cached(self, full: np.ndarray, names: tuple[str, ...], direct: bool
                ) -> tuple[np.ndarray, bool]:
        identity = self.plant.identity()
        if self._cache_dir is None or identity is None or not len(full):
            return self._evaluate(full, names, direct), False
        from multires_q.plants import cache

        key = hashlib.sha256(repr((identity, names)).encode() + full.tobytes()).hexdigest()
        values = cache.load(self._cache_dir, key, full, len(names))
        if values is not None:
            return values, True
        values = self._evaluate(full, names, direct)
        cache.store(self._cache_dir, key, full, values)
        return values, False


class OutputFn:
    """`fn(points[K, N]) -> float64[K]`, one named output of a `PlantTable`."""

    def __init__(self, table: PlantTable, name: str, direct: bool = False):
        table.plant.output_index(name)
        self.table, self.name, self.direct = table, name, direct

    def __call__(self, points: npt.ArrayLike) -> np.ndarray:
        return self.table(points, (self.name,), direct=self.direct)[:, 0]
