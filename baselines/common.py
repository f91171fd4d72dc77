"""Shared machinery of the classical baselines (paper V-A): perception, grids, σ checks, clearing.

Both baselines work from observations only: the ``current`` / ``target`` images (classical
perception :func:`maner_agents.perception.perceive`), the reset infos' camera, robot spec and
env config. They never read ``env.unwrapped.scene``.

One macro-step of a :class:`ClassicalPolicy`:

1. **Perceive** ``Z_t`` (objects, robots) every step and ``Z_T`` (targets, static obstacles)
   once per episode (cached in the :class:`EpisodeContext`).
2. **Assess** (:class:`WorldState`): which targets are *satisfied* (one-to-one same-colour
   matching within tolerance, :func:`maner_env.matching.match_targets` on the perceived
   positions), which open targets are *free* (no object on them) and which are *occupied* by a
   misplaced object (that object must move first: non-monotone instances).
3. **Propose** tasks (object -> place point per robot): the policy-specific part
   (:meth:`ClassicalPolicy.propose`).
4. **Check** the tasks jointly with σ (:func:`maner_env.planning.plan`) under the same goal
   semantics as the env (reach regions around the object and the place point, dwell = pick /
   place durations, the grid = static obstacles ∪ floor objects ∪ chosen place points inflated
   by the robot radius plus :data:`maner_env.parallel.PLAN_MARGIN`) and a deterministic
   expansion budget. A robot σ cannot plan gets the *obstructing* objects of its task cleared
   instead: the shortest route on the static map (first avoiding the objects that already sit
   on their targets) is computed, the movable objects whose discs come within robot radius +
   object radius of it are the obstructors, and the first one along the route is relocated to a
   spot chosen by the policy (:meth:`ClassicalPolicy.choose_spot`) among free spots away from
   targets, objects, robots and the routes of the step's tasks.
5. **Act**: pick point = the perceived object's pixel centroid, place point = the target's
   perceived pixel centroid (or the relocation spot mapped with the camera).

Everything random comes from the policy's ``np.random.Generator`` (seeded in ``reset``) and every
search is bounded by expansion / candidate counts, never by wall-clock time, so the actions are
a deterministic function of the seed and the observations.
"""

from __future__ import annotations

import math
from abc import abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.ndimage as ndi
from scipy.sparse.csgraph import dijkstra

from maner_agents.perception import SceneEstimate, perceive, perceive_target
from maner_agents.policy import BasePolicy
from maner_env.actions import pick_place_action, wait_action
from maner_env.camera import Camera
from maner_env.matching import match_targets
from maner_env.planning import GridMap
from maner_env.robot import DEFAULT_ROBOT, RobotSpec
from maner_env.tasking import (
    PLAN_MARGIN,
    START_SHRINK_MAX,
    discs_hit_blocked,
    pick_place_goals,
)
from maner_env.tasking import planning_grid as _env_planning_grid

__all__ = [
    "BaselineConfig",
    "ClassicalPolicy",
    "EpisodeContext",
    "PlanCheck",
    "Task",
    "WorldState",
    "check_tasks",
    "find_obstructors",
    "planning_grid",
    "relocation_spots",
    "static_occupancy",
    "static_route",
]

_BIG = 1e9


