"""Per-decision planning geometry of MANER's Algorithm 1 on the perceived scene.

:class:`Workspace` mirrors what the environment gives σ (static occupancy ∪ object discs, robot
radius ``radius + PLAN_MARGIN`` shrunk at tight starts, start links), and answers the questions
:mod:`maner_agents.maner.policy` asks every decision: which objects each robot can reach and at
what driving cost, which points are valid place points (the env's place rule with a margin),
whether a place keeps the robot's own route (:meth:`Workspace.keeps_route`) and the team's
access to the remaining work (:meth:`Workspace.cuts_access`, :meth:`Workspace.opens_access`).
:func:`sigma_grid` and :func:`goals_for` build σ's grid and goals through
:mod:`maner_env.tasking`, the env's own implementation.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["Workspace", "goals_for", "sigma_grid"]


class Workspace:
    """Per-decision planning geometry of the perceived scene (distance maps, place rule).

    Mirrors what the env gives σ: static occupancy ∪ object discs, robot radius ``radius +
    PLAN_MARGIN`` shrunk per robot where its start has less clearance (as
    ``RearrangeParallelEnv._planning_grid`` does), starts linked to the free cells of their 3x3
    window reachable by a straight clear move (as the planner does).
    """

    def __init__(self, scene: Any, margin: float) -> None:
        from maner_env.planning import GridMap
        from maner_env.tasking import (
            PLAN_MARGIN,
            START_SHRINK_MAX,
            planning_blocked,
            planning_radii,
        )

        self.scene = scene
        spec = scene.robot
        self.spec = spec
        self.cell = float(scene.cell_size)
        self.margin = float(margin)
        self.radius = float(spec.radius + PLAN_MARGIN)
        occ = np.asarray(scene.occupancy, dtype=bool)
        self.occ = occ
        self.static = GridMap(occ, self.cell)
        starts = np.asarray(scene.robot_poses[:, :2], dtype=np.float64)
        m, n = scene.n_robots, scene.n_objects
        found = np.all(np.isfinite(starts), axis=1)
        self.starts_found = starts[found]
        blocked = planning_blocked(occ, self.cell, spec, scene.object_positions, None,
                                   starts[found])
        self.base = GridMap(blocked, self.cell)
        self.extent = np.array(self.base.extent, dtype=np.float64)
        radii = np.full(m, self.radius)
        if found.any():
            radii[found] = planning_radii(blocked, self.cell, spec, starts[found])
        self.robot_radius = radii
        # Start links, components and distance maps per robot (at its planning radius).
        self.robot_comps: list[set[int]] = []
        self.robot_links: list[list[int]] = []
        self.dmaps = np.full((m, *occ.shape), np.inf)
        for r in range(m):
            comps: set[int] = set()
            links: list[int] = []
            if found[r] and radii[r] >= spec.radius - START_SHRINK_MAX:
                links = self._links(starts[r], float(radii[r]))
                labels = self.base.components(float(radii[r]))
                comps = {int(labels.flat[c]) for c in links} - {0}
                if links:
                    src = np.zeros(occ.shape, dtype=bool)
                    src.flat[links] = True
                    self.dmaps[r] = self.base.distance_map(src, float(radii[r]))
            self.robot_comps.append(comps)
            self.robot_links.append(links)
        # Pick cost: robot -> nearest free cell within reach of each object.
        self._regions: dict[tuple[int, float], np.ndarray] = {}
        self.pick_cost = np.full((m, n), np.inf)
        for r in range(m):
            if not self.robot_comps[r]:
                continue
            for o in range(n):
                region = self.pick_region(o, float(radii[r]))
                if region.any():
                    self.pick_cost[r, o] = float(self.dmaps[r][region].min())
        self._from_object: dict[tuple[int, float], np.ndarray] = {}
        # Candidate place points: every cell centre whose object disc clears the static map.
        ro = float(spec.object_radius)
        ok = self.static.free_mask(ro + self.margin)
        rows, cols = np.nonzero(ok)
        self.cand_rc = (rows, cols)
        self.cand = np.column_stack([(cols + 0.5) * self.cell, (rows + 0.5) * self.cell])
        self.cand_gaps = self._robot_gaps(self.cand)
        self._cand_reach: dict[int, np.ndarray] = {}
        self._obj_d = (np.linalg.norm(self.cand[:, None, :] - scene.object_positions[None], axis=-1)
                       if n else np.zeros((len(self.cand), 0)))
        self._access: tuple[np.ndarray, Any, np.ndarray, np.ndarray] | None = None
        self._lifted_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    # -- access: what a placed (or removed) object does to the team's reach --------------------
    def set_key_points(self, points: np.ndarray) -> None:
        """Points whose reachability a place must not take away (``(P, 2)``: the pick points of
        the unplaced objects and the targets still to fill)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        rr, cc, ring = self._window(pts)
        free = self.base.free_mask(self.radius)
        self._access = (pts, (rr, cc, ring), free, self._key_reach(free, rr, cc, ring))

    def _key_reach(self, free: np.ndarray, rr: np.ndarray, cc: np.ndarray,
                   ring: np.ndarray) -> np.ndarray:
        """Per key point: a free cell of some robot's component in its reach annulus."""
        import scipy.ndimage as ndi

        labels, _ = ndi.label(free, structure=np.ones((3, 3), dtype=bool))
        ids = {int(labels.flat[c]) for links in self.robot_links for c in links} - {0}
        if not ids or not len(rr):
            return np.zeros(len(rr), dtype=bool)
        return np.any(ring & np.isin(labels[rr, cc], list(ids)), axis=1)

    @property
    def key_reach(self) -> np.ndarray:
        """Whether each key point (:meth:`set_key_points`) is reachable now."""
        if self._access is None:
            return np.zeros(0, dtype=bool)
        return self._access[3]

    def _lifted(self, obj: int | None) -> tuple[np.ndarray, np.ndarray]:
        """Free mask and key reach with object ``obj`` lifted off the floor (cached)."""
        assert self._access is not None
        _, (rr, cc, ring), free, before = self._access
        if obj is None:
            return free, before
        if obj not in self._lifted_cache:
            from maner_env.planning import GridMap
            from maner_env.tasking import planning_blocked

            keep = np.ones(self.scene.n_objects, dtype=bool)
            keep[obj] = False
            blocked = planning_blocked(self.occ, self.cell, self.spec,
                                       self.scene.object_positions[keep], None,
                                       self.starts_found)
            # Only cells within radius + object radius of the lifted disc can change: redo the
            # inflation on a window around it (padded by more than the radius, so the
            # window's own border cannot matter) instead of the whole grid.
            h, w = free.shape
            p = self.scene.object_positions[obj]
            roi = int(math.ceil((self.spec.object_radius + self.radius) / self.cell)) + 2
            pad = int(math.ceil(self.radius / self.cell)) + 2
            r0, c0 = int(p[1] // self.cell), int(p[0] // self.cell)
            a0, a1 = max(r0 - roi, 0), min(r0 + roi + 1, h)
            b0, b1 = max(c0 - roi, 0), min(c0 + roi + 1, w)
            w0, w1 = max(a0 - pad, 0), min(a1 + pad, h)
            v0, v1 = max(b0 - pad, 0), min(b1 + pad, w)
            local = GridMap(blocked[w0:w1, v0:v1], self.cell).free_mask(self.radius)
            free_o = free.copy()
            free_o[a0:a1, b0:b1] = local[a0 - w0:a1 - w0, b0 - v0:b1 - v0]
            self._lifted_cache[obj] = (free_o, self._key_reach(free_o, rr, cc, ring))
        return self._lifted_cache[obj]

    def cuts_access(self, place: np.ndarray, ignore: np.ndarray | None = None,
                    lifted: int | None = None) -> bool:
        """Whether object ``lifted`` put down at ``place`` leaves a key point unreachable that
        is reachable with it lifted (key points where ``ignore`` is True do not count: the
        moved object's own pick point, the target being filled)."""
        if self._access is None or not len(self._access[0]):
            return False
        _, (rr, cc, ring), _, _ = self._access
        free, before = self._lifted(lifted)
        p = np.asarray(place, dtype=np.float64).reshape(2)
        inner = self._ring()[0]
        h, w = free.shape
        span = int(math.ceil(inner / self.cell)) + 1
        r0, c0 = int(p[1] // self.cell), int(p[0] // self.cell)
        rs, cs_ = slice(max(r0 - span, 0), min(r0 + span + 1, h)), slice(max(c0 - span, 0),
                                                                         min(c0 + span + 1, w))
        rows = (np.arange(rs.start, rs.stop) + 0.5) * self.cell
        cols = (np.arange(cs_.start, cs_.stop) + 0.5) * self.cell
        disc = np.hypot(cols[None, :] - p[0], rows[:, None] - p[1]) < inner
        if not (free[rs, cs_] & disc).any():
            return False
        after_free = free.copy()
        after_free[rs, cs_] &= ~disc
        after = self._key_reach(after_free, rr, cc, ring)
        lost = before & ~after
        if ignore is not None:
            lost &= ~np.asarray(ignore, dtype=bool)
        return bool(lost.any())

    def opens_access(self, obj: int) -> int:
        """How many unreachable key points become reachable once object ``obj`` is lifted."""
        if self._access is None or not len(self._access[0]):
            return 0
        return int((self._lifted(obj)[1] & ~self._access[3]).sum())

    # -- helpers ------------------------------------------------------------------------------
    def _links(self, xy: np.ndarray, radius: float) -> list[int]:
        """Free cells of the 3x3 window a robot at ``xy`` reaches by one clear straight move."""
        h, w = self.occ.shape
        cs = self.cell
        cr = min(max(int(xy[1] // cs), 0), h - 1)
        cc = min(max(int(xy[0] // cs), 0), w - 1)
        free = self.base.free_mask(radius)
        out = []
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                r, c = cr + dr, cc + dc
                if 0 <= r < h and 0 <= c < w and free[r, c] and self.base.segment_clear(
                        (float(xy[0]), float(xy[1])), ((c + 0.5) * cs, (r + 0.5) * cs), radius):
                    out.append(r * w + c)
        return out

    def pick_region(self, obj: int, radius: float) -> np.ndarray:
        """Free cells within reach of object ``obj`` at planning radius ``radius`` (cached)."""
        key = (int(obj), round(float(radius), 9))
        if key not in self._regions:
            self._regions[key] = self.base.reach_region(self.scene.object_positions[obj],
                                                        self.spec.reach, radius)
        return self._regions[key]

    def _robot_gaps(self, pts: np.ndarray) -> np.ndarray:
        """``(K, M)``: whether each point's object disc clears each robot (NaN robots clear)."""
        starts = self.scene.robot_poses[:, :2]
        if not len(starts) or not len(pts):
            return np.ones((len(pts), len(starts)), dtype=bool)
        need = self.radius + self.spec.object_radius + self.margin  # under_robot_distance
        d = np.linalg.norm(pts[:, None, :] - starts[None], axis=-1)
        return ~(d < need)

    def _clear_of_robots(self, pts: np.ndarray) -> np.ndarray:
        """Whether each point's object disc clears every robot (the env rejects a place point
        under a robot, :func:`maner_env.parallel.under_robot_distance`)."""
        return self._robot_gaps(pts).all(axis=1)

    def _ring(self) -> tuple[float, float]:
        # Cells closer than ``inner`` to a placed object's centre are blocked once it is placed.
        inner = self.spec.object_radius + self.radius + self.cell * math.sqrt(2.0) / 2.0
        return inner, float(self.spec.reach)

    def _window(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per point the window cells (clipped) and whether each is in the reach annulus."""
        inner, outer = self._ring()
        span = int(math.ceil(outer / self.cell)) + 1
        off = np.arange(-span, span + 1)
        dr, dc = (a.ravel() for a in np.meshgrid(off, off, indexing="ij"))
        h, w = self.occ.shape
        base_r = np.floor(pts[:, 1] / self.cell).astype(np.int64)
        base_c = np.floor(pts[:, 0] / self.cell).astype(np.int64)
        rr = base_r[:, None] + dr[None]
        cc = base_c[:, None] + dc[None]
        inside = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
        d = np.hypot((cc + 0.5) * self.cell - pts[:, :1], (rr + 0.5) * self.cell - pts[:, 1:])
        ring = inside & (d >= inner) & (d <= outer)
        return np.clip(rr, 0, h - 1), np.clip(cc, 0, w - 1), ring

    def _comp_mask(self, robot: int) -> np.ndarray:
        labels = self.base.components(float(self.robot_radius[robot]))
        return np.isin(labels, list(self.robot_comps[robot]))

    def _reachable(self, pts: np.ndarray, robot: int) -> np.ndarray:
        """Whether a free cell of the robot's component lies in the reach annulus of each point."""
        if not len(pts) or not self.robot_comps[robot]:
            return np.zeros(len(pts), dtype=bool)
        comp = self._comp_mask(robot)
        rr, cc, ring = self._window(pts)
        return np.any(ring & comp[rr, cc], axis=1)

    def _cand_reachable(self, robot: int) -> np.ndarray:
        """:meth:`_reachable` at every candidate cell centre, by one convolution (cached)."""
        import cv2

        if robot not in self._cand_reach:
            if not self.robot_comps[robot]:
                self._cand_reach[robot] = np.zeros(len(self.cand), dtype=bool)
            else:
                inner, outer = self._ring()
                span = int(math.ceil(outer / self.cell)) + 1
                off = np.arange(-span, span + 1) * self.cell
                dist = np.hypot(off[:, None], off[None, :])
                kernel = ((dist >= inner) & (dist <= outer)).astype(np.float32)
                comp = self._comp_mask(robot).astype(np.float32)
                hits = cv2.filter2D(comp, -1, kernel, borderType=cv2.BORDER_CONSTANT)
                self._cand_reach[robot] = hits[self.cand_rc] > 0.5
        return self._cand_reach[robot]

    # -- place rule ---------------------------------------------------------------------------
    def _objects_clear(self, dist: np.ndarray, exclude: int) -> np.ndarray:
        if dist.shape[1] == 0:
            return np.ones(len(dist), dtype=bool)
        d = dist.copy()
        if 0 <= exclude < d.shape[1]:
            d[:, exclude] = np.inf
        need = 2.0 * self.spec.object_radius + self.margin
        return d.min(axis=1) >= need

    def candidates(self, robot: int, obj: int) -> np.ndarray:
        """Valid place points (cell centres) for ``robot`` carrying object ``obj``: ``(K, 2)``."""
        if not self.robot_comps[robot]:
            return np.zeros((0, 2))
        ok = (self.cand_gaps.all(axis=1) & self._cand_reachable(robot)
              & self._objects_clear(self._obj_d, obj))
        return self.cand[ok]

    def valid_points(self, pts: np.ndarray, robot: int, obj: int,
                     check_robots: bool = True) -> np.ndarray:
        """The same place rule at arbitrary points ``(K, 2)`` (e.g. targets): ``(K,)`` bool
        (``check_robots=False`` ignores the robots' current discs: they may move away)."""
        from maner_env.parallel import discs_hit_blocked

        pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
        if not len(pts) or not self.robot_comps[robot]:
            return np.zeros(len(pts), dtype=bool)
        ro = self.spec.object_radius + self.margin
        ok = np.all((pts >= ro) & (pts <= self.extent - ro), axis=1)
        ok &= ~discs_hit_blocked(pts, ro, self.occ, self.cell)
        if check_robots:
            ok &= self._clear_of_robots(pts)
        n = self.scene.n_objects
        dist = (np.linalg.norm(pts[:, None, :] - self.scene.object_positions[None], axis=-1)
                if n else np.zeros((len(pts), 0)))
        ok &= self._objects_clear(dist, obj)
        ok &= self._reachable(pts, robot)
        return ok

    def keeps_route(self, robot: int, obj: int, place: np.ndarray) -> bool:
        """Whether, with ``place`` accepted, σ's goals of this pick-place stay connected to the
        robot's start (:mod:`maner_env.tasking`: σ blocks the place footprint for the whole
        plan, so a place point in the robot's own corridor walls it off)."""
        return goals_for(self.scene, np.asarray(place, dtype=np.float64).reshape(1, 2), robot,
                      obj, np.asarray(place, dtype=np.float64)) is not None

    def place_cost(self, robot: int, obj: int, pts: np.ndarray) -> np.ndarray:
        """Driving distance from the pick region of ``obj`` to the nearest free cell within reach
        of each point (``inf`` where none), at ``robot``'s planning radius."""
        pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
        radius = float(self.robot_radius[robot])
        key = (int(obj), round(radius, 9))
        if key not in self._from_object:
            region = self.pick_region(obj, radius)
            self._from_object[key] = (self.base.distance_map(region, radius)
                                      if region.any() else np.full(self.occ.shape, np.inf))
        dmap = self._from_object[key]
        if not len(pts):
            return np.zeros(0)
        rr, cc, ring = self._window(pts)
        return np.where(ring, dmap[rr, cc], np.inf).min(axis=1)


def sigma_grid(scene: Any, starts: np.ndarray, places: np.ndarray) -> tuple[Any, np.ndarray]:
    """σ's macro-step grid and radii for given place points (:func:`maner_env.tasking.
    planning_grid`, the env's own implementation, on the perceived scene)."""
    from maner_env.tasking import planning_grid

    return planning_grid(scene.occupancy, scene.cell_size, scene.robot, scene.object_positions,
                         places.reshape(-1, 2), starts)


def goals_for(scene: Any, places: np.ndarray, robot: int, obj: int, place: np.ndarray,
              grid: Any = None, radii: np.ndarray | None = None) -> Any:
    """σ's goals of ``robot`` moving ``obj`` to ``place`` (:func:`maner_env.tasking.
    pick_place_goals`), or ``None`` when the robot cannot be planned (start pinned, a region
    empty or not connected to its start)."""
    from maner_env.tasking import START_SHRINK_MAX, connected, pick_place_goals

    starts = scene.robot_poses[:, :2]
    if grid is None or radii is None:
        grid, radii = sigma_grid(scene, starts, places)
    spec = scene.robot
    if radii[robot] < spec.radius - START_SHRINK_MAX:
        return None
    goals = pick_place_goals(grid, spec, starts[robot], scene.object_positions[obj], place,
                             float(radii[robot]))
    if not goals.feasible or not connected(grid, goals.radius, starts[robot], goals.regions):
        return None
    return goals
