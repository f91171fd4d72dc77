"""Classical (Greedy): paper V-A-2, Hungarian matching on shortest-path ("A*") distances.

Each macro-step:

1. Misplaced objects are matched one-to-one to the open targets of their colour by a Hungarian
   assignment (:func:`scipy.optimize.linear_sum_assignment`, per colour) on driving distances:
   from the object's reach region to a cell within reach of the target on the cluttered map
   (static obstacles ∪ floor objects), or, where clutter cuts every path, the static-map
   distance plus :attr:`~baselines.config.BaselineConfig.detour_penalty`.
2. A matched pair whose target is free is *ready*. A pair whose target is occupied waits for the
   occupant; when the occupants form a cycle (shuffle: no pair of the cycle is ready) one
   occupant per cycle goes to the *closest* free buffer spot.
3. Robots are assigned to the ready pairs by a second Hungarian assignment on robot -> object
   driving distance, then any idle robots to the buffer moves.
   A chosen pair whose move would strand a goal
   (:meth:`~baselines.policy.ClassicalPolicy.is_safe`) is barred and the assignment solved
   again.
4. σ checks the tasks jointly (:func:`baselines.feasibility.check_tasks`); a robot whose task
   cannot be planned clears the first obstructor of its route instead, to the *closest*
   available spot.
5. A step where all of that leaves every robot waiting on an unsolved scene runs the bounded
   stall escape (:meth:`baselines.policy.ClassicalPolicy.escape`): the first σ-plannable move
   among the nearest objects' targets and spread-out relocation spots.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from baselines.clearing import walls_off
from baselines.config import BaselineConfig
from baselines.policy import ClassicalPolicy
from baselines.world import Task, WorldState
from maner_env.rules import reach_region

__all__ = ["GreedyClassical", "make_policy"]

_INF_COST = 1e6


class GreedyClassical(ClassicalPolicy):
    """Classical (Greedy) baseline; see the module docstring.

    Parameters
    ----------
    config : BaselineConfig, optional
        Shared knobs (:class:`baselines.config.BaselineConfig`).
    **overrides
        Any :class:`~baselines.config.BaselineConfig` field, e.g. ``plan_budget=20000``,
        ``detour_penalty=5.0``.
    """

    name = "greedy"

    # ------------------------------------------------------------------ distances
    def _static_dm(self, state: WorldState, obj: int) -> np.ndarray:
        """Distance map from ``obj`` on the static map at the bare robot radius (where σ falls
        back to when the planning margin walls a goal off): finite wherever clearing objects
        can open a way."""
        cache = state.cache.setdefault("static_dmaps", {})
        dm = cache.get(obj)
        if dm is None:
            g = state.ctx.static_grid
            rad = state.ctx.spec.radius
            region = reach_region(g, state.ctx.spec, state.objects[obj], rad)
            dm = (g.distance_map(region, rad) if region.any()
                  else np.full(g.shape, np.inf))
            cache[obj] = dm
        return dm

    def _cost_at(self, state: WorldState, obj: int, points: np.ndarray, place: bool
                 ) -> np.ndarray:
        """Driving cost from object ``obj`` to ``points`` (place: within reach of them)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if points.size == 0:
            return np.zeros(0)
        ext = state.ctx.extent - 1e-9
        cells = state.grid.point_to_cell(np.clip(points, 0.0, ext))
        dm = state.object_distance_map(obj)
        dm = state.reach_cost(dm) if place else dm
        c = dm[cells[:, 0], cells[:, 1]]
        if not np.isfinite(c).all():
            sdm = self._static_dm(state, obj)
            sdm = state.reach_cost(sdm) if place else sdm
            alt = sdm[cells[:, 0], cells[:, 1]] + self.config.detour_penalty
            c = np.where(np.isfinite(c), c, alt)
        return np.where(np.isfinite(c), c, _INF_COST)

    # ------------------------------------------------------------------ proposal
    def match(self, state: WorldState, busy: frozenset[int] = frozenset()
              ) -> list[tuple[int, int, float]]:
        """Hungarian object -> target matching per colour: ``(object, target, cost)`` triples."""
        mis = [int(j) for j in state.misplaced
               if not self.is_stuck(state, int(j)) and int(j) not in busy]
        open_t = state.open_targets
        pairs: list[tuple[int, int, float]] = []
        for color in np.unique(state.colors[mis]) if mis else []:
            oi = [j for j in mis if state.colors[j] == color]
            ti = [int(t) for t in open_t if state.target_colors[t] == color]
            if not oi or not ti:
                continue
            cost = np.stack([self._cost_at(state, j, state.targets[ti], True) for j in oi])
            rows, cols = linear_sum_assignment(cost)
            pairs.extend((oi[a], ti[b], float(cost[a, b])) for a, b in zip(rows, cols,
                                                                            strict=True)
                         if cost[a, b] < _INF_COST)
        return pairs

    def propose(self, state: WorldState, robots: Sequence[int], busy: frozenset[int] = frozenset(),
                taken: Sequence[np.ndarray] = ()) -> dict[int, Task]:
        """Ready matched pairs to robots by Hungarian; buffer moves break occupancy cycles."""
        robots = [int(r) for r in robots]
        if not robots:
            return {}
        pairs = self.match(state, busy)
        taken = list(taken)
        ready = [(o, t) for o, t, _ in pairs
                 if state.occupant[t] < 0 and state.place_ok(state.targets[t], o, taken)
                 and not walls_off(state, o, state.targets[t])
                 and self.move_allowed(state, o, state.targets[t])]
        pair_of = {o: t for o, t, _ in pairs}
        cells = state.robot_cells()
        tasks: dict[int, Task] = {}
        free_robots = list(robots)
        if ready:
            cost = np.stack([self._cost_at(state, o, state.grid.cell_to_point(
                cells[free_robots]), False) for o, _ in ready], axis=1)
            for b, (o, _t) in enumerate(ready):
                for a, r in enumerate(free_robots):
                    if self.pair_stuck(state, r, o):
                        cost[a, b] = _INF_COST
            # A chosen pair whose move would strand a goal is barred and the assignment
            # solved again (at most once per robot and round).
            for _round in range(len(free_robots) + 1):
                rows, cols = linear_sum_assignment(cost)
                chosen: dict[int, Task] = {}
                barred = False
                for a, b in zip(rows, cols, strict=True):
                    if cost[a, b] >= _INF_COST:
                        continue
                    o, t = ready[b]
                    task = self.target_task(state, free_robots[a], o, t)
                    if not self.is_safe(state, task):
                        cost[:, b] = _INF_COST
                        barred = True
                        continue
                    chosen[free_robots[a]] = task
                if not barred:
                    break
            for r, task in chosen.items():
                if not state.place_ok(task.place, task.obj, taken):
                    continue
                tasks[r] = task
                taken.append(task.place)
            free_robots = [r for r in free_robots if r not in tasks]
        if not free_robots:
            return tasks
        # Occupants whose own pair is not ready block a chain/cycle: park one per cycle.
        ready_objs = {o for o, _ in ready}
        parked: set[int] = set()
        buffer = []
        for _o, t, _c in sorted(pairs, key=lambda p: p[2]):
            q = int(state.occupant[t])
            if q < 0 or q in ready_objs or q in parked or q in busy or q in {
                    x.obj for x in tasks.values()}:
                continue
            # Skip q when its own target is occupied by an object already being parked:
            # parking that one breaks the same cycle.
            tq = pair_of.get(q)
            if tq is not None and int(state.occupant[tq]) in parked:
                continue
            parked.add(q)
            buffer.append(q)
        for q in buffer:
            if not free_robots:
                break
            dist = self._cost_at(state, q, state.grid.cell_to_point(
                cells[free_robots]), False)
            # Picks of q that failed max_repeats times are not issued again (as for ready pairs).
            dist[[self.pair_stuck(state, r, q) for r in free_robots]] = _INF_COST
            k = int(np.argmin(dist))
            if dist[k] >= _INF_COST:
                continue
            task = self.park(state, free_robots[k], q, [], taken, "buffer")
            if task is None:
                continue
            tasks[free_robots[k]] = task
            taken.append(task.place)
            free_robots.pop(k)
        return tasks

    def choose_spot(self, spots: np.ndarray, costs: np.ndarray) -> int:
        """The closest spot by driving distance (first in row-major order on ties)."""
        return int(np.argmin(costs))


def make_policy(config: BaselineConfig | None = None, **overrides: Any) -> GreedyClassical:
    """Registry factory of ``greedy`` (:class:`GreedyClassical`; same keyword arguments)."""
    return GreedyClassical(config, **overrides)
