"""Cross-level maps of a hierarchy: up to the finer level, down to the coarser, and `locate`.

The composite agent (`multires_q.composite`) moves between levels through these maps, and
figures read each plotted point from the finest level that covers it (`locate`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from multires_q.errors import ConfigError
from multires_q.grid import GridLevel
from multires_q.multires import Level, readonly

_CHUNK = 1 << 22  # distance-matrix entries per chunk in nearest-in-region searches


class LevelMaps(NamedTuple):
    """Cross-level vertex maps, each a tuple of M arrays int32[S_j] (list index = level - 1).

    up[j]: for each pseudo-goal of levels[j], the index in levels[j+1] of its nearest vertex there
      (inside region j+1 by containment); -1 for other vertices; up[M-1] is all -1.
    down[j]: for each vertex of levels[j], the index in levels[j-1] of the nearest vertex inside
      region j-1; down[0] is all -1.
    """

    up: tuple[np.ndarray, ...]
    down: tuple[np.ndarray, ...]


def _nearest_in_region(grid: GridLevel, region: np.ndarray, points: np.ndarray) -> np.ndarray:
    """int64[K]: the region vertex nearest each point (Euclidean in lattice units of grid)."""
    idx = grid.index(points, snap="nearest")
    miss = ~region[idx]
    if np.any(miss):
        cand = np.flatnonzero(region)
        cand_u = grid.lattice_coords(grid.coords(cand))
        miss_pos = np.flatnonzero(miss)
        miss_u = grid.lattice_coords(points[miss_pos])
        step = max(1, _CHUNK // max(1, len(cand)))
        for s in range(0, len(miss_pos), step):
            d2 = ((miss_u[s : s + step, None, :] - cand_u[None, :, :]) ** 2).sum(-1)
            idx[miss_pos[s : s + step]] = cand[np.argmin(d2, axis=1)]
    return idx


def level_maps(levels: Sequence[Level]) -> LevelMaps:
    """Up (pseudo-goal -> finer level) and down (vertex -> coarser level) maps, composite agent."""
    M = len(levels)
    up, down = [], []
    for j, lv in enumerate(levels):
        u = np.full(lv.grid.n_vertices, -1, dtype=np.int32)
        if j + 1 < M:
            nxt = levels[j + 1]
            pg = np.flatnonzero(lv.pseudo_goals)
            u[pg] = _nearest_in_region(nxt.grid, nxt.region, lv.grid.coords(pg))
        up.append(readonly(u))
        d = np.full(lv.grid.n_vertices, -1, dtype=np.int32)
        if j > 0:
            prv = levels[j - 1]
            d[:] = _nearest_in_region(prv.grid, prv.region, lv.grid.vertices())
        down.append(readonly(d))
    return LevelMaps(tuple(up), tuple(down))


def covers(level: Level, points) -> np.ndarray:
    """bool[K]: the point lies in the level's box and its nearest vertex is in the region."""
    pts = np.asarray(points, dtype=np.float64)
    inside = level.grid.contains(pts)
    return inside & level.region[level.grid.index(pts, snap="nearest")]


def locate(levels: Sequence[Level], points) -> tuple[np.ndarray, np.ndarray]:
    """For each point, the finest level covering it and its nearest vertex there.

    "Covering" is :func:`covers`; level 1 covers everything (points outside the domain snap onto
    its nearest vertex). Used for value-function plots taken from the finest covering level.

    Args:
      levels: the hierarchy.
      points: float[K, N].
    Returns:
      (level_idx int32[K], 0-based list index; vertex_idx int32[K] in that level's grid).
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != levels[0].grid.ndim:
        raise ConfigError(f"points has shape {pts.shape}; expected [K, {levels[0].grid.ndim}]")
    level_idx = np.zeros(len(pts), dtype=np.int32)
    for j in range(1, len(levels)):
        level_idx[covers(levels[j], pts)] = j
    vertex_idx = np.empty(len(pts), dtype=np.int32)
    for j, lv in enumerate(levels):
        sel = level_idx == j
        if np.any(sel):
            vertex_idx[sel] = lv.grid.index(pts[sel], snap="nearest")
    return level_idx, vertex_idx
