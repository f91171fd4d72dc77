"""Algorithm 1, line 25: σ chooses the regions (which proposed place point each robot uses).

The ``prod_r k_r`` region combinations are ranked cheaply -- first by the number of distinct
suitable targets they fill (descending), then by the summed driving distance robot -> pick
region -> place point from the distance maps (ascending); combinations whose place points are
closer than two object radii (plus margin) are dropped (the claims part of the env's place
rule, :meth:`maner_env.rules.PlaceRule.claims`). σ (:func:`maner_env.planning.plan`, the
env's semantics: reach-region goals, pick/place dwell (:mod:`maner_env.rules`), the env's
deterministic expansion budget, ``partial=True``) is called on them in that order until one
plans every robot, at most ``max_plan_calls`` times; otherwise the combination that planned the
most robots wins and its unplanned robots wait. With the stranding guard on
(:attr:`~maner_agents.maner.policy_config.ManerPolicyConfig.avoid_stranding`, off by default) a
combination
whose moves would strand a goal (:func:`maner_env.stranding.safe_moves`: placed objects
walling a misplaced object or an open target off from every robot) is planned without the
robots whose moves would (they wait in that call, as robots σ cannot plan); a decision in
which the guard leaves every robot waiting is made again without it (``ManerPolicy.act``).

:class:`SigmaChoice` is a mixin of :class:`~maner_agents.maner.policy.ManerPolicy` (reads
``config``, ``_rng`` and ``_budget``).
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

from maner_env.stranding import safe_moves, stranded_goals

from .decision import Decision, RobotDecision
from .workspace import Workspace, goals_for, sigma_grid

__all__ = ["SigmaChoice"]


class SigmaChoice:
    """Line 25 of Algorithm 1 (module docstring); a mixin of ``ManerPolicy``."""

    config: Any
    _rng: np.random.Generator
    _budget: int | None
    _tol: float
    _guard_off: bool

    def _combinations(self, robots: list[RobotDecision], ws: Workspace) -> list[tuple[int, ...]]:
        """Region combinations of the proposing robots, ranked (see the module docstring)."""
        opts = []
        for rd in robots:
            finite = np.flatnonzero(np.isfinite(rd.place_cost))
            opts.append([int(j) for j in finite])
        ranked = []
        wq = float(self.config.rule_quality_weight)
        wm = float(self.config.rule_makespan_weight)
        for combo in itertools.product(*opts):
            pts = np.array([rd.place_xy[j] for rd, j in zip(robots, combo, strict=True)])
            # The env accepts each place point only clear of the ones accepted before it.
            if not all(ws.rule.claims(pts[i], pts[:i])[0] for i in range(1, len(pts))):
                continue
            hits = {int(rd.place_target[j]) for rd, j in zip(robots, combo, strict=True)
                    if rd.place_target[j] >= 0}
            each = [float(rd.place_cost[j]) for rd, j in zip(robots, combo, strict=True)]
            cost = float(sum(each))
            if wq > 0:
                cost += wq * float(sum(rd.place_quality[j] for rd, j in zip(robots, combo,
                                                                             strict=True)
                                       if len(rd.place_quality) > j))
            if wm > 0 and each:
                cost += wm * max(each)
            ranked.append((-len(hits), cost, combo))
        ranked.sort(key=lambda x: (x[0], x[1]))
        return [c for _, _, c in ranked]

    def _choose(self, decision: Decision, ws: Workspace) -> None:
        """Rank region combinations and let σ pick the first that plans every robot.

        Before each σ call a component check on the σ grid of that combination (start, pick
        region and place region connected at the robot's radius) drops robots that cannot be
        planned there (they wait in that call); a (robot, region) assignment that failed is not
        retried with the same regions of the robots that failed with it.
        """
        from maner_env.planning import plan

        robots = [rd for rd in decision.robots if rd.object_index is not None and len(rd.place_xy)
                  and np.isfinite(rd.place_cost).any()]
        for rd in decision.robots:
            if rd.object_index is not None and rd not in robots and rd.status == "proposed":
                rd.status = "wait: no reachable region"
        if not robots:
            return
        spec = ws.spec
        if self.config.rule_quality_weight > 0 and decision.q_qual is not None:
            self._place_quality(decision, robots)
        # Drop robots (costliest first) while their place points conflict in every combination.
        combos = self._combinations(robots, ws)
        while not combos and len(robots) > 1:
            worst = max(robots, key=lambda rd: float(np.nanmin(rd.place_cost)))
            worst.status = "wait: place points conflict"
            robots = [rd for rd in robots if rd is not worst]
            combos = self._combinations(robots, ws)
        decision.combinations_ranked = len(combos)
        if not combos:
            return
        starts = ws.scene.robot_poses[:, :2].copy()
        m = len(starts)
        failures: list[tuple[tuple[int, ...], tuple[int, ...]]] = []
        best: tuple[int, int, Any, dict[str, Any], tuple[int, ...], set[int]] | None = None
        checks = 0
        now = None  # stranded goals of the perceived state, computed once if the guard asks
        for rank, combo in enumerate(combos):
            if decision.plan_calls >= self.config.max_plan_calls:
                break
            if checks >= 4 * self.config.max_plan_calls:
                break
            if any(all(combo[a] == c[a] for a in f) for c, f in failures):
                continue
            places = np.array([rd.place_xy[j] for rd, j in zip(robots, combo, strict=True)])
            unsafe: set[int] = set()
            if self.config.avoid_stranding and not self._guard_off:
                moves = {rd.robot: (int(rd.object_index), p)
                         for rd, p in zip(robots, places, strict=True)}
                if now is None:
                    now = stranded_goals(ws.scene, self._tol)
                keep = safe_moves(ws.scene, self._tol, moves, now)
                unsafe = {a for a, rd in enumerate(robots) if rd.robot not in keep}
                decision.stranding_drops += len(unsafe)
            checks += 1
            grid, radii = sigma_grid(ws.scene, starts, places)
            goals: list[list[np.ndarray]] = [[] for _ in range(m)]
            dwell = np.empty(m, dtype=object)
            for i in range(m):
                dwell[i] = []
            ok_robots, bad = [], []
            for a, (rd, p) in enumerate(zip(robots, places, strict=True)):
                legs = None if a in unsafe else self._legs(ws, grid, radii, rd, p)
                if legs is None:
                    bad.append(a)
                    continue
                goals[rd.robot] = legs
                dwell[rd.robot] = [spec.pick_duration, spec.place_duration]
                ok_robots.append(rd.robot)
            if bad:
                failures.append((combo, tuple(bad)))
            if not ok_robots or (best is not None and len(ok_robots) <= best[0]):
                continue
            inputs = {"grid": grid, "starts": starts, "goals": goals,
                      "radius": [float(v) for v in radii], "speed": spec.max_speed,
                      "dwell": dwell}
            decision.plan_calls += 1
            try:
                result = plan(grid, starts, goals, inputs["radius"], spec.max_speed, None,
                              int(self._rng.integers(2**31 - 1)), dwell=dwell,
                              heuristic_weight=self.config.heuristic_weight,
                              max_expansions=self._budget, partial=True)
            except ValueError:
                continue
            failed = {int(r) for r in result.failed_robots}
            planned = [r for r in ok_robots if r not in failed]
            if failed:
                pos = {rd.robot: a for a, rd in enumerate(robots)}
                failures.append((combo, tuple(sorted(pos[r] for r in failed if r in pos))))
            if planned and (best is None or len(planned) > best[0]):
                best = (len(planned), rank, result, inputs, combo,
                        {robots[a].robot for a in unsafe})
            if len(planned) == len(robots):
                break
        if best is None:
            for rd in robots:
                rd.status = "wait: σ found no path"
            return
        _, _, result, inputs, combo, stranding = best
        failed = {int(r) for r in result.failed_robots}
        decision.plan = result
        decision.plan_inputs = inputs
        for rd, j in zip(robots, combo, strict=True):
            if rd.robot in stranding:
                rd.status = "wait: would strand a goal"
                continue
            if rd.robot in failed or not inputs["goals"][rd.robot]:
                rd.status = "wait: σ found no path"
                continue
            rd.chosen = int(j)
            rd.status = "pick-place"

    def _place_quality(self, decision: Decision, robots: list[RobotDecision]) -> None:
        """Fill each robot's ``place_quality``: ``-quality_scale * log Q_qual`` at the patch of
        each place point (the label's ``exp(-d / qual_scale)`` read back as a distance)."""
        scale = float(self.config.quality_scale)
        for rd in robots:
            q = np.asarray(decision.q_qual[rd.robot], dtype=np.float64)
            ij = decision.geometry.patch_of_world(np.asarray(rd.place_xy).reshape(-1, 2))
            val = np.clip(q[ij[:, 0], ij[:, 1]], 1e-6, None)
            rd.place_quality = -scale * np.log(np.minimum(val, 1.0))

    @staticmethod
    def _legs(ws: Workspace, grid: Any, radii: np.ndarray, rd: RobotDecision,
              place: np.ndarray) -> list[np.ndarray] | None:
        """Pick and place region goals on σ's grid (``radii`` updated with the env's margin
        fallback), or ``None`` when the planner would report the robot walled off."""
        goals = goals_for(ws.scene, np.zeros((0, 2)), rd.robot, int(rd.object_index), place, grid,
                       radii)
        if goals is None:
            return None
        radii[rd.robot] = goals.radius
        return [goals.regions[0], goals.regions[1]]