# ============================================================================ config
@dataclass(frozen=True)
class BaselineConfig:
    """Knobs shared by both classical baselines (all searches are count-bounded).

    Attributes
    ----------
    plan_budget : int or None
        σ node expansions per feasibility check; ``None`` uses the env's ``planner_budget``
        from the reset infos (the budget the env itself plans with).
    max_plan_calls : int
        Feasibility checks (σ calls) per macro-step; robots still unplanned after them wait.
    max_candidates : int
        Largest number of relocation spots considered per obstructor (spots are sub-sampled
        on a regular lattice first, so the choice is deterministic).
    spot_clearance : float
        Smallest distance (m) between a relocation spot and any target (so parked objects do
        not become new obstructions of the goals).
    satisfied_tol_frac : float
        A target counts as satisfied when a same-coloured object is perceived within
        ``satisfied_tol_frac * success_tol`` of it (margin for perception error).
    max_repeats : int
        A pick of an object that was issued this many times without the object moving is
        skipped from then on (it is stuck, e.g. the env's planner keeps failing on it).
    detour_penalty : float
        Metres added to a shortest-path distance measured on the static map when the
        cluttered map has no path (the pair needs clearing first; greedy matching cost).
    """

    plan_budget: int | None = 40_000
    max_plan_calls: int = 4
    max_candidates: int = 400
    spot_clearance: float = 0.3
    satisfied_tol_frac: float = 0.8
    max_repeats: int = 3
    detour_penalty: float = 5.0

    def __post_init__(self) -> None:
        if self.plan_budget is not None and (
            isinstance(self.plan_budget, bool) or int(self.plan_budget) != self.plan_budget
            or self.plan_budget < 1
        ):
            raise ValueError(f"plan_budget must be None or an int >= 1, got {self.plan_budget!r}")
        for name, lo in (("max_plan_calls", 1), ("max_candidates", 1), ("max_repeats", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or int(v) != v or v < lo:
                raise ValueError(f"{name} must be an int >= {lo}, got {v!r}")
        if not (math.isfinite(self.spot_clearance) and self.spot_clearance >= 0):
            raise ValueError(
                f"spot_clearance must be a float >= 0 (m), got {self.spot_clearance!r}")
        if not (0.0 < self.satisfied_tol_frac <= 1.0):
            raise ValueError(
                f"satisfied_tol_frac must be in (0, 1], got {self.satisfied_tol_frac!r}"
            )
        if not (math.isfinite(self.detour_penalty) and self.detour_penalty >= 0):
            raise ValueError(
                f"detour_penalty must be a float >= 0 (m), got {self.detour_penalty!r}")


# ============================================================================ grids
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


def _snap(grid: GridMap, point: np.ndarray, radius: float, window: int = 3) -> np.ndarray | None:
    """``point`` if a disc of ``radius`` fits there, else the nearest free cell centre nearby."""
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
    s = _snap(grid, start, radius)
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


def find_obstructors(route: np.ndarray, objects: np.ndarray, exclude: Sequence[int],
                     radius: float, object_radius: float, cell_size: float) -> list[int]:
    """Objects whose discs come within ``radius + object_radius`` of a route, in route order.

    Parameters
    ----------
    route : np.ndarray
        ``(K, 2)`` route points (cell centres, at most one diagonal apart).
    objects : np.ndarray
        ``(N, 2)`` object centres.
    exclude : sequence of int
        Object indices never reported (the carried object, objects already being moved).
    radius, object_radius, cell_size : float
        Planning radius of the robot, object radius, grid cell side (a half diagonal is added
        because the grid blocks every cell an object disc touches).
    """
    objects = np.asarray(objects, dtype=np.float64).reshape(-1, 2)
    if route is None or len(route) == 0 or objects.size == 0:
        return []
    d = np.linalg.norm(objects[:, None, :] - route[None, :, :], axis=-1)  # (N, K)
    lim = radius + object_radius + cell_size * math.sqrt(0.5)
    hit = d < lim
    skip = set(int(i) for i in exclude)
    out = [(int(np.argmax(hit[j])), j) for j in range(objects.shape[0])
           if hit[j].any() and j not in skip]
    out.sort()
    return [j for _, j in out]


# ============================================================================ episode state
@dataclass(frozen=True)
class EpisodeContext:
    """What a baseline knows about the episode after reset and the first target image.

    Attributes
    ----------
    agents : tuple of str
        Agent names in robot-index order.
    camera : Camera
        The calibration handed out in the reset infos.
    spec : RobotSpec
        Robot and object constants.
    cell_size, success_tol : float
        From the env config.
    planner_budget : int
        The env's σ budget per macro-step.
    plan_radius : float
        ``spec.radius + PLAN_MARGIN`` (the radius the env plans with).
    static_blocked : np.ndarray
        ``(H, W)`` perceived static occupancy (from the target image, which has no robots).
    static_grid : GridMap
        Grid of ``static_blocked``.
    targets : SceneEstimate
        Perceived target image: ``object_positions`` / ``object_colors`` / ``object_pixels``
        are the targets.
    """

    agents: tuple[str, ...]
    camera: Camera
    spec: RobotSpec
    cell_size: float
    success_tol: float
    planner_budget: int
    plan_radius: float
    static_blocked: np.ndarray = field(repr=False)
    static_grid: GridMap = field(repr=False)
    targets: SceneEstimate = field(repr=False)

    @property
    def image_size(self) -> int:
        """Image side in pixels."""
        return int(self.camera.image_size)

    @property
    def extent(self) -> np.ndarray:
        """``(width, height)`` of the grid in metres."""
        return np.asarray(self.static_grid.extent, dtype=np.float64)

    @classmethod
    def build(cls, infos: Mapping[str, Mapping[str, Any]], target_image: np.ndarray
              ) -> EpisodeContext:
        """Build from the env's reset infos and one target image ``Z_T``.

        Raises
        ------
        ValueError
            If the infos lack the camera.
        """
        if not infos:
            raise ValueError("infos must hold the env's reset infos keyed by agent (got none)")
        agents = sorted(infos, key=lambda a: int(infos[a].get("agent_index", 0)))
        first = infos[agents[0]]
        camera = first.get("camera")
        if not isinstance(camera, Camera):
            raise ValueError("infos[agent]['camera'] must be a maner_env.camera.Camera")
        spec = first.get("robot", DEFAULT_ROBOT)
        if not isinstance(spec, RobotSpec):
            spec = DEFAULT_ROBOT
        cfg = first.get("config") or {}
        cell_size = float(cfg.get("cell_size", 0.05))
        success_tol = float(cfg.get("success_tol", 0.1))
        budget = int(cfg.get("planner_budget", 200_000))
        targets = perceive_target(np.asarray(target_image), camera, robot=spec)
        blocked = static_occupancy(targets.obstacle_mask, camera, cell_size)
        return cls(tuple(agents), camera, spec, cell_size, success_tol, budget,
                   spec.radius + PLAN_MARGIN, blocked, GridMap(blocked, cell_size), targets)


@dataclass(frozen=True)
class Task:
    """A pick-place a baseline wants one robot to do.

    Attributes
    ----------
    robot : int
        Robot index.
    obj : int
        Perceived object index (this step).
    place : np.ndarray
        ``(2,)`` place point in metres.
    place_uv : np.ndarray
        ``(2,)`` place point in pixels (the target's perceived centroid for target moves).
    kind : str
        ``"target"`` (onto a target), ``"buffer"`` (off an occupied target when no free one of
        its colour exists) or ``"clear"`` (an obstructor out of another task's way).
    target : int
        Target index for ``"target"`` tasks, else -1.
    """

    robot: int
    obj: int
    place: np.ndarray
    place_uv: np.ndarray
    kind: str = "target"
    target: int = -1


class WorldState:
    """The perceived scene of one macro-step and the derived assessment.

    Attributes
    ----------
    ctx : EpisodeContext
    objects, colors, obj_uv : np.ndarray
        Perceived objects (metres, colour class, pixels).
    robots : np.ndarray
        ``(M, 2)`` robot centres (perception; odometry where a robot is not seen).
    targets, target_colors, target_uv : np.ndarray
        Perceived targets.
    target_object, object_target : np.ndarray
        One-to-one same-colour matching within tolerance (-1 = none).
    occupant : np.ndarray
        ``(K,)`` per open target the index of an object lying on it (-1: free or satisfied).
    grid : GridMap
        Static map ∪ all floor objects (the env's grid before any place point is added).
    """

    def __init__(self, ctx: EpisodeContext, current: SceneEstimate,
                 poses: np.ndarray | None = None, satisfied_tol_frac: float = 0.8) -> None:
        self.ctx = ctx
        spec = ctx.spec
        ro = spec.object_radius
        self.objects = np.asarray(current.object_positions, dtype=np.float64).reshape(-1, 2)
        self.colors = np.asarray(current.object_colors, dtype=np.int64)
        self.obj_uv = np.asarray(current.object_pixels, dtype=np.float64).reshape(-1, 2)
        robots = np.asarray(current.robot_positions, dtype=np.float64).reshape(-1, 2).copy()
        if poses is not None:
            missing = ~np.isfinite(robots).all(axis=1)
            robots[missing] = np.asarray(poses, dtype=np.float64)[missing, :2]
        self.robots = robots
        t = ctx.targets
        self.targets = np.asarray(t.object_positions, dtype=np.float64).reshape(-1, 2)
        self.target_colors = np.asarray(t.object_colors, dtype=np.int64)
        self.target_uv = np.asarray(t.object_pixels, dtype=np.float64).reshape(-1, 2)
        strict = match_targets(self.objects, self.colors, self.targets, self.target_colors,
                               tolerance=ctx.success_tol * satisfied_tol_frac)
        # Satisfied = within the strict tolerance (perception margin), else it is retouched.
        self.target_object = strict.target_object
        self.object_target = strict.object_target
        k = self.targets.shape[0]
        self.occupant = np.full(k, -1, dtype=np.int64)
        if self.objects.size and k:
            d = np.linalg.norm(self.targets[:, None, :] - self.objects[None, :, :], axis=-1)
            d[:, self.object_target >= 0] = np.inf
            near = d < 2.0 * ro + 0.01
            open_t = self.target_object < 0
            has = near.any(axis=1) & open_t
            self.occupant[has] = np.argmin(d[has], axis=1)
        self.grid, _ = planning_grid(ctx.static_blocked, ctx.cell_size, spec, self.objects)
        self._dmaps: dict[int, np.ndarray] = {}
        self.cache: dict[str, Any] = {}
        """Scratch space for policy-specific per-step caches."""

    # ------------------------------------------------------------------ views
    @property
    def misplaced(self) -> np.ndarray:
        """Indices of objects that satisfy no target."""
        return np.flatnonzero(self.object_target < 0)

    @property
    def open_targets(self) -> np.ndarray:
        """Indices of targets not satisfied."""
        return np.flatnonzero(self.target_object < 0)

    def free_targets(self) -> np.ndarray:
        """Open targets with no object on them."""
        return np.flatnonzero((self.target_object < 0) & (self.occupant < 0))

    def solved(self) -> bool:
        """Whether every perceived target is satisfied."""
        return bool(self.targets.shape[0]) and bool(np.all(self.target_object >= 0))

    def pick_region(self, obj: int, grid: GridMap | None = None) -> np.ndarray:
        """Reach region (free cells within reach) of object ``obj`` on ``grid``."""
        g = self.grid if grid is None else grid
        return g.reach_region(self.objects[obj], self.ctx.spec.reach, self.ctx.plan_radius)

    def object_distance_map(self, obj: int) -> np.ndarray:
        """Driving distance (m) from ``obj``'s reach region on the cluttered grid (cached)."""
        dm = self._dmaps.get(obj)
        if dm is None:
            region = self.pick_region(obj)
            dm = (self.grid.distance_map(region, self.ctx.plan_radius) if region.any()
                  else np.full(self.grid.shape, np.inf))
            self._dmaps[obj] = dm
        return dm

    def robot_cells(self) -> np.ndarray:
        """``(M, 2)`` (row, col) cells of the robots, snapped onto free cells where possible."""
        out = np.zeros((self.robots.shape[0], 2), dtype=np.int64)
        for i, p in enumerate(self.robots):
            s = _snap(self.grid, p, self.ctx.plan_radius) if np.isfinite(p).all() else None
            q = p if s is None else s
            q = np.clip(np.nan_to_num(q), 0.0, self.ctx.extent - 1e-9)
            out[i] = self.grid.point_to_cell(q[None])[0]
        return out

    def reach_cost(self, dm: np.ndarray) -> np.ndarray:
        """Per cell, the smallest value of ``dm`` within reach of the cell centre.

        Turns a distance map to "standing cells" into a distance to "being able to put an
        object down at this cell" (used for place points).
        """
        r = int(math.floor(self.ctx.spec.reach / self.ctx.cell_size))
        yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
        foot = (yy * yy + xx * xx) * self.ctx.cell_size ** 2 <= self.ctx.spec.reach ** 2
        big = np.where(np.isfinite(dm), dm, _BIG)
        out = ndi.minimum_filter(big, footprint=foot, mode="constant", cval=_BIG)
        return np.where(out >= _BIG, np.inf, out)

    def place_ok(self, xy: np.ndarray, obj: int, taken: Sequence[np.ndarray]) -> bool:
        """Whether the env would accept ``xy`` as a place point, and no robot stands there.

        The env's checks (inside the arena, off static obstacles, off every other object and
        accepted place point) plus a robot keep-out (an object put down next to a robot's
        position would put that robot's next start inside the inflated map).
        """
        ro = self.ctx.spec.object_radius
        xy = np.asarray(xy, dtype=np.float64)
        ext = self.ctx.extent
        if np.any(xy < ro) or np.any(xy > ext - ro):
            return False
        if discs_hit_blocked(xy[None], ro, self.ctx.static_blocked, self.ctx.cell_size)[0]:
            return False
        sep = 2.0 * ro + 0.01
        others = np.delete(self.objects, obj, axis=0) if obj >= 0 else self.objects
        if others.size and np.min(np.hypot(*(others - xy).T)) < sep:
            return False
        for p in taken:
            if np.hypot(*(np.asarray(p) - xy)) < sep:
                return False
        return self.robot_on(xy) < 0

    @property
    def keep_out(self) -> float:
        """Smallest robot-place point distance (m) the baselines accept."""
        return self.ctx.plan_radius + self.ctx.spec.object_radius + 1.5 * self.ctx.cell_size

    def robot_on(self, xy: np.ndarray) -> int:
        """Index of a robot standing within :attr:`keep_out` of ``xy``, or -1."""
        ok = np.isfinite(self.robots).all(axis=1)
        if not ok.any():
            return -1
        d = np.where(ok, np.hypot(*(np.nan_to_num(self.robots) - xy).T), np.inf)
        k = int(np.argmin(d))
        return k if d[k] < self.keep_out else -1

    def robot_blocked_targets(self) -> dict[int, int]:
        """Free open targets that only a standing robot keeps from being used: target -> robot."""
        out: dict[int, int] = {}
        for t in self.free_targets():
            r = self.robot_on(self.targets[t])
            if r >= 0:
                out[int(t)] = r
        return out


# ============================================================================ feasibility
@dataclass(frozen=True)
class PlanCheck:
    """Outcome of :func:`check_tasks`.

    Attributes
    ----------
    failed : frozenset of int
        Robots with a task that σ could not plan.
    reasons : dict
        Robot -> why.
    expansions : int
        σ expansions spent.
    """

    failed: frozenset[int]
    reasons: dict[int, str]
    expansions: int


def check_tasks(state: WorldState, tasks: Mapping[int, Task], budget: int,
                seed: int) -> PlanCheck:
    """Plan the tasks jointly with σ exactly the way the env will (see the module docstring).

    Parameters
    ----------
    state : WorldState
    tasks : mapping robot -> Task
    budget : int
        Deterministic σ expansion budget.
    seed : int
        σ's seed (re-orderings).
    """
    from maner_env.planning import plan

    ctx = state.ctx
    spec = ctx.spec
    m = state.robots.shape[0]
    starts = np.nan_to_num(state.robots.copy())
    starts = np.clip(starts, 1e-6, ctx.extent - 1e-6)
    places = np.array([t.place for t in tasks.values()]).reshape(-1, 2)
    grid, radii = planning_grid(ctx.static_blocked, ctx.cell_size, spec,
                                np.concatenate([state.objects, places], axis=0), starts)
    failed: set[int] = set()
    reasons: dict[int, str] = {}
    goals: list[list[np.ndarray]] = [[] for _ in range(m)]
    dwell = np.empty(m, dtype=object)  # ragged per-robot lists, one entry per goal
    for i in range(m):
        dwell[i] = []
    for r, t in tasks.items():
        if radii[r] < spec.radius - START_SHRINK_MAX:
            failed.add(r)
            reasons[r] = "start pinned against an obstacle"
            continue
        task = pick_place_goals(grid, spec, starts[r], state.objects[t.obj], t.place, radii[r],
                                min_distance=0.0)
        radii[r] = task.radius
        pick, place = task.regions
        if not task.feasible:
            failed.add(r)
            reasons[r] = "no free cell within reach of the " + (
                "object" if not pick.any() else "place point")
            continue
        goals[r] = [pick, place]
        dwell[r] = list(task.dwell)
    if not any(goals):
        return PlanCheck(frozenset(failed), reasons, 0)
    try:
        result = plan(grid, starts, goals, [float(v) for v in radii], spec.max_speed, None,
                      int(seed), dwell=dwell, max_expansions=int(budget), partial=True)
    except ValueError as exc:  # an input σ rejects (the env then fails every robot too)
        for r in tasks:
            failed.add(r)
            reasons.setdefault(r, f"planner rejected the query: {exc}")
        return PlanCheck(frozenset(failed), reasons, 0)
    for r in result.failed_robots:
        if int(r) in tasks:
            failed.add(int(r))
            reasons[int(r)] = str(result.reason or "planner failed")
    return PlanCheck(frozenset(failed), reasons, int(result.expansions))


# ============================================================================ relocation spots
def relocation_spots(state: WorldState, source_dm: np.ndarray, keep_out: Sequence[np.ndarray],
                     taken: Sequence[np.ndarray], obj: int, clearance: float,
                     max_candidates: int, avoid: tuple[np.ndarray, float] | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Free spots an object could be parked at, with their driving cost from ``source_dm``.

    A spot is a cell centre (on a lattice thinned to at most ``max_candidates`` spots) where the
    env would accept the object (:meth:`WorldState.place_ok`), at least ``clearance`` from every
    target, off the routes in ``keep_out`` (by robot radius + object radius), and within reach
    of a cell reachable in ``source_dm``.

    Parameters
    ----------
    state : WorldState
    source_dm : np.ndarray
        ``(H, W)`` driving distance from where the carrying robot picks the object.
    keep_out : sequence of (K, 2) arrays
        Routes of the step's tasks (spots must not obstruct them).
    taken : sequence of (2,) arrays
        Place points already chosen this step.
    obj : int
        The object to park (ignored by the overlap test).
    clearance : float
        Smallest spot-target distance (m).
    max_candidates : int
        Lattice thinning target.
    avoid : (points, distance), optional
        Extra points every spot must stay ``distance`` away from.

    Returns
    -------
    spots : np.ndarray
        ``(S, 2)`` candidate points in metres (deterministic order: row-major).
    costs : np.ndarray
        ``(S,)`` driving distance (m) to a cell within reach of each spot.
    """
    ctx = state.ctx
    ro = ctx.spec.object_radius
    grid = state.grid
    cost_map = state.reach_cost(source_dm)
    ok = np.isfinite(cost_map) & ~grid.inflated(ro + 0.5 * ctx.cell_size)
    n_ok = int(ok.sum())
    if n_ok == 0:
        return np.zeros((0, 2)), np.zeros(0)
    step = max(1, int(math.ceil(math.sqrt(n_ok / max_candidates))))
    lattice = np.zeros_like(ok)
    lattice[::step, ::step] = True
    rows, cols = np.nonzero(ok & lattice)
    pts = np.stack([grid.cell_centers_x[cols], grid.cell_centers_y[rows]], axis=1)
    costs = cost_map[rows, cols]
    sel = np.ones(len(pts), dtype=bool)
    if state.targets.size and clearance > 0:
        d = np.linalg.norm(pts[:, None, :] - state.targets[None, :, :], axis=-1).min(axis=1)
        sel &= d >= clearance
    if avoid is not None and len(avoid[0]):
        d = np.linalg.norm(pts[:, None, :] - np.asarray(avoid[0])[None, :, :], axis=-1)
        sel &= d.min(axis=1) >= avoid[1]
    lim = ctx.plan_radius + ro + ctx.cell_size
    for route in keep_out:
        if route is None or len(route) == 0 or not sel.any():
            continue
        d = np.linalg.norm(pts[sel, None, :] - route[None, :, :], axis=-1).min(axis=1)
        idx = np.flatnonzero(sel)
        sel[idx[d < lim]] = False
    idx = np.flatnonzero(sel)
    good = [int(i) for i in idx if state.place_ok(pts[i], obj, taken)]
    return pts[good], costs[good]


# ============================================================================ the policy
class ClassicalPolicy(BasePolicy):
    """Skeleton of a classical baseline: perceive, propose, check with σ, clear obstructions.

    Subclasses implement :meth:`propose` (which robot moves which object where) and
    :meth:`choose_spot` (which relocation spot an obstructor goes to).

    Parameters
    ----------
    config : BaselineConfig, optional
        Shared knobs; keyword arguments override its fields (``plan_budget=...``).
    **overrides
        :class:`BaselineConfig` fields.
    """

    def __init__(self, config: BaselineConfig | None = None, **overrides: Any) -> None:
        super().__init__()
        base = config if config is not None else BaselineConfig()
        if not isinstance(base, BaselineConfig):
            raise ValueError(f"config must be a BaselineConfig, got {type(base).__name__}")
        unknown = set(overrides) - set(BaselineConfig.__dataclass_fields__)
        if unknown:
            raise ValueError(
                f"unknown keyword(s) {sorted(unknown)}; allowed: "
                f"{sorted(BaselineConfig.__dataclass_fields__)}"
            )
        fields_ = {**{k: getattr(base, k) for k in BaselineConfig.__dataclass_fields__},
                   **overrides}
        self.config = BaselineConfig(**fields_)
        self.rng = np.random.default_rng(0)
        self.ctx: EpisodeContext | None = None
        self._issued: dict[tuple[int, int, int], int] = {}
        self._last_picks: list[np.ndarray] = []
        self.last_tasks: dict[int, Task] = {}
        self.last_expansions = 0

    # ------------------------------------------------------------------ life cycle
    def reset(self, infos: dict[str, dict[str, Any]], seed: int | None = None) -> None:
        """Start an episode: store the infos, seed the generator, drop every cache."""
        super().reset(infos, seed)
        self.rng = np.random.default_rng(seed)
        self.ctx = None
        self._issued = {}
        self._last_picks = []
        self.last_tasks = {}
        self.last_expansions = 0

    def _budget(self) -> int:
        assert self.ctx is not None
        b = self.config.plan_budget
        return int(self.ctx.planner_budget if b is None else min(b, self.ctx.planner_budget))

    # ------------------------------------------------------------------ hooks
    @abstractmethod
    def propose(self, state: WorldState, robots: Sequence[int], busy: frozenset[int] = frozenset(),
                taken: Sequence[np.ndarray] = ()) -> dict[int, Task]:
        """Tasks for (a subset of) the free ``robots`` (robot -> task), the policy's choice.

        ``busy`` are objects other tasks already move and ``taken`` their place points (a
        re-proposal after some robots could not be planned)."""

    @abstractmethod
    def choose_spot(self, spots: np.ndarray, costs: np.ndarray) -> int:
        """Index of the relocation spot to use among ``spots`` (non-empty)."""

    # ------------------------------------------------------------------ helpers for subclasses
    def blocked_key(self, state: WorldState, obj: int) -> tuple[int, int]:
        """Key of an object's position (pixels, rounded) for the repeat counter."""
        u, v = np.round(state.obj_uv[obj]).astype(int)
        return int(u), int(v)

    def pair_stuck(self, state: WorldState, robot: int, obj: int) -> bool:
        """Whether ``robot``'s picks of ``obj`` (at its current position) failed too often."""
        key = (int(robot), *self.blocked_key(state, obj))
        return self._issued.get(key, 0) >= self.config.max_repeats

    def is_stuck(self, state: WorldState, obj: int) -> bool:
        """Whether every robot's picks of ``obj`` (at its current position) failed too often."""
        return all(self.pair_stuck(state, r, obj) for r in range(state.robots.shape[0]))

    def walls_off(self, state: WorldState, obj: int, place: np.ndarray) -> bool:
        """Whether putting ``obj`` at ``place`` cuts the robots off another pending goal.

        Pending goals: the other misplaced objects and the other open targets. A goal is
        reachable when its reach region meets the free component of some robot on the static
        map with the placed objects; a placement that makes a reachable goal unreachable (an
        object put back into the only corridor before the others went through) is deferred.
        """
        others = [int(j) for j in state.misplaced if int(j) != obj]
        pois = [state.objects[j] for j in others]
        pois += [state.targets[t] for t in state.open_targets
                 if np.hypot(*(state.targets[t] - place)) > 1e-6]
        if not pois:
            return False
        placed = state.objects[state.object_target >= 0]
        key = "walls_off_base"
        if key not in state.cache:
            state.cache[key] = self._reachable_goals(state, placed, pois)
        before = state.cache[key]
        after = self._reachable_goals(state, np.concatenate([placed, place[None]]), pois)
        return bool(np.any(before & ~after))

    @staticmethod
    def _reachable_goals(state: WorldState, discs: np.ndarray, pois: list[np.ndarray]
                         ) -> np.ndarray:
        ctx = state.ctx
        rad = ctx.plan_radius
        grid, _ = planning_grid(ctx.static_blocked, ctx.cell_size, ctx.spec, discs)
        comps = grid.components(rad)
        labels = []
        for p in state.robots:
            if not np.isfinite(p).all():
                continue
            s = _snap(grid, p, rad, window=4)
            if s is not None:
                c = grid.point_to_cell(s[None])[0]
                labels.append(int(comps[c[0], c[1]]))
        labels = [v for v in labels if v > 0]
        out = np.zeros(len(pois), dtype=bool)
        for k, p in enumerate(pois):
            region = grid.reach_region(p, ctx.spec.reach, rad)
            out[k] = bool(np.isin(comps[region], labels).any())
        return out

    def target_task(self, state: WorldState, robot: int, obj: int, target: int) -> Task:
        """A task moving ``obj`` onto ``target`` (place point = the target's pixel centroid)."""
        return Task(robot, int(obj), state.targets[target].copy(),
                    state.target_uv[target].copy(), "target", int(target))

    def spot_task(self, state: WorldState, robot: int, obj: int, spot: np.ndarray,
                  kind: str) -> Task:
        """A task moving ``obj`` to a relocation spot in metres."""
        uv = state.ctx.camera.world_to_pixel(np.asarray(spot, dtype=np.float64))
        return Task(robot, int(obj), np.asarray(spot, dtype=np.float64), uv, kind, -1)

    def park(self, state: WorldState, robot: int, obj: int, routes: Sequence[np.ndarray],
             taken: Sequence[np.ndarray], kind: str,
             avoid: tuple[np.ndarray, float] | None = None) -> Task | None:
        """A task parking ``obj`` at a :func:`relocation_spots` spot (:meth:`choose_spot`)."""
        dm = state.object_distance_map(obj)
        # The spot must leave the object's own reach region free (the robot stands there).
        region = state.pick_region(obj)
        stand = state.grid.cell_to_point(np.argwhere(region))
        routes = [*routes, stand] if len(stand) else list(routes)
        spots, costs = relocation_spots(state, dm, routes, taken, obj,
                                        self.config.spot_clearance, self.config.max_candidates,
                                        avoid)
        if len(spots) == 0:
            return None
        k = self.choose_spot(spots, costs)
        return self.spot_task(state, robot, obj, spots[k], kind)

    def task_route(self, state: WorldState, task: Task) -> np.ndarray | None:
        """Static-map route of a task (start -> object -> place), avoiding placed objects first."""
        ctx = state.ctx
        rad = ctx.plan_radius
        placed = np.flatnonzero(state.object_target >= 0)
        placed = placed[placed != task.obj]
        grids = []
        if placed.size:
            grids.append(planning_grid(ctx.static_blocked, ctx.cell_size, ctx.spec,
                                       state.objects[placed])[0])
        grids.append(ctx.static_grid)
        for g in grids:
            regions = [g.reach_region(state.objects[task.obj], ctx.spec.reach, rad),
                       g.reach_region(task.place, ctx.spec.reach, rad)]
            route = static_route(g, state.robots[task.robot], regions, rad)
            if route is not None:
                return route
        return None

    # ------------------------------------------------------------------ act
    def act(self, observations: dict[str, Any]) -> dict[str, Any]:
        """One action per agent: pick-place for planned tasks, wait otherwise."""
        agents = list(observations)
        if not agents:
            return {}
        if self.ctx is None:
            if not self.infos:
                raise RuntimeError(f"{type(self).__name__}.act called before reset(infos)")
            self.ctx = EpisodeContext.build(self.infos, observations[agents[0]]["target"])
        ctx = self.ctx
        first = observations[ctx.agents[0]] if ctx.agents[0] in observations else \
            observations[agents[0]]
        current = perceive(np.asarray(first["current"]), ctx.camera, n_robots=len(ctx.agents),
                           robot=ctx.spec)
        poses = np.array([np.asarray(observations[a]["pose"], dtype=np.float64)
                          if a in observations else np.full(3, np.nan) for a in ctx.agents])
        state = WorldState(ctx, current, poses, self.config.satisfied_tol_frac)
        self._update_repeats(state)
        tasks = self.decide(state, [i for i, a in enumerate(ctx.agents) if a in observations])
        self.last_tasks = tasks
        for t in tasks.values():
            key = (t.robot, *self.blocked_key(state, t.obj))
            self._issued[key] = self._issued.get(key, 0) + 1
        self._last_picks = [state.objects[t.obj].copy() for t in tasks.values()]
        out: dict[str, Any] = {}
        limit = float(ctx.image_size)
        for i, a in enumerate(ctx.agents):
            if a not in observations:
                continue
            t = tasks.get(i)
            if t is None:
                out[a] = wait_action()
            else:
                out[a] = pick_place_action(np.clip(state.obj_uv[t.obj], 0.0, limit),
                                           np.clip(t.place_uv, 0.0, limit))
        return out

    def _update_repeats(self, state: WorldState) -> None:
        """Forget the repeat count of positions that no longer hold an object."""
        if not self._issued:
            return
        keys = {self.blocked_key(state, j) for j in range(state.objects.shape[0])}
        self._issued = {k: v for k, v in self._issued.items() if k[1:] in keys}

    def decide(self, state: WorldState, robots: Sequence[int]) -> dict[int, Task]:
        """Propose, check with σ, replace failed tasks by obstruction clearing (bounded)."""
        cfg = self.config
        self.last_expansions = 0
        if state.solved() or state.objects.shape[0] == 0:
            return {}
        tasks = self.propose(state, list(robots))
        self.move_off_targets(state, [r for r in robots if r not in tasks], tasks)
        budget = self._budget()
        tried_clear: set[int] = set()
        dead: set[int] = set()
        for _call in range(cfg.max_plan_calls):
            if not tasks:
                break
            check = check_tasks(state, tasks, budget, int(self.rng.integers(2**31 - 1)))
            self.last_expansions += check.expansions
            if not check.failed:
                return tasks
            if budget < state.ctx.planner_budget and all(
                    "budget" in check.reasons.get(r, "") for r in check.failed):
                # Our smaller budget ran out: undecided, not infeasible; the env plans with its
                # own (larger) budget and a pick that keeps failing becomes "stuck".
                return tasks
            routes = {r: self.task_route(state, t) for r, t in tasks.items()}
            ok = {r: t for r, t in tasks.items() if r not in check.failed}
            busy = {t.obj for t in tasks.values()}
            changed = False
            for r in sorted(check.failed):
                t = tasks[r]
                if t.kind == "clear":
                    continue  # a clearing move that cannot be planned: the robot waits
                route = routes.get(r)
                obs = find_obstructors(route, state.objects, sorted(busy), state.ctx.plan_radius,
                                       state.ctx.spec.object_radius, state.ctx.cell_size)
                obs = [j for j in obs if j not in tried_clear and not self.is_stuck(state, j)]
                if not obs:
                    continue
                j = obs[0]
                taken = [x.place for x in ok.values()]
                keep = [rt for rt in routes.values() if rt is not None]
                new = self.relocate(state, r, j, keep, taken)
                if new is None:
                    continue
                tried_clear.add(j)
                busy.add(j)
                ok[r] = new
                changed = True
            # Robots with nothing to clear: drop one of them (they may fail only because of
            # each other) and re-check the rest; another robot may take the dropped object.
            unfixed = sorted(r for r in check.failed if r not in ok)
            if unfixed:
                dead.add(unfixed[-1])
                ok.update({r: tasks[r] for r in unfixed[:-1]})
                changed = True
            idle = [r for r in robots if r not in ok and r not in dead]
            if idle:
                more = self.propose(state, idle, frozenset(x.obj for x in ok.values()),
                                    [x.place for x in ok.values()])
                changed = changed or bool(more)
                ok.update(more)
            tasks = ok
            if not changed:
                break
        if not tasks:
            return {}
        check = check_tasks(state, tasks, budget, int(self.rng.integers(2**31 - 1)))
        self.last_expansions += check.expansions
        undecided = budget < state.ctx.planner_budget
        return {r: t for r, t in tasks.items() if r not in check.failed
                or (undecided and "budget" in check.reasons.get(r, ""))}

    def move_off_targets(self, state: WorldState, idle: Sequence[int],
                         tasks: dict[int, Task]) -> None:
        """Give idle robots that stand on a free open target a move that takes them away.

        A robot can only move by a pick-place, so it relocates the misplaced object nearest
        to it (one that no task moves; the target's own candidates first) to a spot at least
        ``keep_out + reach`` from the target, where the robot ends the step. Adds to ``tasks``.
        """
        blocked = state.robot_blocked_targets()
        if not blocked:
            return
        busy = {t.obj for t in tasks.values()}
        for t, r in sorted(blocked.items()):
            if r not in idle or r in tasks:
                continue
            cand = [int(j) for j in state.misplaced if int(j) not in busy
                    and not self.is_stuck(state, int(j))]
            if not cand:
                return
            same = [j for j in cand if state.colors[j] == state.target_colors[t]]
            pool = same or cand
            d = np.linalg.norm(state.objects[pool] - state.robots[r], axis=1)
            j = pool[int(np.argmin(d))]
            taken = [x.place for x in tasks.values()]
            avoid = (state.targets[t:t + 1], state.keep_out + state.ctx.spec.reach)
            task = self.park(state, r, j, [], taken, "clear", avoid)
            if task is not None:
                tasks[r] = task
                busy.add(j)

    def relocate(self, state: WorldState, robot: int, obj: int, routes: Sequence[np.ndarray],
                 taken: Sequence[np.ndarray]) -> Task | None:
        """Task moving obstructor ``obj`` out of the way (its own free target if it has one)."""
        if state.object_target[obj] < 0:
            free = [int(t) for t in state.free_targets()
                    if state.target_colors[t] == state.colors[obj]
                    and state.place_ok(state.targets[t], obj, taken)
                    and not self.walls_off(state, obj, state.targets[t])]
            if free:
                dm = state.reach_cost(state.object_distance_map(obj))
                cells = state.grid.point_to_cell(state.targets[free])
                cost = dm[cells[:, 0], cells[:, 1]]
                if np.isfinite(cost).any():
                    k = int(np.argmin(cost))
                    return self.target_task(state, robot, obj, free[k])
        return self.park(state, robot, obj, routes, taken, "clear")
