"""The numbers a run tracker logs, read from summary.json, and the config as flat params.

`summary_scalars` gives every series as `tag -> [(step, value), ...]`: a learning curve's step
is its episode count, a single number's step is 0, a per-level list's step is the level. The
same series go to MLflow metrics and to TensorBoard scalars (`reporting.tracker`).
"""

from __future__ import annotations

import json
import math
from typing import Any

Series = dict[str, list[tuple[int, float]]]


def _number(value: Any) -> float | None:
    """A finite int or float as float; None for anything else (None, bools, NaN, text)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) if math.isfinite(value) else None


def _put(out: Series, tag: str, points) -> None:
    """Add a series, keeping only its finite points; an empty series is left out."""
    kept = [(int(step), v) for step, value in points if (v := _number(value)) is not None]
    if kept:
        out[tag] = kept


def _curve(out: Series, prefix: str, curve) -> None:
    """A success curve [[episodes, mean, lower, upper], ...] as three series by episode."""
    rows = curve or []
    for i, name in ((1, "success"), (2, "success_lower"), (3, "success_upper")):
        _put(out, f"{prefix}/{name}", [(row[0], row[i]) for row in rows])


def summary_scalars(summary: dict) -> Series:
    """Success curves by episode, composite success and ceiling, state counts, timings."""
    out: Series = {}
    ceilings = (summary.get("optimal_policy") or {}).get("levels") or []
    for j, lvl in enumerate(summary.get("levels") or []):
        prefix = f"level_{lvl.get('level', j + 1)}"
        _curve(out, prefix, lvl.get("success_curve"))
        _put(out, f"{prefix}/states", [(0, lvl.get("states"))])
        _put(out, f"{prefix}/ceiling", [(0, ceilings[j] if j < len(ceilings) else None)])
    single = summary.get("single_resolution") or {}
    _curve(out, "single_resolution", single.get("success_curve"))
    comp = summary.get("composite_success") or {}
    for key, tag in (("mean", "success"), ("lower", "success_lower"), ("upper", "success_upper")):
        _put(out, f"composite/{tag}", [(0, comp.get(key))])
    ceiling = ((summary.get("optimal_policy") or {}).get("composite") or {}).get("mean")
    _put(out, "composite/ceiling", [(0, ceiling)])
    for name, part in (("multiresolution", summary.get("multiresolution") or {}),
                       ("single_resolution", single)):
        _put(out, f"states/{name}", [(0, part.get("states"))])
        _put(out, f"state_action_pairs/{name}", [(0, part.get("state_action_pairs"))])
    for key, value in (summary.get("timings_s") or {}).items():
        if isinstance(value, list):  # one entry per level
            _put(out, f"timings_s/{key}", list(enumerate(value, start=1)))
        else:
            _put(out, f"timings_s/{key}", [(0, value)])
    _put(out, "operational/success", [(0, (summary.get("operational") or {}).get(
        "success_pooled"))])
    return out


def flat_params(config: dict, limit: int) -> dict[str, str]:
    """The config as `a.b.c -> text`, lists as JSON; a value longer than `limit` is cut.

    A cut value ends in `...`; the whole config is in summary.json and the hydra/ artifacts.
    """
    out: dict[str, str] = {}

    def walk(node: Any, prefix: str) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                walk(value, f"{prefix}{key}.")
            return
        text = json.dumps(node) if isinstance(node, list | tuple) else str(node)
        out[prefix[:-1]] = text if len(text) <= limit else text[:limit - 3] + "..."

    walk(config, "")
    return out
