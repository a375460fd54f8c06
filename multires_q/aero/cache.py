"""On-disk cache of lift tables, keyed by everything that changes the answer, validated on load."""

from __future__ import annotations

import hashlib
import json
import logging
import os
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from multires_q.aero import panel, solver
from multires_q.core import trust
from multires_q.core.errors import ConfigError, WriteError, one_line
from multires_q.core.io import save_npz

CACHE_FORMAT = "multires_q-lift-table/v1"

log = logging.getLogger("multires_q")


class CachedTable(NamedTuple):
    """A lift table and where it came from."""

    cl: np.ndarray  # [K] float64
    hit: bool  # True when read from a valid cache file
    path: str  # the cache file
    fit: dict | None = None  # the lattice fit's FitReport as a dict (solved now or cached); None
    # for a direct table


_ANSWER_SETTINGS = ("n_panels", "order", "closed_te", "fit", "fit_tol")
_OTHER_SETTINGS = ("chunk", "workers", "progress")


def _answer_settings(settings):
    """The settings that change the numbers (chunk, workers, progress do not); rejects others."""
    unknown = set(settings) - set(_ANSWER_SETTINGS) - set(_OTHER_SETTINGS)
    if unknown:
        raise ConfigError(f"unknown lift_table setting(s) {sorted(unknown)}")
    return {k: v for k, v in settings.items() if k in _ANSWER_SETTINGS}


def _description(pts, settings):
    """`panel.method_description` of a table of validated points pts [K, 4]."""
    answer = _answer_settings(settings)
    shapes = None if answer.get("fit", True) else len(panel.distinct_shapes(pts)[0])
    return panel.method_description(**answer, shapes=shapes)


def cache_key(points: npt.ArrayLike, **settings: Any) -> str:
    """Hex digest of the points' exact bytes and every setting that changes the numbers."""
    pts = solver.validate_points(points)
    return _key(pts, _description(pts, settings))


def _key(pts, meta):
    """`cache_key` of validated points and their `_description`."""
    h = hashlib.sha256()
    h.update(CACHE_FORMAT.encode())
    h.update(json.dumps(meta, sort_keys=True).encode())
    h.update(str(pts.shape).encode())
    h.update(pts.tobytes())
    return h.hexdigest()


def _load_valid(path, key, k):
    """(c_l, fit report dict or None) if the file is readable, matches key and shape, and is
    finite; else None, and one log line says why (the caller recomputes). Data only: no pickle
    is loaded, so a file another user wrote can change numbers (validated here), not run code."""
    try:
        # Opened here: np.load leaves its own handle open when a truncated zip fails to parse.
        with open(path, "rb") as f, np.load(f, allow_pickle=False) as data:
            stored_key = str(data["key"])
            cl = np.array(data["cl"], dtype=np.float64)
            fit = json.loads(str(data["fit"])) if "fit" in data.files else None
    except Exception as exc:  # corrupt, truncated, missing fields
        log.warning("lift-table cache %s is unreadable (%s); recomputing", path, one_line(exc))
        return None
    if stored_key != key:
        log.warning("lift-table cache %s has a mismatched key; recomputing", path)
        return None
    if cl.shape != (k,) or not np.all(np.isfinite(cl)):
        log.warning("lift-table cache %s has shape %s (want (%d,)) or non-finite values; "
                    "recomputing", path, cl.shape, k)
        return None
    return cl, fit


def cached_lift_table_info(points: npt.ArrayLike, *, cache_dir: str | os.PathLike,
                           **settings: Any) -> CachedTable:
    """Like `cached_lift_table`, returning CachedTable(cl, hit, path)."""
    if cache_dir is None or not str(cache_dir):
        raise ConfigError(f"cache_dir must be a directory path, got {cache_dir!r}")
    pts = solver.validate_points(points)
    meta = _description(pts, settings)
    key = _key(pts, meta)
    trust.private_dir(cache_dir)
    path = os.path.join(os.fspath(cache_dir), f"lift-{key[:32]}.npz")
    if os.path.exists(path):
        loaded = _load_valid(path, key, len(pts))
        if loaded is not None:
            return CachedTable(loaded[0], True, path, loaded[1])
    cl, report = panel.lift_table_report(pts, **settings)
    fit = report._asdict() if report is not None else None
    try:
        extra = {"fit": np.array(json.dumps(fit))} if fit is not None else {}
        save_npz(path, key=np.array(key), meta=np.array(json.dumps(meta, sort_keys=True)),
                 points=pts, cl=cl, **extra)
    except WriteError as err:  # out of space: the table is still good, only not kept
        log.warning("lift-table cache: %s; going on without caching this table", err.strerror)
    return CachedTable(cl, False, path, fit)


def cached_lift_table(points: npt.ArrayLike, *, cache_dir: str | os.PathLike,
                      **settings: Any) -> np.ndarray:
    """`panel.lift_table(points, **settings)`, solved once and reused across runs.

    Args:
      points: [K, 4] array of (t %, m %, p, alpha_deg).
      cache_dir: directory for the .npz files (created mode 0700 if missing).
      **settings: n_panels, order, closed_te, fit, fit_tol (part of the key); chunk, workers,
        progress (not).

    Returns:
      np.ndarray [K] float64 of c_l.
    """
    return cached_lift_table_info(points, cache_dir=cache_dir, **settings).cl
