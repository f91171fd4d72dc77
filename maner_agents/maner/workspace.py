"""Per-decision planning geometry of MANER's Algorithm 1 on the perceived scene.

:class:`Workspace` applies the env's rule book (:mod:`maner_env.rules`) to the perceived scene
(:func:`maner_agents.world.perceived_scene`): σ's planning grid and radii
(:func:`~maner_env.rules.scene_planning_blocked`, :func:`~maner_env.rules.planning_radii`), the
reach regions, and the place rule (:class:`~maner_env.rules.PlaceRule` with MANER's safety
margin ``place_margin``). On top it answers the questions Algorithm 1's steps ask every
decision: which objects each robot can reach and at what driving cost, which points are valid
place points for a robot (the place rule and a free cell of its component within reach),
whether a place keeps the robot's own route (:meth:`Workspace.keeps_route`) and the team's
access to the remaining work (:meth:`Workspace.cuts_access`, :meth:`Workspace.opens_access`).
:func:`sigma_grid` and :func:`goals_for` build σ's grid and goals with the env's functions.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from maner_env.planning import GridMap

__all__ = ["StaticPlaceMemo", "Workspace", "goals_for", "sigma_grid"]


class Workspace:
    """Per-decision planning geometry of the perceived scene (distance maps, place rule).

    What the env gives σ (:mod:`maner_env.rules`): the planning grid of the scene, robot radius
    ``radius + PLAN_MARGIN`` shrunk per robot where its start has less clearance; starts linked
    to the free cells of their 3x3 window reachable by a straight clear move (as the planner
    does). Robots whose perceived position is not finite are left out of the grid.

    Parameters
    ----------
    scene : Scene
        The perceived scene.
    margin : float
        Safety margin (m, >= 0) of the place rule (:class:`maner_env.rules.PlaceRule`).
    bare_fallback : bool
        Reach goals at the bare robot radius where the planning radius reaches none (σ's
        margin fallback, :func:`maner_env.rules.pick_place_goals`): reachability, pick and
        place costs, candidate place points. The team-access checks (:meth:`cuts_access`,
        :meth:`opens_access`) stay at the planning radius.
    static_memo : StaticPlaceMemo, optional
        The place rule's static verdicts kept across decisions (the policy's); default: a
        fresh one, for this Workspace only.

    Attributes
    ----------
    rule : PlaceRule
        The env's place rule on ``scene`` with ``margin``.
    """

    def __init__(self, scene: Any, margin: float, bare_fallback: bool = True,
                 static_memo: StaticPlaceMemo | None = None) -> None:
        from maner_env.planning import GridMap
        from maner_env.rules import (
            PLAN_MARGIN,
            PlaceRule,
            planning_radii,
            scene_planning_blocked,
            start_pinned,
        )

        self.scene = scene
        spec = scene.robot
        self.spec = spec
        self.cell = float(scene.cell_size)
        self.rule = PlaceRule(scene, margin)
        self.margin = self.rule.margin
        self.radius = float(spec.radius + PLAN_MARGIN)
        occ = np.asarray(scene.occupancy, dtype=bool)
        self.occ = occ
        starts = np.asarray(scene.robot_poses[:, :2], dtype=np.float64)
        m, n = scene.n_robots, scene.n_objects
        found = np.all(np.isfinite(starts), axis=1)
        self.starts_found = starts[found]
        blocked = scene_planning_blocked(scene, None, (), starts[found])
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
            if found[r] and not start_pinned(spec, float(radii[r])):
                links, comps = self._start_layer(starts[r], float(radii[r]))
                if links:
                    self.dmaps[r] = self._start_dmap(links, float(radii[r]))
            self.robot_comps.append(comps)
            self.robot_links.append(links)
        # σ's margin fallback (:func:`maner_env.rules.pick_place_goals`): when the margin walls
        # a goal off, the env plans at the bare robot radius. The same layer here, so that a
        # goal only the bare radius reaches (a target in a narrow pocket) is not refused. Its
        # distance map is only built when a pick cost needs it (:meth:`_bare_dmap`).
        self.bare_radius = (np.minimum(radii, float(spec.radius)) if bare_fallback
                            else radii.copy())
        self.bare_comps: list[set[int]] = []
        self._bare_links: list[list[int]] = []
        self._bare_dmaps: dict[int, np.ndarray] = {}
        for r in range(m):
            comps, links = set(self.robot_comps[r]), []
            if comps and self.bare_radius[r] < radii[r]:
                links, comps = self._start_layer(starts[r], float(self.bare_radius[r]))
            self.bare_comps.append(comps)
            self._bare_links.append(links)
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
                if not np.isfinite(self.pick_cost[r, o]) and self.bare_radius[r] < radii[r]:
                    region = self.pick_region(o, float(self.bare_radius[r]))
                    if region.any():
                        self.pick_cost[r, o] = float(self._bare_dmap(r)[region].min())
        self._from_object: dict[tuple[int, float], np.ndarray] = {}
        # Candidate place points: every cell centre the place rule's static part accepts (it
        # depends on the static map only, fixed for an episode: kept across decisions).
        memo = StaticPlaceMemo(1) if static_memo is None else static_memo
        self.cand_rc, self.cand, self._static_pts = memo.get(self.rule, occ)
        self.cand_clear = self.rule.robots(self.cand)
        self._cand_reach: dict[int, np.ndarray] = {}
        # Per-decision memos (the scene is fixed for the Workspace's lifetime): the place rule
        # and the reach test asked again for the same points (the suitable targets of objects
        # of one colour, for every robot), the component masks and σ's grid per place point.
        self._comp: dict[tuple[int, bool], np.ndarray] = {}
        self._ok_memo: dict[tuple[bytes, int, bool], np.ndarray] = {}
        self._reach_memo: dict[tuple[bytes, int], np.ndarray] = {}
        self._route_memo: dict[tuple[int, int, bytes], bool] = {}
        self._grid_memo: dict[bytes, tuple[Any, np.ndarray]] = {}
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

        labels, count = ndi.label(free, structure=np.ones((3, 3), dtype=bool))
        ids = {int(labels.flat[c]) for links in self.robot_links for c in links} - {0}
        if not ids or not len(rr):
            return np.zeros(len(rr), dtype=bool)
        good = np.zeros(count + 1, dtype=bool)  # a lookup table: np.isin, without the sort
        good[sorted(ids)] = True
        return np.any(ring & good[labels[rr, cc]], axis=1)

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
            from maner_env.rules import scene_planning_blocked

            blocked = scene_planning_blocked(self.scene, None, [obj], self.starts_found)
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
        # Only key points reachable now and not ignored can be lost: test just those.
        at_risk = before.copy()
        if ignore is not None:
            at_risk &= ~np.asarray(ignore, dtype=bool)
        idx = np.flatnonzero(at_risk)
        if not len(idx):
            return False
        after_free = free.copy()
        after_free[rs, cs_] &= ~disc
        after = self._key_reach(after_free, rr[idx], cc[idx], ring[idx])
        return bool((~after).any())

    def opens_access(self, obj: int) -> int:
        """How many unreachable key points become reachable once object ``obj`` is lifted."""
        if self._access is None or not len(self._access[0]) or self._access[3].all():
            return 0  # every key point is reachable already: none can be opened
        return int((self._lifted(obj)[1] & ~self._access[3]).sum())

    # -- helpers ------------------------------------------------------------------------------
    def _start_layer(self, xy: np.ndarray, radius: float) -> tuple[list[int], set[int]]:
        """A robot's start links (:meth:`_links`) at ``radius`` and the free components they
        lie in."""
        links = self._links(xy, radius)
        labels = self.base.components(radius)
        return links, {int(labels.flat[c]) for c in links} - {0}

    def _start_dmap(self, links: list[int], radius: float) -> np.ndarray:
        """Driving distance map from the start links ``links`` (non-empty) at ``radius``."""
        src = np.zeros(self.occ.shape, dtype=bool)
        src.flat[links] = True
        return self.base.distance_map(src, radius)

    def _bare_dmap(self, robot: int) -> np.ndarray:
        """The robot's distance map at the bare radius of σ's margin fallback (its planning-
        radius map where the bare layer has no start link); built on first use."""
        if robot not in self._bare_dmaps:
            links = self._bare_links[robot]
            self._bare_dmaps[robot] = (self._start_dmap(links, float(self.bare_radius[robot]))
                                       if links else self.dmaps[robot])
        return self._bare_dmaps[robot]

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
        """σ's pick region of object ``obj`` at planning radius ``radius``
        (:func:`maner_env.rules.reach_region`, cached)."""
        from maner_env.rules import reach_region

        key = (int(obj), round(float(radius), 9))
        if key not in self._regions:
            self._regions[key] = reach_region(self.base, self.spec,
                                              self.scene.object_positions[obj], radius)
        return self._regions[key]

    def _ring(self, radius: float | None = None) -> tuple[float, float]:
        # Cells closer than ``inner`` to a placed object's centre are blocked once it is placed
        # (for a robot of planning radius ``radius``, default the nominal one).
        rad = self.radius if radius is None else float(radius)
        inner = self.spec.object_radius + rad + self.cell * math.sqrt(2.0) / 2.0
        return inner, float(self.spec.reach)

    def _window(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per point the window cells (clipped) and whether each is in the reach annulus:
        ``(P, S * S)`` rows, columns and mask (row-major over the window)."""
        rows, cols, ring = self._window_axes(pts)
        p, s = rows.shape
        rr = np.broadcast_to(rows[:, :, None], (p, s, s)).reshape(p, s * s)
        cc = np.broadcast_to(cols[:, None, :], (p, s, s)).reshape(p, s * s)
        return rr, cc, ring.reshape(p, s * s)

    def _window_axes(self, pts: np.ndarray, radius: float | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`_window` unflattened: ``(P, S)`` clipped rows and columns and the ``(P, S,
        S)`` annulus mask (``[p, i, j]``: row ``i``, column ``j``). Row and column offsets are
        separable, so the per-axis values are computed on ``(P, S)`` and only combined by
        broadcasting (the same values as on full ``(P, S * S)`` grids). ``radius``: the
        planning radius of the annulus's inner bound (:meth:`_ring`)."""
        inner, outer = self._ring(radius)
        span = int(math.ceil(outer / self.cell)) + 1
        off = np.arange(-span, span + 1)
        h, w = self.occ.shape
        rows = np.floor(pts[:, 1] / self.cell).astype(np.int64)[:, None] + off[None]  # (P, S)
        cols = np.floor(pts[:, 0] / self.cell).astype(np.int64)[:, None] + off[None]
        dy = (rows + 0.5) * self.cell - pts[:, 1:]
        dx = (cols + 0.5) * self.cell - pts[:, :1]
        ring = _annulus(dx, dy, inner, outer)  # (P, S_rows, S_cols)
        ring &= ((rows >= 0) & (rows < h))[:, :, None] & ((cols >= 0) & (cols < w))[:, None, :]
        return np.clip(rows, 0, h - 1), np.clip(cols, 0, w - 1), ring

    def _layers(self, robot: int) -> list[tuple[float, bool]]:
        """``(radius, bare)`` of the robot's reach layers: its planning radius, then the bare
        robot radius of σ's margin fallback where that is smaller."""
        out = [(float(self.robot_radius[robot]), False)]
        if self.bare_radius[robot] < self.robot_radius[robot]:
            out.append((float(self.bare_radius[robot]), True))
        return out

    def _comp_mask(self, robot: int, bare: bool = False) -> np.ndarray:
        """``(H, W)`` bool: the free cells of the robot's components at its planning radius
        (``bare``: at the bare radius of σ's margin fallback) (cached, read-only)."""
        key = (int(robot), bool(bare))
        if key not in self._comp:
            rad = self.bare_radius[robot] if bare else self.robot_radius[robot]
            ids = self.bare_comps[robot] if bare else self.robot_comps[robot]
            labels = self.base.components(float(rad))
            comp = np.isin(labels, list(ids))
            comp.setflags(write=False)
            self._comp[key] = comp
        return self._comp[key]

    def _reachable(self, pts: np.ndarray, robot: int) -> np.ndarray:
        """Whether a free cell of the robot's component lies in the reach annulus of each point,
        at its planning radius or, as σ falls back to it, the bare robot radius (memoised per
        points and robot)."""
        if not len(pts) or not self.robot_comps[robot]:
            return np.zeros(len(pts), dtype=bool)
        key = (pts.tobytes(), int(robot))
        out = self._reach_memo.get(key)
        if out is None:
            out = np.zeros(len(pts), dtype=bool)
            for rad, bare in self._layers(robot):
                todo = np.flatnonzero(~out)
                if not len(todo):
                    break
                comp = self._comp_mask(robot, bare)
                rows, cols, ring = self._window_axes(pts[todo], rad if bare else None)
                out[todo] = np.any(ring & comp[rows[:, :, None], cols[:, None, :]], axis=(1, 2))
            out.setflags(write=False)
            self._reach_memo[key] = out
        return out.copy()

    def _cand_reachable(self, robot: int) -> np.ndarray:
        """:meth:`_reachable` at every candidate cell centre, by one convolution per reach
        layer (cached)."""
        import cv2

        if robot not in self._cand_reach:
            hit = np.zeros(len(self.cand), dtype=bool)
            if self.robot_comps[robot]:
                for rad, bare in self._layers(robot):
                    inner, outer = self._ring(rad if bare else None)
                    span = int(math.ceil(outer / self.cell)) + 1
                    off = np.arange(-span, span + 1) * self.cell
                    dist = np.hypot(off[:, None], off[None, :])
                    kernel = ((dist >= inner) & (dist <= outer)).astype(np.float32)
                    comp = self._comp_mask(robot, bare).astype(np.float32)
                    hits = cv2.filter2D(comp, -1, kernel, borderType=cv2.BORDER_CONSTANT)
                    hit |= hits[self.cand_rc] > 0.5
            self._cand_reach[robot] = hit
        return self._cand_reach[robot]

    # -- place rule ---------------------------------------------------------------------------
    def candidates(self, robot: int, obj: int) -> np.ndarray:
        """Valid place points (cell centres) for ``robot`` carrying object ``obj``: ``(K, 2)``
        (:attr:`rule` with robots, and a free cell of the robot's component within reach)."""
        if not self.robot_comps[robot]:
            return np.zeros((0, 2))
        ok = self.cand_clear & self._cand_reachable(robot)
        ok[ok] = self.rule.objects(self.cand[ok], obj)
        return self.cand[ok]

    def candidate_chunks(self, robot: int, obj: int, size: int = 256) -> Any:
        """:meth:`candidates` in order, in chunks of at most ``size`` points (a generator), so
        a caller that only needs to know whether a point passes its own filters can stop at
        the first chunk that holds one. The concatenated chunks equal :meth:`candidates`
        (the place rule's verdict on a point does not depend on the points it is tested
        with)."""
        if not self.robot_comps[robot]:
            return
        pool = self.cand[self.cand_clear & self._cand_reachable(robot)]
        for i in range(0, len(pool), size):
            chunk = pool[i:i + size]
            yield chunk[self.rule.objects(chunk, obj)]

    def valid_points(self, pts: np.ndarray, robot: int, obj: int,
                     check_robots: bool = True) -> np.ndarray:
        """The same test at arbitrary points ``(K, 2)`` (e.g. targets): ``(K,)`` bool
        (``check_robots=False`` ignores the robots' current discs: they may move away)."""
        pts = np.ascontiguousarray(pts, dtype=np.float64).reshape(-1, 2)
        if not len(pts) or not self.robot_comps[robot]:
            return np.zeros(len(pts), dtype=bool)
        # The place rule does not depend on the robot: asked once per (points, object).
        key = (pts.tobytes(), int(obj), bool(check_robots))
        ok = self._ok_memo.get(key)
        if ok is None:
            # PlaceRule.ok's conjunction, with its static part (the static map only: the same
            # targets are asked every decision) memoised per static map.
            ok = self._static_ok(pts) & self.rule.objects(pts, obj) & self.rule.claims(pts)
            if check_robots:
                ok &= self.rule.robots(pts)
            ok.setflags(write=False)
            self._ok_memo[key] = ok
        return ok & self._reachable(pts, robot)

    def _static_ok(self, pts: np.ndarray) -> np.ndarray:
        """:meth:`PlaceRule.static` of ``pts`` (contiguous ``(K, 2)``), memoised per static map
        across decisions (a copy)."""
        key = pts.tobytes()
        out = self._static_pts.get(key)
        if out is None:
            out = self.rule.static(pts)
            out.setflags(write=False)
            if len(self._static_pts) >= _STATIC_POINTS_SIZE:
                self._static_pts.clear()
            self._static_pts[key] = out
        return out.copy()

    def keeps_route(self, robot: int, obj: int, place: np.ndarray) -> bool:
        """Whether, with ``place`` accepted, σ's goals of this pick-place stay connected to the
        robot's start (:mod:`maner_env.rules`: σ blocks the place footprint for the whole
        plan, so a place point in the robot's own corridor walls it off).

        :func:`goals_for` on σ's grid of the place point (:meth:`place_grid`); memoised per
        (robot, object, place point)."""
        p = np.ascontiguousarray(place, dtype=np.float64).reshape(2)
        key = (int(robot), int(obj), p.tobytes())
        if key not in self._route_memo:
            grid, radii = self.place_grid(p)
            self._route_memo[key] = goals_for(self.scene, p.reshape(1, 2), robot, obj, p,
                                              grid, radii.copy()) is not None
        return self._route_memo[key]

    def place_grid(self, place: np.ndarray) -> tuple[Any, np.ndarray]:
        """σ's grid and radii with one accepted place point: the values of
        :func:`sigma_grid` ``(scene, robot starts, place)`` (tested), cheaper.

        The blocked cells and radii are the env's (:func:`maner_env.rules.
        scene_planning_blocked`, :func:`~maner_env.rules.planning_radii`); the place footprint
        only adds blocked cells, so the grid's free masks are the base grid's except near the
        footprint, where they are recomputed on a window (:class:`_SplicedGrid`) instead of
        one distance transform of the whole grid per point. Memoised per point."""
        from maner_env.rules import planning_radii, scene_planning_blocked

        p = np.ascontiguousarray(place, dtype=np.float64).reshape(1, 2)
        key = p.tobytes()
        if key in self._grid_memo:
            return self._grid_memo[key]
        starts = np.asarray(self.scene.robot_poses[:, :2], dtype=np.float64)
        if len(self.starts_found) != len(starts):  # the base grid was built without them
            out = sigma_grid(self.scene, starts, p)
        else:
            blocked = scene_planning_blocked(self.scene, p, (), starts)
            radii = planning_radii(blocked, self.cell, self.spec, starts)
            added = blocked & ~self.base.blocked
            if not added.any():
                out = (self.base, radii)
            elif (self.base.blocked & ~blocked).any():  # not a superset: build it plainly
                out = (GridMap(blocked, self.cell), radii)
            else:
                rows, cols = np.nonzero(added)
                box = (int(rows.min()), int(rows.max()) + 1, int(cols.min()), int(cols.max()) + 1)
                out = (_SplicedGrid(blocked, self.cell, self.base, box), radii)
        self._grid_memo[key] = out
        return out

    def place_cost(self, robot: int, obj: int, pts: np.ndarray) -> np.ndarray:
        """Driving distance from the pick region of ``obj`` to the nearest free cell within reach
        of each point (``inf`` where none), at ``robot``'s planning radius, or at the bare
        radius of σ's margin fallback where the planning radius reaches no such cell."""
        pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
        if not len(pts):
            return np.zeros(0)
        out = np.full(len(pts), np.inf)
        for radius, bare in self._layers(robot):
            todo = np.flatnonzero(~np.isfinite(out))
            if not len(todo):
                break
            key = (int(obj), round(radius, 9))
            if key not in self._from_object:
                region = self.pick_region(obj, radius)
                self._from_object[key] = (self.base.distance_map(region, radius)
                                          if region.any() else np.full(self.occ.shape, np.inf))
            dmap = self._from_object[key]
            rows, cols, ring = self._window_axes(pts[todo], radius if bare else None)
            out[todo] = np.where(ring, dmap[rows[:, :, None], cols[:, None, :]],
                                 np.inf).min(axis=(1, 2))
        return out


#: Relative band around ``inner**2`` and ``outer**2`` in which :func:`_annulus` asks
#: ``np.hypot`` (the squared distance's rounding error is ~1e-16 relative).
_ANNULUS_BAND = 1e-9


def _annulus(dx: np.ndarray, dy: np.ndarray, inner: float, outer: float) -> np.ndarray:
    """``(P, S, S)`` bool ``inner <= hypot(dx[p, j], dy[p, i]) <= outer`` for ``(P, S)`` axis
    offsets, bitwise: decided on the squared distance where it is more than
    :data:`_ANNULUS_BAND` (relative) from either bound, and by ``np.hypot`` itself on the few
    cells inside the band (``np.hypot`` on every cell costs ~7x more)."""
    i2, o2 = inner * inner, outer * outer
    lo, hi = 1.0 - _ANNULUS_BAND, 1.0 + _ANNULUS_BAND
    d2 = (dx * dx)[:, None, :] + (dy * dy)[:, :, None]
    ring = (d2 > i2 * hi) & (d2 < o2 * lo)
    near = ((d2 >= i2 * lo) & (d2 <= i2 * hi)) | ((d2 >= o2 * lo) & (d2 <= o2 * hi))
    if near.any():
        p, i, j = np.nonzero(near)
        d = np.hypot(dx[p, j], dy[p, i])
        ring[p, i, j] = (d >= inner) & (d <= outer)
    return ring


#: Point sets whose :meth:`PlaceRule.static` verdict one static map keeps (then starts over).
_STATIC_POINTS_SIZE = 4096


class StaticPlaceMemo:
    """What the place rule's static part decides on one static map, kept across decisions.

    The static part (:attr:`PlaceRule.static_cells`, :meth:`PlaceRule.static`) reads only the
    occupancy, the cell size, the object radius and the margin, which are fixed for an
    episode; a policy holds one memo and hands it to each decision's :class:`Workspace`
    (``static_memo``). At most ``size`` static maps are kept (the oldest is dropped).

    Parameters
    ----------
    size : int
        Static maps kept.
    """

    def __init__(self, size: int = 8) -> None:
        self.size = int(size)
        self._maps: dict[tuple[Any, ...], tuple[tuple[np.ndarray, np.ndarray], np.ndarray,
                                                dict[bytes, np.ndarray]]] = {}

    def get(self, rule: Any, occ: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray],
                                                      np.ndarray, dict[bytes, np.ndarray]]:
        """``((rows, cols), centres, static verdicts)`` of the static map of ``rule`` and
        ``occ``: the cells :attr:`PlaceRule.static_cells` accepts, their centres (read-only)
        and the memo of :meth:`PlaceRule.static` per point set."""
        scene = rule.scene
        key = (occ.shape, occ.tobytes(), float(scene.cell_size),
               float(scene.robot.object_radius), float(rule.margin))
        hit = self._maps.get(key)
        if hit is None:
            rows, cols = np.nonzero(rule.static_cells)
            cs = float(scene.cell_size)
            centres = np.column_stack([(cols + 0.5) * cs, (rows + 0.5) * cs])
            for a in (rows, cols, centres):
                a.setflags(write=False)
            hit = ((rows, cols), centres, {})
            if len(self._maps) >= self.size:
                self._maps.pop(next(iter(self._maps)))
            self._maps[key] = hit
        return hit


