"""Algorithm 1, lines 12-24: region proposal (where each picked object may go).

One batched call each of Φ_feas (``B_t`` + ``M_f``) and Φ_qual (``Z_t``, ``Z_T``, ``M_seg``) for
the (robot, object) pairs (:mod:`.heatmaps`) gives ``Q_place = w_f Q_feas + w_q Q_qual``. The
filtered set is ``S = {(u, v) in V_r : Q_place(u, v) > alpha * max_{V_r} Q_place}``, padded with
the next-best patches of ``V_r`` when fewer than ``k`` pass, where ``V_r`` are the patches
holding at least one *valid place point* for this robot and object (the env's place rule,
:class:`maner_env.rules.PlaceRule`, with the safety margin ``place_margin``, and a free cell of
the robot's component within reach). For a ready object (not blocking) the valid place points
are its valid suitable targets only -- a parking move would be wasted; when none of them fits
(below) and the team made no progress in the last decision, it is parked instead. A parking
move's points keep the robot from ending where it would stand on a target still to fill, and
avoid the targets the object cannot fill. ``S`` is clustered by k-means (scikit-learn, seeded,
weights ``Q_place``) into ``k`` regions (fewer when ``|S| < k``). Each region centre is
**snapped** to a place point that *fits*: the closest valid suitable target in the region, else
the nearest valid place point (cell centre), where a point fits when σ's goals stay connected to
the robot's start with its footprint blocked (``keeps_route``) and putting the object there takes
no key point out of every robot's reach (``cuts_access``, lifted object removed; waived after
``2 * stall_steps`` decisions without progress outside recovery). ``no-place`` draws ``k``
random valid place points instead. When ``V_r`` holds at most ``k`` patches each is a region
whatever its score, so ``Q_place`` is only evaluated when ``V_r`` is larger (unless
``full_heatmaps``; :class:`~maner_agents.maner.policy_config.ManerPolicyConfig`).

:class:`RegionProposal` is a mixin of :class:`~maner_agents.maner.policy.ManerPolicy`; it reads
the facts object selection left for this decision (``_recovery``, ``_blocking_mask``,
``_open_needed``, ``_key_owner``, ``_since_progress``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from maner_env.rules import object_clearance

from .decision import Context, RobotDecision
from .workspace import Workspace

__all__ = ["RegionProposal"]

#: A robot's Q_place: the ``(H_l, W_l)`` map, a callable that evaluates it, or ``None``.
QPlace = np.ndarray | Callable[[], np.ndarray] | None


def _min_dist(pts: np.ndarray, others: np.ndarray) -> np.ndarray:
    """``(K,)`` distance from each point to the nearest row of ``others`` (``inf`` if none).

    The values of ``np.linalg.norm(pts[:, None] - others[None], axis=-1).min(axis=1)``
    (``sqrt(dx * dx + dy * dy)``; the square root commutes with the minimum), without the
    ``(K, N, 2)`` array."""
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    others = np.asarray(others, dtype=np.float64).reshape(-1, 2)
    d2 = np.full(len(pts), np.inf)
    for o in others:
        dx = pts[:, 0] - o[0]
        dy = pts[:, 1] - o[1]
        np.minimum(d2, dx * dx + dy * dy, out=d2)
    return np.sqrt(d2)


class RegionProposal:
    """Lines 12-24 of Algorithm 1 (module docstring); a mixin of ``ManerPolicy``."""

    config: Any
    _rng: np.random.Generator

    def _regions(self, rd: RobotDecision, q_place: QPlace, ctx: Context,
                 ws: Workspace, timings: dict[str, float]) -> None:
        """Lines 17-24: filter, k-means, snap to place points (or random points: no-place).

        The place points (thousands of cell centres) are only built when they are used (a
        parking move, or no target to propose); otherwise it is enough to know whether one
        survives the filters, which the first chunk of candidates usually shows
        (:meth:`Workspace.candidate_chunks`; the verdicts are those of the full list).
        """
        obj = int(rd.object_index)  # type: ignore[arg-type]
        here = np.asarray(ctx.estimate.object_positions[obj], dtype=np.float64)
        sep = object_clearance(ws.spec, ws.margin)
        targets = self._suitable_targets(ctx, obj)
        all_t = np.asarray(ctx.target_estimate.object_positions, dtype=np.float64).reshape(-1, 2)
        tpos = all_t[targets] if targets.size else np.zeros((0, 2))
        avoid = bool(self.config.avoid_targets and len(all_t))
        # Intermediate place points stay off the targets this object cannot fill.
        others = np.delete(all_t, targets, axis=0) if avoid else np.zeros((0, 2))

        def off_self(pts: np.ndarray) -> np.ndarray:
            # A place point within one object diameter of the object itself is a no-op move.
            return pts[_min_dist(pts, here[None]) >= sep]

        def off_others(pts: np.ndarray) -> np.ndarray:
            return pts[_min_dist(pts, others) >= sep] if len(others) else pts

        # Which filter stages leave a point (the waits below depend only on these).
        any_valid = any_kept = any_clear = False
        for chunk in ws.candidate_chunks(rd.robot, obj):
            any_valid |= bool(len(chunk))
            kept = off_self(chunk)
            any_kept |= bool(len(kept))
            if len(off_others(kept)):
                any_valid = any_kept = any_clear = True
                break
        if not any_valid:
            rd.status = "wait: no valid place point"
            return
        if avoid and any_kept and len(others) and not any_clear:
            rd.status = "wait: no valid place point"
            return
        filter_others = avoid and any_kept
        cache: list[np.ndarray] = []

        def candidates() -> np.ndarray:
            if not cache:
                pts = off_self(ws.candidates(rd.robot, obj))
                cache.append(off_others(pts) if filter_others else pts)
            return cache[0]

        tvalid = ws.valid_points(tpos, rd.robot, obj) if len(tpos) else np.zeros(0, bool)
        if len(tpos):  # a target under the object itself would be a no-op move
            tvalid &= np.linalg.norm(tpos - here, axis=1) >= object_clearance(ws.spec)
        targets, tpos = targets[tvalid], tpos[tvalid]
        blocking = self._blocking_mask is not None and bool(self._blocking_mask[obj])
        if q_place is not None and len(tpos) and not blocking and not self._recovery:
            # The object can fill a target now: propose among its valid suitable targets only
            # (a parking move would be wasted; Q_place still ranks and clusters them).
            if self._propose(rd, obj, q_place, ctx, ws, timings, tpos.copy(), targets, tpos):
                return
            if self._since_progress < 1:
                rd.status = "wait: no target fits now"
                return
            # No target fits in one macro-step (σ keeps the place footprint blocked all along,
            # so a target in the robot's own corridor walls it off): park it first.
        cand = candidates()
        if self._open_needed is not None and len(self._open_needed) and len(cand):
            # A parking move: keep the robot from ending it where it would stand on a target
            # still to fill (the env refuses place points under a robot).
            from maner_env.rules import under_robot_distance

            far = ws.spec.reach + under_robot_distance(ws.spec)
            d = _min_dist(cand, self._open_needed)
            if (d >= far).any():
                cand = cand[d >= far]
        if not self._propose(rd, obj, q_place, ctx, ws, timings, cand, targets, tpos):
            rd.status = "wait: no valid place point"

    def _propose(self, rd: RobotDecision, obj: int, q_place: QPlace, ctx: Context,
                 ws: Workspace, timings: dict[str, float], cand: np.ndarray,
                 targets: np.ndarray, tpos: np.ndarray) -> bool:
        """Lines 17-24 on the place points ``cand``: filter, k-means, snap; fills ``rd``'s
        regions and returns whether any place point was found. ``q_place`` is the robot's
        ``(H_l, W_l)`` Q_place, a callable returning it (evaluated only when the filter reads
        it: more valid patches than ``k``), or ``None`` (``no-place``)."""
        k = self.config.effective_k
        geom = ctx.geometry
        g = geom.grid_size
        if not len(cand):
            return False
        if q_place is None:  # no-place: k random valid place points
            order = self._rng.permutation(len(cand))
            chosen: list[np.ndarray] = []
            for idx in order[: 4 * k]:
                if ws.keeps_route(rd.robot, obj, cand[idx]):
                    chosen.append(cand[idx])
                    if len(chosen) == k:
                        break
            if not chosen:
                return False
            places = np.array(chosen)
            ptarget = np.array([self._target_at(p, targets, tpos) for p in places],
                               dtype=np.int64)
            rd.region_centers, rd.place_xy, rd.place_target = places.copy(), places, ptarget
            rd.place_cost = ws.pick_cost[rd.robot, obj] + ws.place_cost(rd.robot, obj, places)
            return True
        valid = np.zeros((g, g), dtype=bool)
        ij = geom.patch_of_world(cand)
        valid[ij[:, 0], ij[:, 1]] = True
        rd.valid_patches = valid
        if int(valid.sum()) <= k:
            # Every valid patch is a region (the filter pads S to k): Q_place is not read.
            sel = valid.copy()
        else:
            if callable(q_place):  # evaluated on demand (ManerPolicyConfig.full_heatmaps)
                q_place = q_place()
            qmax = float(q_place[valid].max())
            sel = valid & (q_place > self.config.alpha * qmax)
            if not sel.any():  # qmax <= 0: keep the best valid patches
                sel = valid & (q_place >= qmax)
            short = k - int(sel.sum())
            if short > 0:  # pad S with the next-best valid patches so k regions exist
                rest = np.flatnonzero((valid & ~sel).ravel())
                best = rest[np.argsort(-q_place.ravel()[rest], kind="stable")[:short]]
                sel.flat[best] = True
        rd.filtered = sel
        si, sj = np.nonzero(sel)
        pts = geom.patch_center_world(np.column_stack([si, sj]))
        kk = min(k, len(pts))
        t0 = time.perf_counter()
        if kk == len(pts):
            lab = np.arange(len(pts))
            centers = pts.copy()
        else:
            w = np.asarray(q_place[si, sj], dtype=np.float64)
            from sklearn.cluster import KMeans

            km = KMeans(n_clusters=kk, n_init=self.config.kmeans_n_init,
                        random_state=int(self._rng.integers(2**31 - 1)))
            lab = km.fit_predict(pts, sample_weight=np.maximum(w, 1e-9))
            centers = np.asarray(km.cluster_centers_, dtype=np.float64)
        timings["kmeans"] += time.perf_counter() - t0
        labels = np.full((g, g), -1, dtype=np.int64)
        labels[si, sj] = lab
        rd.region_labels = labels
        tij = geom.patch_of_world(tpos) if len(tpos) else np.zeros((0, 2), np.int64)
        places, ptarget, kept = [], [], []
        for j, c in enumerate(centers):
            inside = (np.flatnonzero(labels[tij[:, 0], tij[:, 1]] == j) if len(tij)
                      else np.zeros(0, np.int64))
            snapped = self._snap(ws, rd.robot, obj, c, cand, inside, targets, tpos)
            if snapped is None:
                continue
            places.append(snapped[0])
            ptarget.append(snapped[1])
            kept.append(j)
        if not places:
            return False
        centers = centers[kept]
        places = np.array(places)
        ptarget = np.array(ptarget, dtype=np.int64)
        # Two regions may snap to the same point: keep the first of each.
        _, first = np.unique(np.round(places, 6), axis=0, return_index=True)
        keep = np.sort(first)
        rd.region_centers, rd.place_xy, rd.place_target = centers[keep], places[keep], ptarget[keep]
        rd.place_cost = ws.pick_cost[rd.robot, obj] + ws.place_cost(rd.robot, obj,
                                                                     rd.place_xy)
        return True

    def _target_at(self, p: np.ndarray, targets: np.ndarray, tpos: np.ndarray) -> int:
        """Index of the suitable target within tolerance of ``p`` (closest), else -1."""
        if not len(tpos):
            return -1
        d = np.linalg.norm(tpos - p, axis=1)
        return int(targets[int(np.argmin(d))]) if d.min() <= self._tol else -1

    def _snap(self, ws: Workspace, robot: int, obj: int, center: np.ndarray, cand: np.ndarray,
              inside: np.ndarray, targets: np.ndarray, tpos: np.ndarray,
              tries: int = 4) -> tuple[np.ndarray, int] | None:
        """A region centre's place point: the closest suitable target in the region, else the
        nearest valid place point, skipping points that take a key point out of the team's
        reach (:meth:`Workspace.cuts_access`, waived after a long stall) or wall the robot off
        its own route (:meth:`Workspace.keeps_route`); at most ``tries`` failures, each
        excluding points within one object diameter of it."""
        owner = self._key_owner
        relax = not self._recovery and self._since_progress >= 2 * self.config.stall_steps

        def fits(p: np.ndarray, target: int) -> bool:
            # The cheap local access check first; keeps_route builds σ's grid for the point.
            if not relax and owner is not None:
                ignore = (owner == obj) | ((owner == -1 - target) if target >= 0 else False)
                if ws.cuts_access(p, ignore, lifted=obj):
                    return False
            return ws.keeps_route(robot, obj, p)

        for t in inside[np.argsort(np.linalg.norm(tpos[inside] - center, axis=1))]:
            if fits(tpos[t], int(targets[t])):
                return tpos[t].copy(), int(targets[t])
        order = np.argsort(np.linalg.norm(cand - center, axis=1), kind="stable")
        failed: list[np.ndarray] = []
        sep = object_clearance(ws.spec, ws.margin)
        for idx in order:
            p = cand[idx]
            if any(np.linalg.norm(p - f) < sep for f in failed):
                continue
            t = self._target_at(p, targets, tpos)
            if fits(p, t):
                return p.copy(), t
            failed.append(p)
            if len(failed) >= tries:
                break
        return None
