"""The env's rule book: every rule of a macro-step as a pure function over a scene (one copy).

The env (:mod:`maner_env.parallel`) applies these rules to the true scene; the central view's
action masks (:mod:`maner_env.central`), MANER's label functions and its Algorithm 1, the RL
adapter and the classical baselines apply the *same functions* to their (perceived) scene, so
no policy re-implements a rule and every policy is judged by the rules it plans with.
"Scene" below means a :class:`~maner_env.scene.Scene` or any object with its attributes
``occupancy``, ``cell_size``, ``robot`` (a :class:`~maner_env.robot.RobotSpec`),
``object_positions`` and ``robot_poses`` -- e.g. the perceived estimate of
:func:`maner_agents.world.perceived_scene`.

Public API (all pure: no state, no randomness)

Planning grid (σ's macro-step map)
    :func:`scene_planning_grid` ``(scene, place_points=None, drop=(), starts=None) ->
    (GridMap, radii)`` and :func:`scene_planning_blocked` (same arguments, the bool grid only):
    static occupancy ∪ the footprints of the floor objects (except those in ``drop``, e.g. a
    robot's own object that leaves the floor at the pick) ∪ the footprints of the accepted
    (extra) place points. Array forms: :func:`planning_blocked`, :func:`planning_grid`,
    :func:`planning_radii`. A footprint is the set of cells whose centre lies within
    ``object_radius + OBJECT_FOOTPRINT_PAD * cell_size`` of the disc centre. An *object*
    footprint that a robot's nominal planning disc (radius ``radius + PLAN_MARGIN`` at its
    start) already overlaps is left out (a robot touching an object, e.g. after a push: σ could
    not start it otherwise); place-point footprints are always kept.
Planning radii (:func:`planning_radii`)
    ``radius + PLAN_MARGIN`` per robot, shrunk to the clearance of its start (a robot pressed
    against an obstacle) and to half the gap to the nearest other robot. A robot whose radius
    is below ``radius - START_SHRINK_MAX`` cannot be planned (:func:`start_pinned`).
Place-point validity (:class:`PlaceRule`, :func:`place_points_ok`)
    Vectorised over ``(K, 2)`` points. A place point is valid when the object disc stays inside
    the arena, overlaps no static obstacle cell, keeps ``2 * object_radius`` from every other
    floor object (the carried one excepted) and from every already accepted place point, and
    the point is not under a robot (at least :func:`under_robot_distance` from every robot's
    centre, the placing robot included). One named safety margin, ``margin`` (metres, >= 0),
    is added to every one of these clearances; the env uses ``margin=0``, a policy that plans
    on a perceived scene may ask for slack (MANER's ``place_margin``).
Under-robot distance (:func:`under_robot_distance`), object clearance (:func:`object_clearance`)
    ``radius + object_radius + PLAN_MARGIN (+ margin)``; ``2 * object_radius (+ margin)``.
Pick-object selection (:func:`select_pick_object`, :func:`pick_tolerance_px`)
    A pick point (image pixels) selects the floor object whose centre is nearest, if within
    ``object_radius`` (in pixels) ``+ PICK_TOLERANCE_PX``; otherwise none (-1).
Reach regions (:func:`reach_region`, :func:`goal_min_distance`)
    The free cells (at the robot's planning radius) whose centre lies between
    ``radius + object_radius`` (never stand on the point) and ``RobotSpec.reach`` from a point.
σ's goals and dwell (:func:`pick_place_goals`, :func:`pick_place_dwell`, :func:`connected`)
    ``[reach region of the object, reach region of the place point]``, dwell ``[pick_duration,
    place_duration]``. When the margin walls a goal off from the robot's start
    (:func:`connected`), the radius drops to the bare robot radius.
σ's query of one macro-step (:func:`step_goals`, :class:`StepGoals`)
    The grid, radii, goals and dwell of every claimed pick-place of a step, and the robots
    that cannot be planned, exactly as the env builds them: start pinned; an object whose own
    disc walls its place point off leaves the grid (it leaves the floor at the pick); a
    robot whose goals the waiting robots wall off fails without a search. The env executes
    this query and the classical baselines check their tasks with it.

Disc rasterisation helpers: :func:`disc_cells` (cell squares a disc overlaps),
:func:`disc_centre_cells` (cell centres inside a disc), :func:`discs_hit_blocked`,
:func:`start_clearance`.

``maner_env.tasking`` (the former name of this module) re-exports these names for one release.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from maner_env.planning import GridMap

__all__ = [
    "OBJECT_FOOTPRINT_PAD",
    "PICK_TOLERANCE_PX",
    "PLAN_MARGIN",
    "START_SHRINK_MAX",
    "PickPlaceGoals",
    "PlaceRule",
    "StepGoals",
    "connected",
    "disc_cells",
    "disc_centre_cells",
    "discs_hit_blocked",
    "goal_min_distance",
    "object_clearance",
    "pick_place_dwell",
    "pick_place_goals",
    "pick_tolerance_px",
    "place_points_ok",
    "planning_blocked",
    "planning_grid",
    "planning_radii",
    "reach_region",
    "robot_reason",
    "scene_planning_blocked",
    "scene_planning_grid",
    "select_pick_object",
    "start_clearance",
    "start_pinned",
    "step_goals",
    "under_robot_distance",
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

PICK_TOLERANCE_PX = 2.0
"""Pixels beyond the object radius within which a pick point still selects the object."""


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


def goal_min_distance(robot_spec: Any) -> float:
    """Smallest distance (m) of a goal cell's centre to its point: ``radius + object_radius``
    (a robot never stands on the object or on the place point)."""
    return float(robot_spec.radius + robot_spec.object_radius)


def reach_region(grid: GridMap, robot_spec: Any, point: Any, radius: float,
                 min_distance: float | None = None) -> np.ndarray:
    """σ's goal region for "get within reach of ``point``".

    Parameters
    ----------
    grid : GridMap
        Planning grid (:func:`scene_planning_grid`).
    robot_spec : RobotSpec
        ``reach`` (and the radii of :func:`goal_min_distance`).
    point : (x, y)
        Object centre or place point (m).
    radius : float
        The robot's planning radius (m).
    min_distance : float, optional
        ``None`` (the env's rule): :func:`goal_min_distance`.

    Returns
    -------
    np.ndarray
        ``(H, W)`` bool: free cells at ``radius`` whose centre lies between ``min_distance``
        and ``robot_spec.reach`` from ``point``.
    """
    inner = goal_min_distance(robot_spec) if min_distance is None else float(min_distance)
    return grid.reach_region(point, robot_spec.reach, float(radius), inner)


def pick_place_dwell(robot_spec: Any) -> tuple[float, float]:
    """σ's dwell at the two goals of a pick-place: ``(pick_duration, place_duration)`` s."""
    return float(robot_spec.pick_duration), float(robot_spec.place_duration)


def start_pinned(robot_spec: Any, radius: float) -> bool:
    """Whether a robot with planning radius ``radius`` (:func:`planning_radii`) is pinned
    against an obstacle (below ``radius - START_SHRINK_MAX``): σ cannot plan it."""
    return bool(radius < robot_spec.radius - START_SHRINK_MAX)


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
        :func:`goal_min_distance` (never stand on the object).

    Returns
    -------
    PickPlaceGoals
        If ``radius > robot_spec.radius`` and the regions are not :func:`connected` to the
        start at ``radius``, they are rebuilt at ``robot_spec.radius`` (the margin must not
        wall off a goal that the robot itself can reach) and that radius is returned.
    """
    rad = float(radius)
    regions = (reach_region(grid, robot_spec, pick_xy, rad, min_distance),
               reach_region(grid, robot_spec, place_xy, rad, min_distance))
    if rad > robot_spec.radius and not connected(grid, rad, start, regions):
        rad = float(robot_spec.radius)
        regions = (reach_region(grid, robot_spec, pick_xy, rad, min_distance),
                   reach_region(grid, robot_spec, place_xy, rad, min_distance))
    return PickPlaceGoals(rad, regions, pick_place_dwell(robot_spec))


# ---------------------------------------------------------------------------- scene forms
def _scene_objects(scene: Any, drop: Any) -> np.ndarray:
    pos = np.asarray(scene.object_positions, dtype=np.float64).reshape(-1, 2)
    drop_idx = np.fromiter((int(d) for d in drop), np.int64)
    if not drop_idx.size:
        return pos
    keep = np.ones(len(pos), dtype=bool)
    keep[drop_idx[(drop_idx >= 0) & (drop_idx < len(pos))]] = False
    return pos[keep]


def _scene_starts(scene: Any, starts: Any) -> np.ndarray:
    if starts is None:
        return np.asarray(scene.robot_poses, dtype=np.float64).reshape(-1, 3)[:, :2]
    return np.asarray(starts, dtype=np.float64).reshape(-1, 2)


def scene_planning_blocked(scene: Any, place_points: np.ndarray | None = None,
                           drop: Any = (), starts: np.ndarray | None = None) -> np.ndarray:
    """:func:`planning_blocked` of a scene: its occupancy and floor objects.

    Parameters
    ----------
    scene : Scene
        Occupancy, cell size, robot spec, object positions, robot poses.
    place_points : np.ndarray, optional
        ``(P, 2)`` accepted (extra) place points (m); their footprints always block.
    drop : iterable of int
        Indices of floor objects left out (e.g. a robot's own object, which leaves the floor
        at the pick).
    starts : np.ndarray, optional
        ``(M, 2)`` robot centres (default: the scene's robot positions).

    Returns
    -------
    np.ndarray
        ``(H, W)`` bool, a new array.
    """
    return planning_blocked(scene.occupancy, scene.cell_size, scene.robot,
                            _scene_objects(scene, drop), place_points,
                            _scene_starts(scene, starts))


def scene_planning_grid(scene: Any, place_points: np.ndarray | None = None, drop: Any = (),
                        starts: np.ndarray | None = None) -> tuple[GridMap, np.ndarray]:
    """σ's macro-step grid of a scene and the planning radius per robot (the env's).

    Arguments as for :func:`scene_planning_blocked`.

    Returns
    -------
    grid : GridMap
    radii : np.ndarray
        ``(M,)`` :func:`planning_radii` at ``starts``.
    """
    return planning_grid(scene.occupancy, scene.cell_size, scene.robot,
                         _scene_objects(scene, drop), place_points,
                         _scene_starts(scene, starts))


# ---------------------------------------------------------------------------- a step's query
@dataclass(frozen=True)
class StepGoals:
    """σ's query for one macro-step (:func:`step_goals`).

    Attributes
    ----------
    grid : GridMap
        The grid σ plans on (objects in ``dropped`` left out).
    radii : np.ndarray
        ``(M,)`` planning radius per robot (after the margin fallback).
    goals : list of list of np.ndarray
        Per robot ``[pick region, place region]``, ``[]`` for robots that wait or failed.
    dwell : list of list of float
        Per robot dwell per goal (``[]`` like ``goals``).
    failed : dict
        Robot -> reason, for the claimed robots that cannot be planned (in claim order).
    dropped : frozenset of int
        Objects left out of the grid because their own disc walls their place point off.
    """

    grid: GridMap
    radii: np.ndarray
    goals: list[list[np.ndarray]]
    dwell: list[list[float]]
    failed: dict[int, str]
    dropped: frozenset[int]


def step_goals(scene: Any, starts: np.ndarray,
               claims: Sequence[tuple[int, int, np.ndarray]]) -> StepGoals:
    """σ's grid, radii, goals and dwell for the claimed pick-places of one macro-step.

    Parameters
    ----------
    scene : Scene
        The scene (true, or perceived: :func:`maner_agents.world.perceived_scene`).
    starts : np.ndarray
        ``(M, 2)`` robot centres (m).
    claims : sequence of (robot, object, place_xy)
        One pick-place per robot at most, in the env's claim order.

    Returns
    -------
    StepGoals
        See the module docstring ("σ's query of one macro-step").
    """
    spec = scene.robot
    starts = np.asarray(starts, dtype=np.float64).reshape(-1, 2)
    m = starts.shape[0]
    places = np.array([np.asarray(c[2], dtype=np.float64) for c in claims]).reshape(-1, 2)
    grid, radii = scene_planning_grid(scene, places, (), starts)
    full_grid = grid
    goals: list[list[np.ndarray]] = [[] for _ in range(m)]
    dwell: list[list[float]] = [[] for _ in range(m)]
    failed: dict[int, str] = {}
    planned: list[int] = []
    dropped: set[int] = set()
    for robot, obj, place in claims:
        r = int(robot)
        place_xy = np.asarray(place, dtype=np.float64)
        if start_pinned(spec, radii[r]):
            failed[r] = "start pinned against an obstacle"
            continue
        obj_xy = np.asarray(scene.object_positions[int(obj)], dtype=np.float64)
        # Reach regions at the planning radius; the margin must not wall off a goal that the
        # robot itself can reach (then the bare robot radius is used).
        task = pick_place_goals(grid, spec, starts[r], obj_xy, place_xy, radii[r])
        radii[r] = task.radius
        regions = task.regions
        if (not connected(grid, radii[r], starts[r], regions)
                and connected(grid, radii[r], starts[r], regions[:1])):
            # The pick is reachable but its own object walls the place off (e.g. it blocks the
            # robot's corridor): that object leaves the floor at the pick, so σ may ignore it.
            blocked = scene_planning_blocked(scene, places, sorted(dropped | {int(obj)}),
                                             starts)
            if _roughly_connected(blocked, scene.cell_size, radii[r], starts[r], place_xy,
                                  spec.reach, goal_min_distance(spec)):
                alt = GridMap(blocked, scene.cell_size)
                alt_regions = (reach_region(full_grid, spec, obj_xy, radii[r]),
                               reach_region(alt, spec, place_xy, radii[r]))
                if connected(alt, radii[r], starts[r], alt_regions):
                    dropped.add(int(obj))
                    grid = alt
                    regions = alt_regions
        if not regions[0].any() or not regions[1].any():
            which = "object" if not regions[0].any() else "place point"
            failed[r] = f"no free cell within reach of the {which}"
            continue
        goals[r] = list(regions)
        dwell[r] = list(task.dwell)
        planned.append(r)
    if dropped:
        # Goals computed on an earlier grid must still be free cells of the final one.
        free = {r: grid.free_mask(radii[r]) for r in range(m) if goals[r]}
        goals = [[g & free[r] for g in goals[r]] if goals[r] else [] for r in range(m)]
    _fail_walled_by_waiting(grid, starts, radii, goals, dwell, planned, failed)
    return StepGoals(grid, radii, goals, dwell, failed, frozenset(dropped))


def robot_reason(reason: str, robot: int) -> str:
    """The part of σ's joint failure ``reason`` (``"...; ..."``, one part per robot) that
    concerns ``robot`` (the whole reason when no part names it).

    The env reports this part per robot, and callers deciding from a robot's reason (e.g.
    "its budget ran out") must read only its own part: another robot's "budget exhausted"
    does not make this robot's walled-off goal undecided.
    """
    parts = [p.strip() for p in reason.split(";") if f"robot {robot}" in p]
    return "; ".join(parts) if parts else reason


def _fail_walled_by_waiting(grid: GridMap, starts: np.ndarray, radii: np.ndarray,
                            goals: list[list[np.ndarray]], dwell: list[list[float]],
                            planned: list[int], failed: dict[int, str]) -> None:
    """Fail, without searching, the robots whose goals robots without goals wall off.

    σ treats a robot without goals as an obstacle standing at its start forever, so if an
    active robot's goals are disconnected from its start once those discs are added to the
    map, σ cannot plan it (and would spend its budget proving it). The discs are rasterised
    slightly *inside* the true disc (cells whose centre lies within ``radius - cell *
    sqrt(2) / 2``), so this test never rejects a plannable robot. Robots failed here wait
    too, so the test repeats until nothing changes.
    """
    cs = grid.cell_size
    while planned:
        waiting = [i for i in range(len(goals)) if not goals[i]]
        if not waiting:
            return
        extra = np.zeros(grid.shape, dtype=bool)
        for i in waiting:
            rho = float(radii[i]) - cs * math.sqrt(2.0) / 2
            if rho > 0:
                extra |= disc_centre_cells(starts[i:i + 1], rho, grid.shape, cs)
        if not extra.any():
            return
        walled = GridMap(grid.blocked | extra, cs)
        lost = [r for r in planned
                if not connected(walled, radii[r], starts[r], tuple(goals[r]))]
        if not lost:
            return
        for r in lost:
            failed[r] = "a robot that waits this step walls off the goals"
            goals[r] = []
            dwell[r] = []
            planned.remove(r)


def _roughly_connected(blocked: np.ndarray, cell_size: float, radius: float, start: np.ndarray,
                       point: np.ndarray, reach: float, inner: float) -> bool:
    """Cheap pre-test of whether ``point``'s reach region meets the start's free component.

    Cell-centre distance transform (``distance - cell/2`` approximates the distance to a blocked
    square, slightly pessimistic on diagonals) and 4-connected labelling: about a quarter of
    the cost of a :class:`GridMap`'s exact clearance. Only used to skip hopeless exact tests.
    """
    from scipy import ndimage

    dist = ndimage.distance_transform_edt(~blocked) * cell_size - cell_size / 2
    h, w = blocked.shape
    ys = (np.arange(h) + 0.5) * cell_size
    xs = (np.arange(w) + 0.5) * cell_size
    border = np.minimum(np.minimum(ys, h * cell_size - ys)[:, None],
                        np.minimum(xs, w * cell_size - xs)[None, :])
    free = np.minimum(dist, border) >= radius - 1e-9
    labels, _ = ndimage.label(free)
    r0 = min(max(int(start[1] // cell_size), 0), h - 1)
    c0 = min(max(int(start[0] // cell_size), 0), w - 1)
    window = labels[max(r0 - 1, 0):r0 + 2, max(c0 - 1, 0):c0 + 2]
    mine = set(np.unique(window[window > 0]).tolist())
    d2 = (ys[:, None] - point[1]) ** 2 + (xs[None, :] - point[0]) ** 2
    region = (d2 <= reach * reach) & (d2 >= inner * inner) & free
    return bool(mine & set(np.unique(labels[region]).tolist()))


# ---------------------------------------------------------------------------- place rule
def object_clearance(robot_spec: Any, margin: float = 0.0) -> float:
    """Smallest distance between a place point and another object's centre (or another
    accepted place point): ``2 * object_radius + margin`` metres (the discs must not overlap)."""
    return float(2.0 * robot_spec.object_radius + margin)


def under_robot_distance(robot_spec: Any, margin: float = 0.0) -> float:
    """A place point closer than this to a robot's centre lies under that robot (invalid):
    ``radius + object_radius + PLAN_MARGIN + margin`` metres."""
    return float(robot_spec.radius + robot_spec.object_radius + PLAN_MARGIN + margin)


def _check_margin(margin: float) -> float:
    m = float(margin)
    if not (math.isfinite(m) and m >= 0):
        raise ValueError(f"margin must be a finite float >= 0 metres, got {margin!r}")
    return m


def _finite_rows(pts: np.ndarray) -> np.ndarray:
    return pts[np.all(np.isfinite(pts), axis=1)] if pts.size else pts.reshape(-1, 2)


def _min_dist(points: np.ndarray, others: np.ndarray) -> np.ndarray:
    """``(K,)`` distance from each point to the nearest finite row of ``others`` (inf if none).

    One formula for every batch size (``sqrt(dx^2 + dy^2)`` per pair), so a point's verdict
    does not depend on the points it is tested with."""
    others = _finite_rows(others)
    if not len(points) or not len(others):
        return np.full(len(points), np.inf)
    d2 = np.full(len(points), np.inf)
    for o in others:  # few discs (objects, claims, robots), many points: no (K, N, 2) array
        np.minimum(d2, (points[:, 0] - o[0]) ** 2 + (points[:, 1] - o[1]) ** 2, out=d2)
    return np.sqrt(d2)


@dataclass(frozen=True)
class PlaceRule:
    """The env's place-point rule on one scene, with the safety ``margin`` (see the module
    docstring). Each check takes ``(K, 2)`` points (m) and returns ``(K,)`` bool; :meth:`ok`
    is their conjunction (what the env accepts when ``margin == 0``).

    Attributes
    ----------
    scene : Scene
        Occupancy, cell size, robot spec, floor objects, robots.
    margin : float
        Metres (>= 0) added to every clearance of the rule (the env: 0).
    """

    scene: Any
    margin: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "margin", _check_margin(self.margin))

    @property
    def extent(self) -> np.ndarray:
        """``(width, height)`` of the scene's grid in metres."""
        h, w = np.asarray(self.scene.occupancy).shape
        return np.array([w, h], dtype=np.float64) * float(self.scene.cell_size)

    def static(self, points: Any) -> np.ndarray:
        """The object disc (radius ``object_radius + margin``) lies inside the arena and
        overlaps no static obstacle cell."""
        pts = _points(points, "points")
        ro = float(self.scene.robot.object_radius) + self.margin
        ok = np.all((pts >= ro) & (pts <= self.extent - ro), axis=1)
        if len(pts):
            ok &= ~discs_hit_blocked(pts, ro, self.scene.occupancy, self.scene.cell_size)
        return ok

    @cached_property
    def static_cells(self) -> np.ndarray:
        """:meth:`static` at every cell centre of the grid, ``(H, W)`` bool (computed once).

        Equal to ``static`` of the centres (tested), by one dilation of the occupancy with the
        disc's cell-overlap kernel instead of a window per point."""
        import scipy.ndimage as ndi

        occ = np.asarray(self.scene.occupancy, dtype=bool)
        h, w = occ.shape
        cs = float(self.scene.cell_size)
        ro = float(self.scene.robot.object_radius) + self.margin
        # discs_hit_blocked's test for a disc centred on a cell centre: the cell square at
        # offset k lies max(|k| - 1/2, 0) cells away along each axis.
        span = int(math.ceil(ro / cs)) + 1
        off = np.arange(-span, span + 1)
        dx = np.maximum(np.abs(off) * cs - 0.5 * cs, 0.0)
        kernel = dx[:, None] ** 2 + dx[None, :] ** 2 < ro * ro - 1e-12
        blocked = ndi.binary_dilation(occ, structure=kernel) if occ.any() else occ
        xs = (np.arange(w) + 0.5) * cs
        ys = (np.arange(h) + 0.5) * cs
        inside = (((ys >= ro) & (ys <= h * cs - ro))[:, None]
                  & ((xs >= ro) & (xs <= w * cs - ro))[None, :])
        out = inside & ~blocked
        out.setflags(write=False)
        return out

    def objects(self, points: Any, obj: int | None = None) -> np.ndarray:
        """At least ``2 object_radius + margin`` from every floor object but ``obj`` (the
        carried one; ``None``: every object counts)."""
        pts = _points(points, "points")
        pos = np.asarray(self.scene.object_positions, dtype=np.float64).reshape(-1, 2)
        if obj is not None and 0 <= int(obj) < len(pos):
            pos = np.delete(pos, int(obj), axis=0)
        sep = object_clearance(self.scene.robot, self.margin)
        return _min_dist(pts, pos) >= sep

    def claims(self, points: Any, claimed: Any = None) -> np.ndarray:
        """At least ``2 object_radius + margin`` from every accepted place point ``claimed``."""
        pts = _points(points, "points")
        taken = _points(claimed, "claimed")
        sep = object_clearance(self.scene.robot, self.margin)
        return _min_dist(pts, taken) >= sep

    def robots(self, points: Any) -> np.ndarray:
        """Not under a robot: at least :func:`under_robot_distance` ``(+ margin)`` from every
        robot centre (robots with non-finite positions are ignored)."""
        pts = _points(points, "points")
        starts = np.asarray(self.scene.robot_poses, dtype=np.float64).reshape(-1, 3)[:, :2]
        return _min_dist(pts, starts) >= under_robot_distance(self.scene.robot, self.margin)

    def ok(self, points: Any, obj: int | None = None, claimed: Any = None,
           check_robots: bool = True) -> np.ndarray:
        """All checks (``check_robots=False`` leaves the robots out: they may move away)."""
        ok = self.static(points) & self.objects(points, obj) & self.claims(points, claimed)
        if check_robots:
            ok &= self.robots(points)
        return ok