class _SplicedGrid(GridMap):
    """A :class:`~maner_env.planning.GridMap` of ``base.blocked`` plus blocked cells inside
    ``box`` ``(r0, r1, c0, c1)``, whose free masks are ``base``'s except near the box.

    A cell's free status at radius ``r`` depends only on the blocked squares within ``r`` of
    its centre, so only cells within ``ceil(r / cell) + 1`` cells of the box can change; they
    are recomputed by the grid's own inflation on a window padded by more than ``r`` (its
    border then cannot matter). Everything that reads free space (components, reach regions,
    graphs, distance maps) goes through :meth:`free_mask`.
    """

    def __init__(self, blocked: np.ndarray, cell_size: float, base: GridMap,
                 box: tuple[int, int, int, int]) -> None:
        super().__init__(blocked, cell_size)
        self._base_grid = base
        self._box = box

    def free_mask(self, radius: float) -> np.ndarray:
        """The base grid's free mask at ``radius``, recomputed near the box (cached)."""
        r = float(radius)
        if not (math.isfinite(r) and r > 0):
            return super().free_mask(radius)  # the grid's own error
        return self.cached("maner_agents.workspace.spliced_free", r, self._splice)

    def inflated(self, radius: float) -> np.ndarray:
        """``~free_mask(radius)`` (cached)."""
        r = float(radius)
        if not (math.isfinite(r) and r > 0):
            return super().inflated(radius)
        return self.cached("maner_agents.workspace.spliced_inflated", r,
                           lambda q: _readonly(~self.free_mask(q)))

    def _splice(self, r: float) -> np.ndarray:
        h, w = self.shape
        cs = self.cell_size
        a0, a1, b0, b1 = self._box
        span = int(math.ceil(r / cs)) + 1
        pad = int(math.ceil(r / cs)) + 2
        ra0, ra1 = max(a0 - span, 0), min(a1 + span, h)
        rb0, rb1 = max(b0 - span, 0), min(b1 + span, w)
        wa0, wa1 = max(ra0 - pad, 0), min(ra1 + pad, h)
        wb0, wb1 = max(rb0 - pad, 0), min(rb1 + pad, w)
        local = GridMap(self.blocked[wa0:wa1, wb0:wb1], cs).free_mask(r)
        out = np.array(self._base_grid.free_mask(r), copy=True)
        out[ra0:ra1, rb0:rb1] = local[ra0 - wa0:ra1 - wa0, rb0 - wb0:rb1 - wb0]
        return _readonly(out)


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def sigma_grid(scene: Any, starts: np.ndarray, places: np.ndarray) -> tuple[Any, np.ndarray]:
    """σ's macro-step grid and radii for given place points
    (:func:`maner_env.rules.scene_planning_grid`, the env's own, on the perceived scene)."""
    from maner_env.rules import scene_planning_grid

    return scene_planning_grid(scene, places.reshape(-1, 2), (), starts)


def goals_for(scene: Any, places: np.ndarray, robot: int, obj: int, place: np.ndarray,
              grid: Any = None, radii: np.ndarray | None = None) -> Any:
    """σ's goals of ``robot`` moving ``obj`` to ``place`` (:func:`maner_env.rules.
    pick_place_goals`), or ``None`` when the robot cannot be planned (start pinned, a region
    empty or not connected to its start)."""
    from maner_env.rules import connected, pick_place_goals, start_pinned

    starts = scene.robot_poses[:, :2]
    if grid is None or radii is None:
        grid, radii = sigma_grid(scene, starts, places)
    spec = scene.robot
    if start_pinned(spec, float(radii[robot])):
        return None
    goals = pick_place_goals(grid, spec, starts[robot], scene.object_positions[obj], place,
                             float(radii[robot]))
    if not goals.feasible or not connected(grid, goals.radius, starts[robot], goals.regions):
        return None
    return goals
