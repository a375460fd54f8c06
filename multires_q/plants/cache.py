"""On-disk cache of plant tables: one .npz per (plant identity, outputs, exact points).

Data only (`allow_pickle=False`): a file someone else wrote can change numbers, and is checked
(key, shape, finite) before use; a bad file is one log line and the table is recomputed. Out of
space (or a folder that cannot be made) is one log line too, and the run goes on without
keeping that table. The folder is `panel.cache_dir`: ``.cache/panel`` for the command line,
the per-user `core.trust.user_cache_dir` for `multires_q.learn`.
"""

from __future__ import annotations

import logging
import os

import numpy as np

from multires_q.core import trust
from multires_q.core.errors import WriteError, one_line
from multires_q.core.io import save_npz

log = logging.getLogger("multires_q")


def path_of(cache_dir: str | os.PathLike, key: str) -> str:
    return os.path.join(os.fspath(cache_dir), f"plant-{key[:32]}.npz")


def load(cache_dir: str | os.PathLike, key: str, points: np.ndarray, n_outputs: int
         ) -> np.ndarray | None:
    """The cached values [K, n_outputs] of `points` under `key`, or None (missing or bad)."""
    path = path_of(cache_dir, key)
    if not os.path.exists(path):
        return None
    try:
        with open(path, "rb") as f, np.load(f, allow_pickle=False) as data:
            stored = str(data["key"])
            values = np.array(data["values"], dtype=np.float64)
    except Exception as exc:  # corrupt, truncated, missing fields
        log.warning("plant-table cache %s is unreadable (%s); recomputing", path, one_line(exc))
        return None
    if stored != key or values.shape != (len(points), n_outputs) or \
            not np.all(np.isfinite(values)):
        log.warning("plant-table cache %s does not match its key, shape or is non-finite; "
                    "recomputing", path)
        return None
    return values


def store(cache_dir: str | os.PathLike, key: str, points: np.ndarray, values: np.ndarray) -> None:
    """Keep a table (atomically, in a private folder); out of space or a folder that cannot be
    made: one log line, no file."""
    try:
        trust.private_dir(cache_dir)
        save_npz(path_of(cache_dir, key), key=np.array(key), points=points, values=values)
    except WriteError as err:
        log.warning("plant-table cache: %s; going on without caching this table", err.strerror)
    except OSError as err:  # the per-user folder of a library call on a read-only home
        log.warning("plant-table cache %s: %s; going on without caching this table",
                    cache_dir, one_line(err))