def place_points_ok(scene: Any, points: Any, obj: int | None = None, claimed: Any = None,
                    margin: float = 0.0, check_robots: bool = True) -> np.ndarray:
    """Vectorised place-point validity (the env's rule, :class:`PlaceRule`).

    Parameters
    ----------
    scene : Scene
    points : array-like
        ``(K, 2)`` (or one ``(2,)``) candidate place points in metres.
    obj : int, optional
        Index of the carried object (its own disc does not count); ``None``: every object.
    claimed : array-like, optional
        ``(P, 2)`` place points already accepted this macro-step.
    margin : float
        Safety margin in metres (>= 0) added to every clearance; the env uses 0.
    check_robots : bool
        Include the under-robot test.

    Returns
    -------
    np.ndarray
        ``(K,)`` bool.

    Raises
    ------
    ValueError
        Points not ``(K, 2)`` or not finite; a negative or non-finite ``margin``.
    """
    return PlaceRule(scene, margin).ok(points, obj, claimed, check_robots)


# ---------------------------------------------------------------------------- pick selection
def pick_tolerance_px(robot_spec: Any, camera: Any) -> float:
    """Pixels from an object's centre within which a pick point selects it:
    ``object_radius * pixels_per_meter + PICK_TOLERANCE_PX``."""
    return float(robot_spec.object_radius * camera.pixels_per_meter + PICK_TOLERANCE_PX)


def select_pick_object(object_uv: Any, pick_uv: Any, tolerance_px: float) -> int:
    """The floor object a pick point selects (the env's rule), or ``-1``.

    Parameters
    ----------
    object_uv : array-like
        ``(N, 2)`` object centres in image pixels.
    pick_uv : (u, v)
        The pick point in pixels.
    tolerance_px : float
        :func:`pick_tolerance_px`.

    Returns
    -------
    int
        Index of the nearest object if its centre lies within ``tolerance_px``, else -1.
    """
    uv = np.asarray(object_uv, dtype=np.float64).reshape(-1, 2)
    if not len(uv):
        return -1
    d = np.hypot(*(uv - np.asarray(pick_uv, dtype=np.float64).reshape(2)).T)
    j = int(np.argmin(d))
    return j if d[j] <= tolerance_px else -1
