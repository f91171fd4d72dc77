"""Algorithm 1, lines 7-11: object selection (which object each robot moves).

One batched Φ_pick call (all robots, :mod:`.heatmaps`) gives ``Q_pick`` ``(m, H_l, W_l)``. An
object's score for robot ``r`` is ``Q_pick[r]`` at the patch holding its centre. Robots are
served greedily by the highest remaining (robot, object) score, *one object per robot and one
patch per object* (a taken patch is masked for the others); patches without objects are
ignored. Offered to robot ``r`` (:meth:`ObjectSelection._offerable`) are the objects it can reach
(a free cell within reach in its free-space component), not perceived at a target already, not
tabu (a (robot, object) pair whose last pick-place did not move the object or that σ could not
plan, for ``tabu_steps`` decisions) and, with ``hold_parked``, only *purposeful* moves: objects
with a suitable target (a target of their colour not matched by another object) that is a valid
place point for ``r`` ("ready"), or objects standing on a target an unplaced object still needs
("blocking": they must make room). When no robot has a purposeful move the policy is in
*recovery*: it offers the objects, placed ones included, whose removal brings unreachable *key
points* (unplaced objects, unfilled targets) back within reach, else any reachable unplaced
object. Idle robots *step aside* (:meth:`ObjectSelection._step_aside`): one standing where it
blocks a target still to fill, or any idle robot after a decision in which σ found no path (idle
robots are σ's static obstacles), moves an unplaced object, or relocates by re-placing a placed
object where it lies. A robot left without an object waits.

:class:`ObjectSelection` is a mixin of :class:`~maner_agents.maner.policy.ManerPolicy`: it
reads the policy's ``config``, ``_rng``, ``_tol`` and the per-episode memory (``_step``,
``_last``, ``_tabu``, ``_best_placed``, ``_since_progress``) and leaves this decision's facts
(``_match``, ``_key_owner``, ``_blocking_mask``, ``_open_needed``, ``_movable``, ``_recovery``)
for region proposal.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from .decision import Context
from .workspace import Workspace

__all__ = ["ObjectSelection"]

_BIG = 1e18


class ObjectSelection:
    """Lines 7-11 of Algorithm 1 (module docstring); a mixin of ``ManerPolicy``."""

    config: Any
    _rng: np.random.Generator

    def _offerable(self, ctx: Context, ws: Workspace) -> np.ndarray:
        """``(m, n)`` bool: objects each robot may be given this step (see the module docs)."""
        from maner_env.matching import match_targets

        est = ctx.estimate
        m, n = ws.pick_cost.shape
        reach = np.isfinite(ws.pick_cost)
        ok = reach.copy()
        tgt = ctx.target_estimate
        match = match_targets(est.object_positions, est.object_colors, tgt.object_positions,
                              tgt.object_colors, tolerance=self._tol)
        placed = match.object_target >= 0
        n_placed = int(placed.sum())
        if n_placed > self._best_placed:
            self._best_placed = n_placed
            self._since_progress = 0
        else:
            self._since_progress += 1
        self._match = match
        # Key points whose reach no place may take away: unplaced objects, unfilled targets.
        open_t = np.flatnonzero(match.target_object < 0)
        self._key_owner = np.concatenate([np.flatnonzero(~placed), -1 - open_t])
        ws.set_key_points(np.concatenate([est.object_positions[~placed],
                                          tgt.object_positions[open_t]]).reshape(-1, 2))
        if self.config.skip_placed:
            ok &= ~placed[None, :]
        # Tabu: pairs whose last pick-place left the object where it was.
        step = self._step
        for r, xy in self._last:
            if n and np.min(np.linalg.norm(est.object_positions - xy, axis=1)) < 0.02:
                self._tabu.append((r, xy, step + self.config.tabu_steps))
        self._tabu = [(r, xy, until) for r, xy, until in self._tabu if until > step]
        tabu = np.zeros((m, n), dtype=bool)
        for r, xy, _ in self._tabu:
            if r < m and n:
                tabu[r] |= np.linalg.norm(est.object_positions - xy, axis=1) < 0.02
        ok &= ~tabu
        self._movable = ok & ~placed[None, :]
        self._plan = None
        self._handover = {}
        self._recovery = False
        self._blocking_mask = None
        self._open_needed = None
        if not self.config.hold_parked or not n:
            return ok
        # Purposeful moves: an object is offered when a free suitable target of it can be
        # reached now ("ready"), or when it stands on a target another object still needs
        # ("blocking": it must make room). Any other move only parks an object.
        unplaced = ~placed

        def ready_of(cols: np.ndarray) -> np.ndarray:
            """``(m, n)`` bool: robots for which the unplaced objects ``cols`` (bool ``(n,)``)
            are ready; other columns False (computed only where asked: it is costly)."""
            out = np.zeros((m, n), dtype=bool)
            for o in np.flatnonzero(cols & unplaced):
                out[:, o] = self._ready_robots(ctx, ws, int(o))
            return out
        # Open targets an unplaced object of their colour still needs.
        need_col = list(set(est.object_colors[~placed].tolist()))
        needed = open_t[np.isin(tgt.object_colors[open_t], need_col)]
        if len(open_t):
            self._open_needed = np.asarray(tgt.object_positions[needed], dtype=np.float64)
        blocking = self._blocking(ctx, ws, needed, placed)
        self._blocking_mask = blocking
        # The plan's moves; after a decision in which no robot moved, the paper's rules (any
        # blocking object may be parked, recovery) get this decision instead.
        if self.config.rule_parking == "cycles" and getattr(self, "_idle_decisions", 0) < 1:
            planned = self._planned_moves(ctx, ws, ok, ready_of, blocking)
            if planned is not None:
                return planned
        ready = ready_of(np.ones(n, dtype=bool))
        purposeful = ok & (ready | blocking[None, :])
        if purposeful.any():
            return purposeful
        if placed.all():
            return purposeful
        # Nothing purposeful is reachable: free the way. Offer the objects (placed ones too)
        # whose removal brings unreachable key points back within reach, most gain first.
        self._recovery = True
        gain = np.array([ws.opens_access(o) if reach[:, o].any() else 0 for o in range(n)])
        opener = reach & ~tabu & (gain > 0)[None, :]
        if opener.any():
            return opener
        return ok  # last resort: any reachable unplaced object (parking moves)

    def _planned_moves(self, ctx: Context, ws: Workspace, ok: np.ndarray,
                       ready_of: Callable[[np.ndarray], np.ndarray],
                       blocking: np.ndarray) -> np.ndarray | None:
        """``parking="cycles"``: the moves the decision's :class:`~maner_agents.maner.labels.
        TargetPlan` (perceived scene) calls for, or ``None`` when there is none.

        Offered are the objects whose planned target is free and a valid place point for the
        robot (``ready``), and the members of blocking cycles (one of each cycle is parked,
        :meth:`_select_objects`). Objects that wait for their chain are not offered. Leaves
        ``_plan`` and, as ``_blocking_mask``, the objects that must be parked (cycle members,
        and blocking objects no robot can take to a target).
        """
        from .labels import LabelConfig, target_plan

        tgt = ctx.target_estimate
        m, n = ok.shape
        ref = next((r for r in range(m) if ws.robot_comps[r]), None)

        def carry(o: int, pts: np.ndarray) -> np.ndarray:
            if ref is None:
                return np.full(len(pts), np.inf)
            return ws.place_cost(ref, o, pts)
        plan = target_plan(ws.scene, LabelConfig(mode="efficient", success_tol=self._tol),
                           carry=carry, margin=ws.margin)
        self._plan = plan
        planned_ok = np.zeros((m, n), dtype=bool)
        for o in np.flatnonzero(plan.ready):
            t = int(plan.target[o])
            planned_ok[:, o] = [bool(ws.valid_points(tgt.object_positions[t], r, int(o),
                                                     check_robots=False)[0]) for r in range(m)]
        # A ready object no robot can take to its planned target may still fill another
        # suitable target (the paper rule's readiness).
        lost = plan.ready & ~planned_ok.any(axis=0)
        if lost.any():
            planned_ok[:, lost] = ready_of(lost)[:, lost]
        direct = ok & planned_ok
        # Handover: robots that reach the object cannot reach its target and the other way
        # round; one of the first puts it where one of the second can pick it up.
        self._handover = {}
        for o in np.flatnonzero(plan.ready):
            recv = np.flatnonzero(planned_ok[:, o])
            if recv.size and not direct[:, o].any() and ok[:, o].any():
                self._handover[int(o)] = recv
        hand = np.zeros(n, dtype=bool)
        hand[list(self._handover)] = True
        cyc = plan.cycle >= 0
        self._blocking_mask = cyc | (blocking & ~planned_ok.any(axis=0))
        offer = direct | (ok & (cyc | hand)[None, :])
        return offer if offer.any() else None

    def _revise_regions(self, rd: Any, ctx: Context, ws: Workspace) -> None:
        """``parking="cycles"``: revise a robot's proposal after region proposal.

        * A ready object whose planned target does not fit this macro-step because the place
          footprint would wall the robot off its own route (``keeps_route``) is *staged*
          (:meth:`_staging_regions`) -- once: an object lying where it was staged within the
          last ``tabu_steps`` decisions is not staged again.
        * After ``stall_steps`` decisions without a newly placed object, a parking move (no
          proposed point fills a target) goes to *escape* points instead
          (:meth:`_escape_regions`): nearby re-placements do not change what the robots can
          reach.
        """
        if rd.object_index is None:
            return
        obj = int(rd.object_index)
        here = ctx.estimate.object_positions[obj]
        step = self._step
        self._staged = [(xy, until) for xy, until in self._staged if until > step]
        plan = self._plan
        if rd.status == "wait: no target fits now" and plan is not None and plan.ready[obj]:
            goal = ctx.target_estimate.object_positions[int(plan.target[obj])]
            recent = any(np.linalg.norm(here - xy) < 0.02 for xy, _ in self._staged)
            if not recent and not ws.keeps_route(rd.robot, obj, goal):
                rd.status = "proposed"
                self._staging_regions(rd, ctx, ws)
                until = step + 1 + self.config.tabu_steps
                self._staged.extend((p.copy(), until) for p in np.asarray(rd.place_xy))
            return
        if (self._since_progress >= self.config.stall_steps and len(rd.place_xy)
                and (np.asarray(rd.place_target) < 0).all() and rd.status == "proposed"):
            self._escape_regions(rd, ctx, ws)

    @staticmethod
    def _free_points(rd: Any, ctx: Context, ws: Workspace, min_move: float | None
                     ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """``(sep, points, object position, all targets)``: the robot's valid place points
        for its object at least ``min_move`` (``None``: ``sep``) from the object and ``sep``
        (the object clearance) from every target."""
        from maner_env.rules import object_clearance

        r, obj = rd.robot, int(rd.object_index)
        sep = object_clearance(ws.spec, ws.margin)
        cand = ws.candidates(r, obj)
        here = ctx.estimate.object_positions[obj]
        all_t = np.asarray(ctx.target_estimate.object_positions, dtype=np.float64).reshape(-1, 2)
        if len(cand):
            cand = cand[np.linalg.norm(cand - here, axis=1) >= (sep if min_move is None
                                                                 else min_move)]
        if len(cand) and len(all_t):
            cand = cand[np.linalg.norm(cand[:, None] - all_t[None], axis=-1).min(axis=1) >= sep]
        return sep, cand, here, all_t

    @staticmethod
    def _set_points(rd: Any, ws: Workspace, pts: np.ndarray) -> None:
        """Give ``rd`` the place points ``pts`` (regions of one point each, on no target)."""
        r, obj = rd.robot, int(rd.object_index)
        rd.region_centers, rd.place_xy = pts.copy(), pts
        rd.place_target = np.full(len(pts), -1, dtype=np.int64)
        rd.place_cost = ws.pick_cost[r, obj] + ws.place_cost(r, obj, pts)

    def _escape_regions(self, rd: Any, ctx: Context, ws: Workspace, tries: int = 12) -> None:
        """``k`` seeded random valid place points of this robot at least ``relocate_distance``
        from the object, clear of every target, that keep the robot's route (kept as
        proposed when there is none)."""
        r, obj = rd.robot, int(rd.object_index)
        sep, cand, _, _ = self._free_points(rd, ctx, ws, self.config.relocate_distance)
        chosen: list[np.ndarray] = []
        for idx in self._rng.permutation(len(cand))[:tries]:
            p = cand[idx]
            if any(np.linalg.norm(p - c) < 2 * sep for c in chosen):
                continue
            if ws.keeps_route(r, obj, p):
                chosen.append(p)
                if len(chosen) >= self.config.effective_k:
                    break
        if not chosen:
            return
        self._set_points(rd, ws, np.array(chosen))

    def _staging_regions(self, rd: Any, ctx: Context, ws: Workspace,
                         receivers: np.ndarray | None = None, tries: int = 8) -> None:
        """Place points of a *staging* move: the object goes near its planned target, from
        where it can be finished next decision. Used for a handover (:meth:`_planned_moves`;
        ``receivers``: the robots that can reach the planned target, one of which must be able
        to pick it up there) and for a ready object whose target does not fit in this
        macro-step (σ keeps the place footprint blocked for the whole plan, so a target in the
        robot's own corridor walls it off). Valid place points of this robot, clear of every
        target, cheapest first by the robot's driving cost plus the distance left to the
        planned target; up to ``k`` points at least two object diameters apart that keep the
        robot's route (``keeps_route``)."""
        r, obj = rd.robot, int(rd.object_index)
        sep, cand, here, all_t = self._free_points(rd, ctx, ws, None)
        if len(cand) and receivers is not None:
            recv_ok = np.zeros(len(cand), dtype=bool)
            for b in receivers:
                recv_ok |= ws.valid_points(cand, int(b), obj, check_robots=False)
            cand = cand[recv_ok]
        if not len(cand):
            rd.status = "wait: no staging point"
            return
        goal = all_t[int(self._plan.target[obj])] if self._plan is not None else here
        cost = ws.place_cost(r, obj, cand) + np.linalg.norm(cand - goal, axis=1)
        chosen: list[np.ndarray] = []
        failed = 0
        for idx in np.argsort(cost, kind="stable"):
            p = cand[idx]
            if not np.isfinite(cost[idx]) or failed >= tries:
                break
            if any(np.linalg.norm(p - c) < 2 * sep for c in chosen):
                continue
            if not ws.keeps_route(r, obj, p):
                failed += 1
                continue
            chosen.append(p)
            if len(chosen) >= self.config.effective_k:
                break
        if not chosen:
            rd.status = "wait: no staging point"
            return
        self._set_points(rd, ws, np.array(chosen))

    def _blocking(self, ctx: Context, ws: Workspace, needed: np.ndarray,
                  placed: np.ndarray) -> np.ndarray:
        """``(n,)`` bool: unplaced objects too close to a target of ``needed`` (open targets an
        unplaced object of their colour still needs) that is not of their own colour."""
        est, tgt = ctx.estimate, ctx.target_estimate
        n = est.n_objects
        out = np.zeros(n, dtype=bool)
        if not len(needed):
            return out
        from maner_env.rules import object_clearance

        sep = object_clearance(ws.spec, ws.margin)  # closer: the target is not a valid place
        d = np.linalg.norm(est.object_positions[:, None] - tgt.object_positions[needed][None],
                           axis=-1)
        near = d < sep
        for o in np.flatnonzero(~placed):
            hits = needed[near[o]]
            # A target of its own colour next to it is its own work (ready), not a blockage.
            if any(tgt.object_colors[t] != est.object_colors[o] for t in hits):
                out[o] = True
        return out

    def _ready_robots(self, ctx: Context, ws: Workspace, obj: int) -> np.ndarray:
        """``(m,)`` bool: robots for which some suitable target of ``obj`` is a valid place
        point (robots standing near it do not count: they move)."""
        m = ws.scene.n_robots
        targets = self._suitable_targets(ctx, obj)
        if not targets.size:
            return np.zeros(m, dtype=bool)
        tpos = ctx.target_estimate.object_positions[targets]
        return np.array([bool(ws.valid_points(tpos, r, obj, check_robots=False).any())
                         for r in range(m)], dtype=bool)

    def _select_objects(self, q_pick: np.ndarray | None, ok: np.ndarray, ctx: Context,
                        ws: Workspace) -> list[int | None]:
        """Unique (robot, object) assignment by Q_pick (or at random for no-pick): greedy
        (paper) or joint (``assignment="joint"``, :meth:`_joint_assignment`)."""
        m, n = ok.shape
        choice: list[int | None] = [None] * m
        if n == 0:
            return choice
        patches = ctx.geometry.patch_of_pixel(ctx.estimate.object_pixels)  # (n, 2)
        if q_pick is None:
            score = np.where(ok, self._rng.random((m, n)), -np.inf)
        else:
            score = np.where(ok, q_pick[:, patches[:, 0], patches[:, 1]], -np.inf)
        if self.config.rule_assignment == "joint" and q_pick is not None:
            return self._joint_assignment(score, patches, ws)
        # Ties (several objects in one patch): the nearer object (driving distance) first.
        tie = np.where(np.isfinite(ws.pick_cost), ws.pick_cost, _BIG)
        order = np.lexsort((tie.ravel(), -score.ravel()))
        taken_patch = np.zeros((ctx.geometry.grid_size,) * 2, dtype=bool)
        for flat in order:
            r, o = divmod(int(flat), n)
            if not np.isfinite(score[r, o]):
                break
            if choice[r] is not None or taken_patch[patches[o, 0], patches[o, 1]]:
                continue
            choice[r] = o
            taken_patch[patches[o, 0], patches[o, 1]] = True
            if all(c is not None for c in choice):
                break
        return choice

    def _joint_assignment(self, score: np.ndarray, patches: np.ndarray,
                          ws: Workspace) -> list[int | None]:
        """One (robot, object) assignment maximising ``sum log Q_pick`` (Hungarian on
        ``-log Q_pick``: the summed cost the pick label encodes), one object per robot, one
        patch per object and, with a :class:`TargetPlan`, one member per blocking cycle and no
        two objects whose planned targets are closer than the place rule allows in one
        macro-step (:meth:`_clashes`); a conflict drops the costlier pair and re-solves."""
        from scipy.optimize import linear_sum_assignment

        m, n = score.shape
        big = 1e9
        # An offered pair scored 0 (e.g. the object's perceived centre fell into the patch next
        # to the one its score is on) stays possible, at the cost of a score of 1e-6.
        cost = np.where(np.isfinite(score), -np.log(np.clip(score, 1e-6, None)), big)
        # Ties (several objects in one patch, equal scores): the nearer object first.
        tie = np.where(np.isfinite(ws.pick_cost), ws.pick_cost, 1e3) * 1e-6
        cost = np.where(cost < big, cost + tie, big)
        clash = self._clashes(patches, ws, n)
        banned = np.zeros((m, n), dtype=bool)
        choice: list[int | None] = [None] * m
        for _ in range(m * n + 1):
            c = np.where(banned, big, cost)
            rows, cols = linear_sum_assignment(c)
            pairs = sorted(((float(c[r, o]), int(r), int(o)) for r, o in zip(rows, cols,
                                                                              strict=True)
                            if c[r, o] < big))
            choice = [None] * m
            chosen: list[int] = []
            conflict = None
            for _c, r, o in pairs:
                if chosen and clash[o, chosen].any():
                    conflict = (r, o)
                    break
                chosen.append(o)
                choice[r] = o
            if conflict is None:
                return choice
            # The costlier pair of the conflict loses (its robot may take another object).
            banned[conflict] = True
        return choice

    def _clashes(self, patches: np.ndarray, ws: Workspace, n: int) -> np.ndarray:
        """``(n, n)`` bool: objects that cannot both be chosen in one decision (same patch;
        same blocking cycle; ready objects whose planned targets are closer than two object
        radii plus margin, so the env would refuse the second place point)."""
        from maner_env.rules import object_clearance

        clash = (patches[:, None, 0] == patches[None, :, 0]) & (
            patches[:, None, 1] == patches[None, :, 1])
        plan = self._plan
        if plan is not None and len(plan.cycle) == n:
            cyc = plan.cycle
            clash |= (cyc[:, None] >= 0) & (cyc[:, None] == cyc[None, :])
            tpos = np.asarray(ws.scene.target_positions, dtype=np.float64).reshape(-1, 2)
            ready = np.flatnonzero(plan.ready)
            if len(ready) > 1 and len(tpos):
                pts = tpos[plan.target[ready]]
                near = np.linalg.norm(pts[:, None] - pts[None], axis=-1) < object_clearance(
                    ws.spec, ws.margin)
                clash[np.ix_(ready, ready)] |= near
        np.fill_diagonal(clash, False)
        return clash

    def _step_aside(self, choice: list[int | None], ctx: Context,
                    ws: Workspace) -> dict[int, int]:
        """Move idle robots that may stand in the way (see the module docs).

        A robot left without an object while standing on a target still to fill (the env
        refuses place points under a robot), or any idle robot after a decision in which σ
        found no path for some robot (idle robots are σ's static obstacles), moves the nearest
        unplaced object it can reach (parking moves end away from such targets). When none is
        free, after a σ failure it *relocates*: it picks a placed object at least
        ``relocate_distance`` away and puts it back where it lies. Returns ``{robot: target}``
        of the relocating robots (``choice`` is updated in place).
        """
        from maner_env.rules import under_robot_distance

        relocate: dict[int, int] = {}
        need = self._open_needed
        if not self.config.hold_parked or need is None or not len(need) or self._movable is None:
            return relocate
        limit = under_robot_distance(ws.spec, ws.margin)
        taken = {c for c in choice if c is not None}
        for r, c in enumerate(choice):
            pos = ctx.robot_positions[r]
            if c is not None or not np.all(np.isfinite(pos)):
                continue
            # Idle robots are static obstacles to σ: after a decision in which σ found no path
            # for some robot, every idle robot moves too (one of them may stand in the way).
            if not self._sigma_stuck and np.linalg.norm(need - pos, axis=1).min() >= limit:
                continue
            free = [o for o in np.flatnonzero(self._movable[r]) if int(o) not in taken]
            if free:
                o = int(min(free, key=lambda j: ws.pick_cost[r, j]))
                choice[r] = o
                taken.add(o)
                continue
            # Every movable object is taken: take over one that needs the target this robot
            # blocks (its robot waits), and park it away from the target.
            blocked_t = need[np.linalg.norm(need - pos, axis=1) < limit]
            if not len(blocked_t):
                continue
            for q, o in enumerate(choice):
                if q == r or o is None or not self._movable[r, o]:
                    continue
                tpos = ctx.target_estimate.object_positions[self._suitable_targets(ctx, o)]
                if len(tpos) and np.linalg.norm(tpos[:, None] - blocked_t[None],
                                                axis=-1).min() < 1e-6:
                    choice[r], choice[q] = o, None
                    break
        if not self._sigma_stuck:
            return relocate
        est = ctx.estimate
        match = self._match  # this decision's object -> target matching (_offerable)
        taken = {c for c in choice if c is not None}
        for r, c in enumerate(choice):
            if c is not None or not np.all(np.isfinite(ctx.robot_positions[r])):
                continue
            cost = ws.pick_cost[r]
            far = [o for o in np.flatnonzero(match.object_target >= 0)
                   if int(o) not in taken and self.config.relocate_distance <= cost[o] < np.inf
                   and ws.valid_points(est.object_positions[o], r, int(o))[0]]
            if far:
                o = int(min(far, key=lambda j: cost[j]))
                choice[r] = o
                taken.add(o)
                relocate[r] = int(match.object_target[o])
        return relocate

    def _suitable_targets(self, ctx: Context, obj: int) -> np.ndarray:
        """Perceived targets of ``obj``'s colour not matched by another object (cached for the
        decision: offering, step-aside and region proposal all ask)."""
        if self._suitable_ctx is not ctx:
            self._suitable_ctx, self._suitable = ctx, {}
        if obj not in self._suitable:
            self._suitable[obj] = self._unmatched_targets(ctx, obj)
        return self._suitable[obj]

    def _unmatched_targets(self, ctx: Context, obj: int) -> np.ndarray:
        from maner_env.matching import match_targets

        est, tgt = ctx.estimate, ctx.target_estimate
        color = est.object_colors[obj]
        same = np.flatnonzero(tgt.object_colors == color)
        if not same.size:
            return same
        # The matching is solved per colour, on that colour's objects and targets in index
        # order: matching only this colour's (the same block) gives its targets' matches.
        keep = est.object_colors == color
        keep[obj] = False
        match = match_targets(est.object_positions[keep], est.object_colors[keep],
                              tgt.object_positions[same], tgt.object_colors[same],
                              tolerance=self._tol)
        return same[match.target_object < 0]
