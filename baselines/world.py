"""World state of the classical baselines: what is known of the episode and of one macro-step.

:class:`EpisodeContext` holds what a baseline knows after reset and the first target image
(camera, robot spec, the perceived static map and targets); :class:`WorldState` is the
perceived scene of one macro-step with its assessment (satisfied, free and occupied targets,
driving-distance maps, the place-point check); :class:`Task` is one robot's pick-place.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.ndimage as ndi

from baselines.grids import snap_to_free
from maner_agents.perception import SceneEstimate, perceive_target
from maner_agents.world import perceived_scene, static_occupancy
from maner_env.camera import Camera
from maner_env.matching import match_targets
from maner_env.planning import GridMap
from maner_env.robot import DEFAULT_ROBOT, RobotSpec
from maner_env.rules import (
    PLAN_MARGIN,
    PlaceRule,
    planning_grid,
    reach_region,
    under_robot_distance,
)

__all__ = ["EpisodeContext", "Task", "WorldState"]

_BIG = 1e9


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
        self.scene = perceived_scene(current, ctx.targets, ctx.camera, spec, ctx.cell_size,
                                     robot_positions=robots, occupancy=ctx.static_blocked)
        """The perceived scene (:func:`maner_agents.world.perceived_scene`)."""
        self.rule = PlaceRule(self.scene)
        """The env's place-point rule on :attr:`scene` (margin 0: exactly the env's)."""
        self.grid, _ = planning_grid(ctx.static_blocked, ctx.cell_size, spec, self.objects)
        self._dmaps: dict[tuple[int, int | None], np.ndarray] = {}
        self._robot_cells: np.ndarray | None = None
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
        return reach_region(g, self.ctx.spec, self.objects[obj], self.ctx.plan_radius)

    def object_distance_map(self, obj: int, robot: int | None = None) -> np.ndarray:
        """Driving distance (m) from ``obj``'s reach region on the cluttered grid (cached).

        With ``robot``, only the part of the reach region in that robot's free component
        counts (where the robot will stand to pick the object up, so what it can carry the
        object to); the whole region when that part is empty.
        """
        key = (int(obj), None if robot is None else int(robot))
        dm = self._dmaps.get(key)
        if dm is None:
            region = self.pick_region(obj)
            if robot is not None:
                label = self.robot_component(robot)
                comps = self.grid.components(self.ctx.plan_radius)
                mine = region & (comps == label) if label > 0 else region
                region = mine if mine.any() else region
            dm = (self.grid.distance_map(region, self.ctx.plan_radius) if region.any()
                  else np.full(self.grid.shape, np.inf))
            self._dmaps[key] = dm
        return dm

    def robot_component(self, robot: int) -> int:
        """Label of ``robot``'s free component on :attr:`grid` (0: the robot is on no free cell)."""
        r, c = self.robot_cells()[robot]
        return int(self.grid.components(self.ctx.plan_radius)[r, c])

    def robot_cells(self) -> np.ndarray:
        """``(M, 2)`` (row, col) cells of the robots, snapped onto free cells where possible."""
        if self._robot_cells is not None:
            return self._robot_cells.copy()
        out = np.zeros((self.robots.shape[0], 2), dtype=np.int64)
        for i, p in enumerate(self.robots):
            s = snap_to_free(self.grid, p, self.ctx.plan_radius) if np.isfinite(p).all() else None
            q = p if s is None else s
            q = np.clip(np.nan_to_num(q), 0.0, self.ctx.extent - 1e-9)
            out[i] = self.grid.point_to_cell(q[None])[0]
        self._robot_cells = out
        return out.copy()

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
        """Whether the env would accept ``xy`` as the place point of ``obj``.

        The env's rule (:class:`maner_env.rules.PlaceRule`, margin 0) on the perceived scene:
        inside the arena and off static obstacles, off every other object and every place
        point in ``taken``, and not under a robot.
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(1, 2)
        claimed = np.asarray(taken, dtype=np.float64).reshape(-1, 2)
        return bool(self.rule.ok(xy, None if obj < 0 else int(obj), claimed)[0])

    @property
    def keep_out(self) -> float:
        """Robot-place point distance (m) below which a point lies under the robot (the env's
        :func:`maner_env.rules.under_robot_distance`)."""
        return under_robot_distance(self.ctx.spec)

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

