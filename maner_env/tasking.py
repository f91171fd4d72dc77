"""The macro-step planning problem of a pick-place: σ's grid, radii and goals (one implementation).

The env (:mod:`maner_env.parallel`, macro-step semantics 4) plans every macro-step on a grid and
with goals built by the functions here; agents that want to predict what σ will do (the
classical baselines, :mod:`baselines.common`) call the same functions with perceived positions.

Planning grid (:func:`planning_blocked`, :func:`planning_grid`)
    Static occupancy ∪ the footprints of the floor objects and of the accepted place points: a
    footprint is the set of cells whose centre lies within ``object_radius +
    OBJECT_FOOTPRINT_PAD * cell_size`` of the disc centre. An *object* footprint that a robot's
    nominal planning disc (radius ``radius + PLAN_MARGIN`` at its start) already overlaps is
    left out (a robot touching an object, e.g. after a push: σ could not start it otherwise);
    place-point footprints are always kept (the env never accepts a place point under a robot).
Planning radii (:func:`planning_radii`)
    ``radius + PLAN_MARGIN`` per robot, shrunk to the clearance of its start (a robot pressed
    against an obstacle) and to half the gap to the nearest other robot. A robot whose radius
    is below ``radius - START_SHRINK_MAX`` cannot be planned.
Goals of a pick-place (:func:`pick_place_goals`)
    ``[reach region of the object, reach region of the place point]`` (free cells whose centre
    lies between ``min_distance`` and ``RobotSpec.reach`` from the point; the env uses
    ``radius + object_radius``, never standing on the point), dwell ``[pick_duration,
    place_duration]``. When the margin walls a goal off from the robot's start
    (:func:`connected`), the radius drops to the bare robot radius.

All functions are pure (no state, no randomness).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from maner_env.planning import GridMap

__all__ = [
    "OBJECT_FOOTPRINT_PAD",
    "PLAN_MARGIN",
    "START_SHRINK_MAX",
    "PickPlaceGoals",
    "connected",
    "disc_cells",
    "disc_centre_cells",
    "discs_hit_blocked",
    "pick_place_goals",
    "planning_blocked",
    "planning_grid",
    "planning_radii",
    "start_clearance",
]

PLAN_MARGIN = 0.02
"""Metres added to the robot radius for planning (clearance for the controller's tracking)."""

OBJECT_FOOTPRINT_PAD = 0.25
"""Objects and place points block, for σ, the cells whose centre lies within
``object_radius + OBJECT_FOOTPRINT_PAD * cell_size`` of them (close to the true disc on
average; the worst-case sliver it leaves uncovered, ~0.46 cell diagonal, is below
:data:`PLAN_MARGIN` for 5 cm cells)."""

START_SHRINK_MAX = 0.05
"""A robot whose start clearance is below ``radius - START_SHRINK_MAX`` cannot be planned."""


def _disc_window(points: np.ndarray, radius: float, shape: tuple[int, int],
                 cell_size: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per disc, the cells of a window around it and whether each cell square overlaps it."""
    h, w = shape
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    span = int(math.ceil(radius / cell_size)) + 1
    off = np.arange(-span, span + 1)
    base = np.floor(pts / cell_size).astype(np.int64)  # (K, 2) as (col, row)
    cols = base[:, 0, None] + off[None, :]  # (K, S)
    rows = base[:, 1, None] + off[None, :]
    # Distance from each centre to the nearest point of each cell square, per axis.
    x, y = pts[:, :1], pts[:, 1:]
    dx = np.maximum(np.maximum(cols * cell_size - x, x - (cols + 1) * cell_size), 0.0)
    dy = np.maximum(np.maximum(rows * cell_size - y, y - (rows + 1) * cell_size), 0.0)
    hit = dy[:, :, None] ** 2 + dx[:, None, :] ** 2 < radius * radius - 1e-12  # (K, S, S)
    rr = np.broadcast_to(rows[:, :, None], hit.shape)
    cc = np.broadcast_to(cols[:, None, :], hit.shape)
    inside = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
    return np.clip(rr, 0, h - 1), np.clip(cc, 0, w - 1), hit & inside


def disc_cells(points: np.ndarray, radius: float, shape: tuple[int, int],
               cell_size: float) -> np.ndarray:
    """Boolean mask of the grid cells whose square overlaps any of the discs.

    Parameters
    ----------
    points : np.ndarray
        ``(K, 2)`` disc centres in metres (x = column direction).
    radius : float
        Disc radius in metres.
    shape : tuple of int
        Grid shape ``(H, W)``.
    cell_size : float
        Cell side in metres.

    Returns
    -------
    np.ndarray
        ``(H, W)`` bool mask (touching without overlap does not count).
    """
    mask = np.zeros(shape, dtype=bool)
    rr, cc, keep = _disc_window(points, radius, shape, cell_size)
    mask[rr[keep], cc[keep]] = True
    return mask


def disc_centre_cells(points: np.ndarray, radius: float, shape: tuple[int, int],
                      cell_size: float) -> np.ndarray:
    """Boolean mask of the grid cells whose *centre* lies within ``radius`` of a disc centre."""
    h, w = shape
    mask = np.zeros((h, w), dtype=bool)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if pts.shape[0] == 0:
        return mask
    span = int(math.ceil(radius / cell_size)) + 1
    off = np.arange(-span, span + 1)
    base = np.floor(pts / cell_size).astype(np.int64)
    cols = base[:, 0, None] + off[None, :]
    rows = base[:, 1, None] + off[None, :]
    dx = (cols + 0.5) * cell_size - pts[:, :1]
    dy = (rows + 0.5) * cell_size - pts[:, 1:]
    hit = dy[:, :, None] ** 2 + dx[:, None, :] ** 2 <= radius * radius
    rr = np.broadcast_to(rows[:, :, None], hit.shape)
    cc = np.broadcast_to(cols[:, None, :], hit.shape)
    keep = hit & (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
    mask[rr[keep], cc[keep]] = True
    return mask


def discs_hit_blocked(points: np.ndarray, radius: float, blocked: np.ndarray,
                      cell_size: float) -> np.ndarray:
    """``(K,)`` bool: whether each disc overlaps a blocked cell of ``blocked`` (same rule as
    :func:`disc_cells`)."""
    blocked = np.asarray(blocked, dtype=bool)
    rr, cc, keep = _disc_window(points, radius, blocked.shape, cell_size)
    return np.any(keep & blocked[rr, cc], axis=(1, 2))


def start_clearance(blocked: np.ndarray, cell_size: float, points: np.ndarray,
                    max_dist: float) -> np.ndarray:
    """``(K,)`` distance from each point to the nearest blocked cell square or the grid border,
    capped at ``max_dist``."""
    blocked = np.asarray(blocked, dtype=bool)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    h, w = blocked.shape
    border = np.minimum.reduce([pts[:, 0], pts[:, 1], w * cell_size - pts[:, 0],
                                h * cell_size - pts[:, 1]])
    span = int(math.ceil(max_dist / cell_size)) + 1
    off = np.arange(-span, span + 1)
    base = np.floor(pts / cell_size).astype(np.int64)
    cols = base[:, 0, None] + off[None, :]
    rows = base[:, 1, None] + off[None, :]
    x, y = pts[:, :1], pts[:, 1:]
    dx = np.maximum(np.maximum(cols * cell_size - x, x - (cols + 1) * cell_size), 0.0)
    dy = np.maximum(np.maximum(rows * cell_size - y, y - (rows + 1) * cell_size), 0.0)
    dist = np.sqrt(dy[:, :, None] ** 2 + dx[:, None, :] ** 2)
    rr = np.clip(rows, 0, h - 1)[:, :, None]
    cc = np.clip(cols, 0, w - 1)[:, None, :]
    inside = ((rows >= 0) & (rows < h))[:, :, None] & ((cols >= 0) & (cols < w))[:, None, :]
    hit = inside & blocked[rr, cc]
    nearest = np.where(hit, dist, np.inf).min(axis=(1, 2))
    return np.minimum(np.minimum(nearest, border), max_dist)


def _points(points: Any, name: str) -> np.ndarray:
    if points is None:
        return np.zeros((0, 2))
    pts = np.asarray(points, dtype=np.float64)
    if pts.size and (pts.ndim not in (1, 2) or pts.shape[-1] != 2):
        raise ValueError(f"{name} must be (K, 2) points in metres, got shape {pts.shape}")
    pts = pts.reshape(-1, 2)
    if not np.isfinite(pts).all():
        raise ValueError(f"{name} must be finite (no NaN/inf)")
    return pts


def planning_blocked(occupancy: np.ndarray, cell_size: float, robot_spec: Any,
                     object_discs: np.ndarray, place_points: np.ndarray | None = None,
                     starts: np.ndarray | None = None) -> np.ndarray:
    """Blocked cells of σ's macro-step grid (see the module docstring).

    Parameters
    ----------
    occupancy : np.ndarray
        ``(H, W)`` bool static occupancy (True = blocked).
    cell_size : float
        Cell side in metres, > 0.
    robot_spec : RobotSpec
        Robot and object radii (``radius``, ``object_radius``).
    object_discs : np.ndarray
        ``(K, 2)`` centres (m) of the floor objects that block; their footprints are left out
        where a robot's nominal planning disc overlaps them.
    place_points : np.ndarray, optional
        ``(P, 2)`` accepted place points (m); their footprints always block.
    starts : np.ndarray, optional
        ``(M, 2)`` robot centres (m); ``None`` or empty: no footprint is left out.

    Returns
    -------
    np.ndarray
        ``(H, W)`` bool, a new array.
    """
    if not (cell_size > 0):
        raise ValueError(f"cell_size must be > 0 metres, got {cell_size!r}")
    occ = np.asarray(occupancy, dtype=bool)
    if occ.ndim != 2:
        raise ValueError(f"occupancy must be a 2-D (H, W) bool grid, got shape {occ.shape}")
    cs = float(cell_size)
    objects = _points(object_discs, "object_discs")
    places = _points(place_points, "place_points")
    st = _points(starts, "starts")
    nominal = robot_spec.radius + PLAN_MARGIN
    foot = robot_spec.object_radius + OBJECT_FOOTPRINT_PAD * cs
    discs = np.concatenate([objects, places])
    if not discs.size:
        return occ.copy()
    near = np.zeros(discs.shape[0], dtype=bool)
    if st.size and objects.size:
        d = np.linalg.norm(objects[:, None, :] - st[None, :, :], axis=-1).min(axis=1)
        # Blocked squares of a disc reach at most one cell diagonal beyond it.
        near[:objects.shape[0]] = d < nominal + robot_spec.object_radius + cs * math.sqrt(2.0)
    blocked = occ | disc_centre_cells(discs[~near], foot, occ.shape, cs)
    if near.any():
        rr, cc, keep = _disc_window(st, nominal, occ.shape, cs)
        for k in np.flatnonzero(near):
            one = disc_centre_cells(discs[k:k + 1], foot, occ.shape, cs)
            if not np.any(keep & one[rr, cc]):
                blocked |= one  # near but not overlapping any robot: keep it
    return blocked


def planning_radii(blocked: np.ndarray, cell_size: float, robot_spec: Any,
                   starts: np.ndarray) -> np.ndarray:
    """Planning radius per robot on the grid ``blocked`` (see the module docstring).

    Parameters
    ----------
    blocked : np.ndarray
        ``(H, W)`` bool planning occupancy (:func:`planning_blocked`).
    cell_size : float
        Cell side in metres, > 0.
    robot_spec : RobotSpec
        Robot radius.
    starts : np.ndarray
        ``(M, 2)`` robot centres (m).

    Returns
    -------
    np.ndarray
        ``(M,)`` radii: ``radius + PLAN_MARGIN``, or just below the start clearance or half the
        gap to the nearest other robot where that is smaller.
    """
    if not (cell_size > 0):
        raise ValueError(f"cell_size must be > 0 metres, got {cell_size!r}")
    st = _points(starts, "starts")
    if not st.size:
        return np.zeros(0)
    nominal = robot_spec.radius + PLAN_MARGIN
    clear = start_clearance(blocked, float(cell_size), st, nominal)
    radii = np.where(clear < nominal, clear - 1e-6, nominal)
    gap = np.linalg.norm(st[:, None, :] - st[None, :, :], axis=-1)
    np.fill_diagonal(gap, np.inf)
    half_gap = gap.min(axis=1) / 2
    return np.where(half_gap < radii, half_gap - 1e-6, radii)


def planning_grid(occupancy: np.ndarray, cell_size: float, robot_spec: Any,
                  object_discs: np.ndarray, place_points: np.ndarray | None = None,
                  starts: np.ndarray | None = None) -> tuple[GridMap, np.ndarray]:
    """σ's macro-step grid and the planning radius per robot (see the module docstring).

    Parameters are those of :func:`planning_blocked`.

    Returns
    -------
    grid : GridMap
        Grid of :func:`planning_blocked`.
    radii : np.ndarray
        ``(M,)`` :func:`planning_radii` (empty without ``starts``).
    """
    blocked = planning_blocked(occupancy, cell_size, robot_spec, object_discs, place_points,
                               starts)
    grid = GridMap(blocked, float(cell_size))
    return grid, planning_radii(blocked, cell_size, robot_spec,
                                np.zeros((0, 2)) if starts is None else starts)


def connected(grid: GridMap, radius: float, start: np.ndarray,
              regions: Sequence[np.ndarray]) -> bool:
    """Whether every region meets a free component next to ``start`` at ``radius``.

    "Next to" = the components of the free cells of the 3 x 3 block around the start's cell
    (a start may lie off the free cell centres).

    Parameters
    ----------
    grid : GridMap
    radius : float
        Robot radius (m).
    start : (x, y)
        Robot centre (m); clamped to the grid.
    regions : sequence of (H, W) bool masks
        Goal regions; an empty region is never connected.

    Returns
    -------
    bool
        False also when no free cell lies next to the start.
    """
    comps = grid.components(radius)
    h, w = grid.shape
    cs = grid.cell_size
    r0 = min(max(int(start[1] // cs), 0), h - 1)
    c0 = min(max(int(start[0] // cs), 0), w - 1)
    window = comps[max(r0 - 1, 0):r0 + 2, max(c0 - 1, 0):c0 + 2]
    labels = set(np.unique(window[window > 0]).tolist())
    if not labels:
        return False
    return all(region.any() and bool(labels & set(np.unique(comps[region]).tolist()) - {0})
               for region in regions)


@dataclass(frozen=True)
class PickPlaceGoals:
    """σ's goals of one robot's pick-place.

    Attributes
    ----------
    radius : float
        Planning radius (the given one, or the bare robot radius after the margin fallback).
    regions : tuple of np.ndarray
        ``(pick region, place region)``, ``(H, W)`` bool masks (either may be empty).
    dwell : tuple of float
        ``(pick_duration, place_duration)`` seconds.
    """

    radius: float
    regions: tuple[np.ndarray, np.ndarray]
    dwell: tuple[float, float]

    @property
    def feasible(self) -> bool:
        """Both regions hold a free cell."""
        return bool(self.regions[0].any() and self.regions[1].any())


def pick_place_goals(grid: GridMap, robot_spec: Any, start: np.ndarray, pick_xy: np.ndarray,
                     place_xy: np.ndarray, radius: float,
                     min_distance: float | None = None) -> PickPlaceGoals:
    """Reach regions and dwell of a pick-place, with the env's margin fallback.

    Parameters
    ----------
    grid : GridMap
        Planning grid (:func:`planning_grid`).
    robot_spec : RobotSpec
        ``radius``, ``object_radius``, ``reach``, ``pick_duration``, ``place_duration``.
    start : (x, y)
        Robot centre (m).
    pick_xy, place_xy : (x, y)
        Object centre and place point (m).
    radius : float
        The robot's planning radius (:func:`planning_radii`).
    min_distance : float, optional
        Smallest goal-cell distance to the points; ``None`` (the env's rule):
        ``robot_spec.radius + robot_spec.object_radius`` (never stand on the object).

    Returns
    -------
    PickPlaceGoals
        If ``radius > robot_spec.radius`` and the regions are not :func:`connected` to the
        start at ``radius``, they are rebuilt at ``robot_spec.radius`` (the margin must not
        wall off a goal that the robot itself can reach) and that radius is returned.
    """
    inner = (float(robot_spec.radius + robot_spec.object_radius) if min_distance is None
             else float(min_distance))
    reach = robot_spec.reach
    rad = float(radius)
    regions = (grid.reach_region(pick_xy, reach, rad, inner),
               grid.reach_region(place_xy, reach, rad, inner))
    if rad > robot_spec.radius and not connected(grid, rad, start, regions):
        rad = float(robot_spec.radius)
        regions = (grid.reach_region(pick_xy, reach, rad, inner),
                   grid.reach_region(place_xy, reach, rad, inner))
    return PickPlaceGoals(rad, regions,
                          (float(robot_spec.pick_duration), float(robot_spec.place_duration)))
