"""Reference policies for the harness: a PRIVILEGED scripted oracle and a null (wait) policy.

:class:`OraclePolicy` reads the ground-truth :class:`~maner_env.scene.Scene` (it declares
``requires_privileged_scene = True``, so the benchmark hands it ``env.unwrapped.scene``) — it is
an upper reference for what perception-free planning on top of the env's planner achieves, not
a fair competitor. Each macro-step it

1. matches objects to same-coloured targets (:func:`maner_env.matching.match_targets`);
2. assigns robots to (misplaced object, free unsatisfied target) pairs by a Hungarian
   assignment on ``|robot - object| + |object - target|`` restricted to pairs the robot can
   reach (same free-space component), at most one robot per object and per target;
3. sends a robot with nothing direct to do to clear a *blocker* — a misplaced object lying on
   an unsatisfied target — to the nearest free parking spot away from every target;
4. avoids repeating a pick-place that made no progress last time (the env's planner may have
   found no path): such pairs get a cost penalty, with seeded random tie-breaking.

:class:`WaitPolicy` makes every robot wait (a null policy to test the harness).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from maner_agents.policy import BasePolicy

__all__ = ["OraclePolicy", "WaitPolicy"]


class WaitPolicy(BasePolicy):
    """Every robot waits, every step."""

    name = "wait"

    def act(self, observations: dict[str, Any]) -> dict[str, Any]:
        """A wait action for each agent."""
        from maner_env.actions import wait_action

        return {agent: wait_action() for agent in observations}


class OraclePolicy(BasePolicy):
    """Privileged scripted pick-and-place oracle (see the module docstring).

    Parameters
    ----------
    tolerance : float, optional
        Placement tolerance in metres (default: the env's ``success_tol`` from the reset infos,
        else 0.1).
    park_clearance : float
        Smallest distance in metres between a parking spot and any target or object.
    retry_penalty : float
        Cost (metres) added to a pick-place pair that made no progress last time it was tried.
    """

    name = "oracle"
    requires_privileged_scene = True

    def __init__(self, tolerance: float | None = None, park_clearance: float = 0.3,
                 retry_penalty: float = 5.0) -> None:
        super().__init__()
        if tolerance is not None and not (tolerance >= 0):
            raise ValueError(f"tolerance must be >= 0 metres, got {tolerance!r}")
        if not (park_clearance >= 0):
            raise ValueError(f"park_clearance must be >= 0 metres, got {park_clearance!r}")
        if not (retry_penalty >= 0):
            raise ValueError(f"retry_penalty must be >= 0, got {retry_penalty!r}")
        self.tolerance = tolerance
        self.park_clearance = float(park_clearance)
        self.retry_penalty = float(retry_penalty)
        self._scene: Any = None
        self._rng = np.random.default_rng()
        self._last: dict[int, tuple[int, np.ndarray]] = {}
        self._stuck: dict[tuple[int, int], int] = {}

    def reset(self, infos: dict[str, dict[str, Any]], seed: int | None = None) -> None:
        """Start an episode: seed the tie-breaking generator, read the tolerance."""
        super().reset(infos, seed)
        self._rng = np.random.default_rng(seed)
        self._last = {}
        self._stuck = {}
        self._scene = None
        if self.tolerance is None:
            tol = None
            for info in infos.values():
                cfg = info.get("config") if isinstance(info, dict) else None
                if isinstance(cfg, dict):
                    tol = cfg.get("success_tol")
                elif cfg is not None:
                    tol = getattr(cfg, "success_tol", None)
                if tol is not None:
                    break
            self._tol = float(tol) if tol is not None else 0.1
        else:
            self._tol = float(self.tolerance)

    def set_scene(self, scene: Any) -> None:
        """Receive the current ground-truth scene."""
        self._scene = scene

    # ------------------------------------------------------------------ planning helpers
    @staticmethod
    def _planning_grid(scene: Any) -> tuple[Any, float]:
        """The grid the env's planner sees now before any place point is added (static map
        plus floor-object footprints, :func:`maner_env.rules.planning_grid`) and the nominal
        planning radius (see :mod:`maner_env.parallel`, macro-step semantics 4)."""
        from maner_env.rules import PLAN_MARGIN, planning_grid

        grid, _ = planning_grid(scene.occupancy, scene.cell_size, scene.robot,
                                np.asarray(scene.object_positions), None,
                                np.asarray(scene.robot_poses)[:, :2])
        return grid, float(scene.robot.radius) + float(PLAN_MARGIN)

    def _comp_distance(self, grid: Any, comp: np.ndarray, label: int, key: Any) -> np.ndarray:
        """Distance (m) from every cell to the nearest free cell of component ``label``."""
        from scipy.ndimage import distance_transform_edt

        if key not in self._edt_cache:
            self._edt_cache[key] = distance_transform_edt(comp != label) * float(grid.cell_size)
        return self._edt_cache[key]

    def _reachable(self, grid: Any, comp: np.ndarray, label: int, points: np.ndarray,
                   reach: float, key: Any = None) -> np.ndarray:
        """Whether a free cell of component ``label`` lies within ``reach`` of each point."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if label <= 0 or len(points) == 0:
            return np.zeros(len(points), dtype=bool)
        dist = self._comp_distance(grid, comp, label, label if key is None else key)
        pts = np.clip(np.asarray(points, dtype=np.float64).reshape(-1, 2), 0.0,
                      np.array(grid.extent) - 1e-9)
        cells = grid.point_to_cell(pts)
        # the reach test of the env uses cell centres: allow for half a cell diagonal
        slack = float(grid.cell_size) * 0.7072
        return dist[cells[:, 0], cells[:, 1]] <= reach - slack

    def _robot_label(self, grid: Any, comp: np.ndarray, xy: np.ndarray,
                     key: str = "nearest") -> int:
        """Component of the robot's cell (the nearest free cell's if the robot's is blocked)."""
        from scipy.ndimage import distance_transform_edt

        cell = grid.point_to_cell(np.clip(xy, 0.0, np.array(grid.extent) - 1e-9))[0]
        label = int(comp[cell[0], cell[1]])
        if label > 0:
            return label
        if key not in self._edt_cache:
            _, idx = distance_transform_edt(comp == 0, return_indices=True)
            self._edt_cache[key] = idx
        idx = self._edt_cache[key]
        return int(comp[idx[0][cell[0], cell[1]], idx[1][cell[0], cell[1]]])

    def _parking_spots(self, scene: Any, grid: Any, comp: np.ndarray, label: int,
                       reach: float) -> np.ndarray:
        """Free points away from every target, object and robot, reachable in ``label``."""
        static = scene.static_grid()
        free = static.free_mask(float(scene.robot.object_radius) + 0.02)
        rows, cols = np.nonzero(free)
        pts = np.stack([static.cell_centers_x[cols], static.cell_centers_y[rows]], axis=1)
        pts = pts[:: max(1, len(pts) // 3000)]
        others = np.concatenate([scene.target_positions, scene.object_positions,
                                 scene.robot_poses[:, :2]], axis=0)
        if len(others) and len(pts):
            d = np.linalg.norm(pts[:, None, :] - others[None, :, :], axis=-1).min(axis=1)
            pts = pts[d >= self.park_clearance]
        return pts[self._reachable(grid, comp, label, pts, reach)] if len(pts) else pts

    # ------------------------------------------------------------------ act
    def act(self, observations: dict[str, Any]) -> dict[str, Any]:
        """One pick-place (or wait) per robot from the ground truth."""
        from scipy.optimize import linear_sum_assignment

        from maner_env.actions import pick_place_action, wait_action
        from maner_env.camera import Camera
        from maner_env.matching import match_targets

        scene = self._scene
        if scene is None:
            raise RuntimeError("OraclePolicy.act called before set_scene (it is privileged)")
        agents = list(observations)
        image_size = int(np.asarray(observations[agents[0]]["current"]).shape[0])
        camera = Camera.for_arena(float(scene.arena_size), image_size)
        grid, radius = self._planning_grid(scene)
        reach = float(scene.robot.reach)
        comp = grid.components(radius)
        self._edt_cache: dict[Any, Any] = {}
        obj_p = np.asarray(scene.object_positions, dtype=np.float64)
        tgt_p = np.asarray(scene.target_positions, dtype=np.float64)
        obj_c = np.asarray(scene.object_colors)
        tgt_c = np.asarray(scene.target_colors)
        robots = np.asarray(scene.robot_poses, dtype=np.float64)[:, :2]
        self._update_progress(obj_p)

        match = match_targets(scene, tolerance=self._tol)
        misplaced = np.flatnonzero(match.object_target < 0)
        open_t = np.flatnonzero(match.target_object < 0)
        from maner_env.rules import object_clearance

        block_r = object_clearance(scene.robot, 0.01)  # an object lying on a target
        d_ot = np.linalg.norm(obj_p[:, None, :] - tgt_p[None, :, :], axis=-1)
        on_open = d_ot[np.ix_(misplaced, open_t)] < block_r
        free_t = open_t[~on_open.any(axis=0)] if misplaced.size else open_t
        blockers = misplaced[on_open.any(axis=1)] if misplaced.size else misplaced
        m = len(agents)
        labels = [self._robot_label(grid, comp, robots[i]) for i in range(m)]

        big = 1e6
        actions: dict[str, Any] = {a: wait_action() for a in agents}
        busy: set[int] = set()
        assigned: set[int] = set()
        directly_movable: set[int] = set()
        pairs = [(int(o), int(t)) for o in misplaced for t in free_t if obj_c[o] == tgt_c[t]]
        pair_ok = np.zeros(len(pairs), dtype=bool)
        if pairs:
            po = np.array([p[0] for p in pairs])
            pt = np.array([p[1] for p in pairs])
            cost = np.full((m, len(pairs)), big)
            for i in range(m):
                ok = (self._reachable(grid, comp, labels[i], obj_p[po], reach)
                      & self._reachable(grid, comp, labels[i], tgt_p[pt], reach))
                stuck = np.array([self._stuck.get((i, o), 0) for o in po])
                c = (np.linalg.norm(obj_p[po] - robots[i], axis=1) + d_ot[po, pt]
                     + self.retry_penalty * stuck + self._rng.uniform(0.0, 1e-3, size=len(po)))
                cost[i] = np.where(ok & (stuck < 3), c, big)
                directly_movable.update(int(o) for o in po[ok])
                pair_ok |= ok
            rows, cols = linear_sum_assignment(cost)
            used_t: set[int] = set()
            for i, j in zip(rows, cols, strict=True):
                o, t = int(po[j]), int(pt[j])
                if cost[i, j] >= big or o in busy or t in used_t:
                    continue
                busy.add(o)
                used_t.add(t)
                assigned.add(int(i))
                actions[agents[i]] = pick_place_action(camera.world_to_pixel(obj_p[o]),
                                                       camera.world_to_pixel(tgt_p[t]))
                self._last[int(i)] = (o, obj_p[o].copy())
        # Robots without a direct move relocate a blocker (an object on an open target) or an
        # object nobody can take to its target now, to a parking spot towards its targets.
        # Only objects whose target is reachable once clutter moves (static map) are worth it.
        static = scene.static_grid()
        static_comp = static.components(radius)
        # Free targets nobody can reach now are walled off by clutter: objects near them move.
        reached_t = {int(t) for (o, t), ok in zip(pairs, pair_ok, strict=True) if ok}
        walled = [int(t) for t in free_t if int(t) not in reached_t]
        near_walled = set()
        if walled:
            d_w = np.linalg.norm(obj_p[misplaced, None, :] - tgt_p[None, walled, :], axis=-1)
            near_walled = {int(o) for o in misplaced[(d_w < 2.0 * reach).any(axis=1)]}
        relocatable = [int(o) for o in blockers] + sorted(
            o for o in near_walled if o not in directly_movable and o not in set(blockers))
        for i in range(m):
            if i in assigned:
                continue
            s_label = self._robot_label(static, static_comp, robots[i], key="static_nearest")
            useful = [o for o in relocatable if o in blockers or bool(np.any(self._reachable(
                static, static_comp, s_label, tgt_p[open_t[tgt_c[open_t] == obj_c[o]]], reach,
                key=("static", s_label))))]
            cand = [o for o in useful if o not in busy]
            if not cand:
                break
            ok = self._reachable(grid, comp, labels[i], obj_p[cand], reach)
            if not ok.any():
                continue
            stuck = np.array([self._stuck.get((i, o), 0) for o in cand])
            c = (np.linalg.norm(obj_p[cand] - robots[i], axis=1) + self.retry_penalty * stuck
                 + self._rng.uniform(0.0, 1e-3, size=len(cand)))
            c = np.where(ok, c, np.inf)
            o = cand[int(np.argmin(c))]
            spots = self._parking_spots(scene, grid, comp, labels[i], reach)
            if len(spots) == 0:
                continue
            same = open_t[tgt_c[open_t] == obj_c[o]]
            toward = (np.linalg.norm(spots[:, None, :] - tgt_p[None, same, :], axis=-1).min(axis=1)
                      if same.size else 0.0)
            score = np.linalg.norm(spots - obj_p[o], axis=1) + toward
            score = score + self._rng.uniform(0.0, 0.5 * self.park_clearance, size=len(spots)) * (
                self._stuck.get((i, o), 0) > 0)
            spot = spots[int(np.argmin(score))]
            busy.add(o)
            assigned.add(i)
            actions[agents[i]] = pick_place_action(camera.world_to_pixel(obj_p[o]),
                                                   camera.world_to_pixel(spot))
            self._last[i] = (o, obj_p[o].copy())
        limit = float(image_size)
        for act in actions.values():
            for key in ("pick", "place"):
                act[key] = np.clip(act[key], 0.0, limit).astype(np.float32)
        return actions

    def _update_progress(self, obj_p: np.ndarray) -> None:
        """Penalise (robot, object) pairs whose last pick-place did not move the object."""
        for i, (o, before) in self._last.items():
            if o < len(obj_p) and np.linalg.norm(obj_p[o] - before) < 1e-3:
                self._stuck[(i, o)] = self._stuck.get((i, o), 0) + 1
        self._last = {}
