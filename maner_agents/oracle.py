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
    def _reachable(self, grid: Any, comp: np.ndarray, label: int, points: np.ndarray,
                   reach: float, radius: float) -> np.ndarray:
        """Whether some free cell of component ``label`` lies within ``reach`` of each point."""
        from scipy.ndimage import distance_transform_edt

        key = int(label)
        cache = self._edt_cache
        if key not in cache:
            cache[key] = distance_transform_edt(comp != key) * float(grid.cell_size)
        dist = cache[key]
        cells = grid.point_to_cell(np.clip(points, 0.0, np.array(grid.extent) - 1e-9))
        cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        # point_to_cell returns (row, col); a cell centre may be half a diagonal off the point.
        slack = float(grid.cell_size) * 0.7072
        return dist[cells[:, 0], cells[:, 1]] <= reach - slack

    def _parking_spots(self, scene: Any, grid: Any, comp: np.ndarray, label: int,
                       radius: float, reach: float) -> np.ndarray:
        """Candidate free points far from targets and objects, reachable in ``label``."""
        free = grid.free_mask(float(scene.robot.object_radius) + 0.02)
        rows, cols = np.nonzero(free)
        pts = np.stack([grid.cell_centers_x[cols], grid.cell_centers_y[rows]], axis=1)
        step = max(1, len(pts) // 4000)
        pts = pts[::step]
        others = np.concatenate([scene.target_positions, scene.object_positions,
                                 scene.robot_poses[:, :2]], axis=0)
        if len(others):
            d = np.linalg.norm(pts[:, None, :] - others[None, :, :], axis=-1).min(axis=1)
            pts = pts[d >= self.park_clearance]
        if len(pts) == 0:
            return pts
        return pts[self._reachable(grid, comp, label, pts, reach, radius)]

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
        grid = scene.static_grid()
        radius, reach = float(scene.robot.radius), float(scene.robot.reach)
        comp = grid.components(radius)
        self._edt_cache: dict[int, np.ndarray] = {}
        obj_p = np.asarray(scene.object_positions, dtype=np.float64)
        tgt_p = np.asarray(scene.target_positions, dtype=np.float64)
        obj_c = np.asarray(scene.object_colors)
        tgt_c = np.asarray(scene.target_colors)
        robots = np.asarray(scene.robot_poses, dtype=np.float64)[:, :2]
        self._update_progress(obj_p)

        match = match_targets(scene, tolerance=self._tol)
        misplaced = np.flatnonzero(match.object_target < 0)
        open_t = np.flatnonzero(match.target_object < 0)
        blocker_r = 2.0 * float(scene.robot.object_radius) + 0.01
        d_ot = np.linalg.norm(obj_p[:, None, :] - tgt_p[None, :, :], axis=-1)
        occupied = (d_ot[misplaced][:, open_t] < blocker_r).any(axis=0) if misplaced.size else \
            np.zeros(open_t.size, bool)
        free_t = open_t[~occupied]
        blockers = misplaced[(d_ot[misplaced][:, open_t] < blocker_r).any(axis=1)] \
            if misplaced.size and open_t.size else np.zeros(0, np.int64)

        labels = []
        for r in robots:
            cell = np.asarray(grid.point_to_cell(np.clip(r, 0, np.array(grid.extent) - 1e-9)))
            labels.append(int(comp[int(cell.reshape(-1)[0]), int(cell.reshape(-1)[1])]))

        m = len(agents)
        big = 1e6
        actions: dict[str, Any] = {a: wait_action() for a in agents}
        busy_objects: set[int] = set()
        assigned: set[int] = set()
        # (2) direct moves: robots x (object, free target) pairs.
        pairs = [(o, t) for o in misplaced for t in free_t if obj_c[o] == tgt_c[t]]
        if pairs:
            po = np.array([p[0] for p in pairs])
            pt = np.array([p[1] for p in pairs])
            cost = np.full((m, len(pairs)), big)
            for i in range(min(m, len(robots))):
                if labels[i] == 0:
                    continue
                ok = (self._reachable(grid, comp, labels[i], obj_p[po], reach, radius)
                      & self._reachable(grid, comp, labels[i], tgt_p[pt], reach, radius))
                c = (np.linalg.norm(obj_p[po] - robots[i], axis=1) + d_ot[po, pt]
                     + self.retry_penalty * np.array([self._stuck.get((i, int(o)), 0)
                                                      for o in po]))
                c += self._rng.uniform(0.0, 1e-3, size=c.shape)
                cost[i] = np.where(ok, c, big)
            rows, cols = linear_sum_assignment(cost)
            used_t: set[int] = set()
            for i, j in zip(rows, cols, strict=True):
                o, t = int(po[j]), int(pt[j])
                if cost[i, j] >= big or o in busy_objects or t in used_t:
                    continue
                busy_objects.add(o)
                used_t.add(t)
                assigned.add(int(i))
                actions[agents[i]] = pick_place_action(camera.world_to_pixel(obj_p[o]),
                                                       camera.world_to_pixel(tgt_p[t]))
                self._last[int(i)] = (o, obj_p[o].copy())
        # (3) clear blockers with the remaining robots.
        for i in range(m):
            if i in assigned or labels[i] == 0:
                continue
            cand = [int(o) for o in blockers if int(o) not in busy_objects]
            if not cand:
                break
            cand_p = obj_p[cand]
            ok = self._reachable(grid, comp, labels[i], cand_p, reach, radius)
            if not ok.any():
                continue
            c = np.linalg.norm(cand_p - robots[i], axis=1) + self.retry_penalty * np.array(
                [self._stuck.get((i, o), 0) for o in cand])
            c = np.where(ok, c + self._rng.uniform(0, 1e-3, size=c.shape), np.inf)
            o = cand[int(np.argmin(c))]
            spots = self._parking_spots(scene, grid, comp, labels[i], radius, reach)
            if len(spots) == 0:
                continue
            spot = spots[int(np.argmin(np.linalg.norm(spots - obj_p[o], axis=1)))]
            busy_objects.add(o)
            assigned.add(i)
            actions[agents[i]] = pick_place_action(camera.world_to_pixel(obj_p[o]),
                                                   camera.world_to_pixel(spot))
            self._last[i] = (o, obj_p[o].copy())
        limit = float(image_size)
        for a, act in actions.items():
            for key in ("pick", "place"):
                act[key] = np.clip(act[key], 0.0, limit).astype(np.float32)
            actions[a] = act
        return actions

    def _update_progress(self, obj_p: np.ndarray) -> None:
        """Penalise (robot, object) pairs whose last pick-place did not move the object."""
        for i, (o, before) in self._last.items():
            if o < len(obj_p) and np.linalg.norm(obj_p[o] - before) < 1e-3:
                self._stuck[(i, o)] = self._stuck.get((i, o), 0) + 1
        self._last = {}
