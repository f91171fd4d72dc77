"""Grid adapters of the classical baselines: perceived occupancy, the env's planning grid, routes.

:func:`static_occupancy` turns the perceived obstacle mask into the static occupancy grid,
:func:`planning_grid` wraps the env's macro-step planning grid, :func:`snap_to_free` moves a
point onto a free cell and :func:`static_route` computes a shortest route through goal regions
(used to find the objects obstructing a task).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.sparse.csgraph import dijkstra

from maner_env.camera import Camera
from maner_env.planning import GridMap
from maner_env.robot import RobotSpec
from maner_env.tasking import planning_grid as _env_planning_grid

__all__ = ["planning_grid", "snap_to_free", "static_occupancy", "static_route"]


def static_occupancy(obstacle_mask: np.ndarray, camera: Camera, cell_size: float) -> np.ndarray:
    """Static occupancy grid (True = blocked) from a perceived obstacle mask.

    Mirrors the env's rasterisation rule: cell ``(r, c)`` is blocked iff an obstacle covers its
    centre; the grid has ``floor(arena / cell_size)`` cells per side, the arena side being the
    image side seen through ``camera``.

    Parameters
    ----------
    obstacle_mask : np.ndarray
        ``(S, S)`` bool obstacle pixels (:attr:`SceneEstimate.obstacle_mask`).
    camera : Camera
        Pixel <-> world calibration.
    cell_size : float
        Cell side in metres (the env config's ``cell_size``).

    Returns
    -------
    np.ndarray
        ``(H, W)`` bool.
    """
    if not (cell_size > 0):
        raise ValueError(f"cell_size must be > 0 metres, got {cell_size!r}")
    mask = np.asarray(obstacle_mask, dtype=bool)
    arena = camera.image_size / camera.pixels_per_meter
    n = int(math.floor(arena / cell_size + 1e-9))
    centres = (np.arange(n) + 0.5) * cell_size
    xy = np.stack(np.meshgrid(centres, centres, indexing="xy"), axis=-1)  # (n, n, 2) (x, y)
    uv = np.floor(camera.world_to_pixel(xy)).astype(np.int64)
    s = mask.shape[0]
    inside = (uv[..., 0] >= 0) & (uv[..., 0] < s) & (uv[..., 1] >= 0) & (uv[..., 1] < s)
    u = np.clip(uv[..., 0], 0, s - 1)
    v = np.clip(uv[..., 1], 0, s - 1)
    return np.where(inside, mask[v, u], True)


def planning_grid(static_blocked: np.ndarray, cell_size: float, spec: RobotSpec,
                  discs: np.ndarray, starts: np.ndarray | None = None
                  ) -> tuple[GridMap, np.ndarray]:
    """The env's macro-step planning grid and per-robot planning radii, from perceived inputs.

    :func:`maner_env.tasking.planning_grid` (the function the env plans with) with every disc
    passed as a floor object: static occupancy ∪ footprints of ``discs``, except footprints a
    robot's nominal planning disc already overlaps; radius ``radius + PLAN_MARGIN`` per robot,
    shrunk to the start's clearance and to half the gap to the nearest other robot.

    Parameters
    ----------
    static_blocked : np.ndarray
        ``(H, W)`` static occupancy.
    cell_size : float
        Cell side in metres.
    spec : RobotSpec
        Robot and object radii.
    discs : np.ndarray
        ``(K, 2)`` object centres and place points in metres.
    starts : np.ndarray, optional
        ``(M, 2)`` robot positions (``None``: no robots, radii empty).

    Returns
    -------
    grid : GridMap
    radii : np.ndarray
        ``(M,)`` planning radius per robot.
    """
    return _env_planning_grid(static_blocked, cell_size, spec, discs, None, starts)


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

