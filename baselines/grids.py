"""Grid helpers of the classical baselines: snapping a point onto a free cell, static routes.

The grids themselves come from the env's rule book (:func:`maner_env.rules.planning_grid`) and
the perceived world model (:func:`maner_agents.world.static_occupancy`); this module only
adds :func:`snap_to_free` and :func:`static_route` (a shortest route through goal regions,
used to find the objects obstructing a task).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.sparse.csgraph import dijkstra

from maner_env.planning import GridMap

__all__ = ["snap_to_free", "static_route"]


def snap_to_free(grid: GridMap, point: np.ndarray, radius: float, window: int = 3
                 ) -> np.ndarray | None:
    """``point`` if a disc of ``radius`` fits there, else the nearest free cell centre nearby.

    Parameters
    ----------
    grid : GridMap
        Map whose free cells (for ``radius``) are searched.
    point : (x, y)
        Point in metres.
    radius : float
        Disc radius (m).
    window : int
        Half side, in cells, of the square searched around ``point``'s cell.

    Returns
    -------
    np.ndarray or None
        ``(2,)`` point, or ``None`` when no free cell lies in the window.
    """
    p = np.asarray(point, dtype=np.float64)
    if grid.contains(p[None])[0] and grid.segment_clear(p, p, radius):
        return p
    free = grid.free_mask(radius)
    h, w = grid.shape
    cs = grid.cell_size
    r0, c0 = int(p[1] // cs), int(p[0] // cs)
    rows = np.arange(max(r0 - window, 0), min(r0 + window + 1, h))
    cols = np.arange(max(c0 - window, 0), min(c0 + window + 1, w))
    if rows.size == 0 or cols.size == 0:
        return None
    sub = free[np.ix_(rows, cols)]
    if not sub.any():
        return None
    rr, cc = np.nonzero(sub)
    pts = np.stack([(cols[cc] + 0.5) * cs, (rows[rr] + 0.5) * cs], axis=1)
    return pts[int(np.argmin(np.hypot(*(pts - p).T)))]


def static_route(grid: GridMap, start: np.ndarray, regions: Sequence[np.ndarray],
                 radius: float) -> np.ndarray | None:
    """Shortest 8-connected route visiting the goal regions in order (cell centres).

    Parameters
    ----------
    grid : GridMap
        Map to route on (typically the static map, ignoring movable objects).
    start : (x, y)
        Start point in metres (snapped to a nearby free cell when needed).
    regions : sequence of (H, W) bool masks
        Goal regions in visiting order.
    radius : float
        Robot (planning) radius.

    Returns
    -------
    np.ndarray or None
        ``(K, 2)`` points from the start cell to the last region, ``None`` if unreachable.
    """
    s = snap_to_free(grid, start, radius)
    if s is None:
        return None
    graph = grid.graph(radius)
    free = grid.free_mask(radius)
    cur = int(grid.point_to_index(s[None])[0])
    if not free.flat[cur]:
        return None
    cells = [cur]
    for region in regions:
        src = np.flatnonzero(np.asarray(region, dtype=bool) & free)
        if src.size == 0:
            return None
        dist, pred, _ = dijkstra(graph, directed=True, indices=src, min_only=True,
                                 return_predecessors=True)
        if not np.isfinite(dist[cur]):
            return None
        node = cur
        while pred[node] >= 0:
            node = int(pred[node])
            cells.append(node)
        cur = node
    return grid.index_to_point(np.asarray(cells, dtype=np.int64))

