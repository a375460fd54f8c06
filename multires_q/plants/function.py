"""Any Python function as a plant: `FunctionPlant(fn, axes, outputs)`.

`fn(points: float64[K, N]) -> float64[K, n_outputs]` (or float64[K] for one output) is called
on whole tables; with ``vectorized=False`` it is called once per point, ``fn(point[N]) ->
float | sequence``. `load_function` resolves a dotted path the way Hydra's ``_target_`` does
(`hydra.utils.get_object`), so a config can name ``mypackage.module.function``.

A function's tables are cached on disk only under an `identity` its author gives: nothing the
package can see of a function (its source, its name) changes when a global it reads, a closure
variable, a helper it calls or a data file it opens does, and a table served from a stale key
is a silently wrong number. Without one, fn is evaluated again each run.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from multires_q.core.errors import ConfigError
from multires_q.plants.base import Axis, Output, Plant


def _axis(spec) -> Axis:
    if isinstance(spec, Axis):
        return spec
    if isinstance(spec, dict) or hasattr(spec, "keys"):
        return Axis(**dict(spec))
    name, lower, upper, *unit = spec
    return Axis(name, lower, upper, *unit)


def _output(spec) -> Output:
    if isinstance(spec, Output):
        return spec
    if isinstance(spec, str):
        return Output(spec)
    if isinstance(spec, dict) or hasattr(spec, "keys"):
        return Output(**dict(spec))
    return Output(*spec)


def load_function(target: str, setting: str = "plant.target") -> Callable | Plant:
    """The callable (or Plant) a dotted path names (Hydra's `_target_` resolution), or a
    ConfigError."""
    from hydra.utils import get_object

    if not isinstance(target, str) or not target:
        raise ConfigError(f"{setting} must name a callable as 'package.module.function', got "
                          f"{target!r}")
    try:
        fn = get_object(target)
    except Exception as err:
        raise ConfigError(f"{setting}={target!r} cannot be imported: "
                          f"{' '.join(str(err).split())}") from None
    if not callable(fn) and not isinstance(fn, Plant):
        raise ConfigError(f"{setting}={target!r} is neither callable nor a Plant: "
                          f"{type(fn).__name__}")
    return fn


class FunctionPlant(Plant):
    """A plant evaluated by a Python function.

    Args:
      fn: ``fn(points[K, N]) -> values[K, n_outputs]`` (``[K]`` for one output).
      axes: (name, lower, upper[, unit]) tuples, dicts or `Axis`, in the order of fn's columns.
      outputs: names, (name, unit) tuples, dicts or `Output`.
      name: what messages and the summary call it (default: the function's name).
      vectorized: False = fn takes one point [N] and returns a float or n_outputs floats.
      identity: a version string of fn's numbers, to cache its tables on disk: change it
        whenever fn or anything it reads changes (a global, a closure variable, a helper, a
        data file). None (the default): no disk cache, fn is evaluated again each run, so no
        change can serve an old table.
    """

    def __init__(self, fn: Callable, axes: Sequence, outputs: Sequence = ("y",), *,
                 name: str | None = None, vectorized: bool = True,
                 identity: str | None = None):
        if not callable(fn):
            raise ConfigError(f"FunctionPlant needs a callable, got {type(fn).__name__}")
        if identity is not None and not (isinstance(identity, str) and identity):
            raise ConfigError(f"FunctionPlant identity= must be a non-empty version string of "
                              f"fn's numbers (or None: no disk cache), got {identity!r}")
        self.fn = fn
        self.axes = tuple(_axis(a) for a in axes)
        self.outputs = tuple(_output(o) for o in outputs)
        self.name = name or getattr(fn, "__name__", None) or "function"
        self.vectorized = bool(vectorized)
        # The function's own name too: one version string given to two functions is two keys.
        qual = (f"{getattr(fn, '__module__', type(fn).__module__)}."
                f"{getattr(fn, '__qualname__', type(fn).__qualname__)}")
        self._identity = None if identity is None else f"{qual}:{identity}"

    def evaluate(self, points: np.ndarray) -> np.ndarray:
        if self.vectorized:
            values = np.asarray(self.fn(points), dtype=np.float64)
        else:
            values = np.asarray([np.atleast_1d(np.asarray(self.fn(p), dtype=np.float64))
                                 for p in points]).reshape(len(points), -1)
        if values.ndim == 1 and len(self.outputs) == 1:
            values = values[:, None]
        return values

    def identity(self) -> str | None:
        if self._identity is None:
            return None
        spec = [(a.name, a.lower, a.upper) for a in self.axes], self.output_names
        return f"function:{self._identity}:{spec}:vectorized={self.vectorized}"
