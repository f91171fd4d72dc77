"""Classical (Random): paper V-A-1, a multi-agent variant of Krontiris & Bekris (RSS 2015).

Each macro-step every free robot (in a seeded random order) is assigned a random misplaced
object (seeded random order over the objects its static free-space component can reach) and the
*closest* unoccupied target of that object's colour (driving distance on the cluttered map). An
object whose colour has no unoccupied target but that lies on another open target (a shuffle
cycle) goes to a *randomly sampled* free buffer spot instead; a task whose move would strand
a goal (:meth:`~baselines.policy.ClassicalPolicy.is_safe`) is skipped for the robot's next
object. The tasks are then checked jointly
with σ (:func:`baselines.feasibility.check_tasks`); a robot whose task σ cannot plan clears the
first obstructing object of its route instead, to a randomly sampled free region
(:func:`baselines.clearing.relocation_spots`). Repeating every macro-step, the episode ends when
the scene is solved, every remaining object is stuck, or the env's ``max_cycles`` is reached.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from baselines.clearing import walls_off
from baselines.config import BaselineConfig
from baselines.policy import ClassicalPolicy
from baselines.world import Task, WorldState
from maner_env.rules import reach_region

__all__ = ["RandomClassical", "make_policy"]


class RandomClassical(ClassicalPolicy):
    """Classical (Random) baseline; see the module docstring.

    Parameters
    ----------
    config : BaselineConfig, optional
        Shared knobs (:class:`baselines.config.BaselineConfig`).
    **overrides
        Any :class:`~baselines.config.BaselineConfig` field, e.g. ``plan_budget=20000``,
        ``max_plan_calls=4``, ``max_candidates=400``, ``spot_clearance=0.3``.
    """

    name = "random"

    def propose(self, state: WorldState, robots: Sequence[int], busy: frozenset[int] = frozenset(),
                taken: Sequence[np.ndarray] = ()) -> dict[int, Task]:
        """Random object per robot, closest unoccupied same-colour target (or random buffer)."""
        rng = self.rng
        pool = [int(j) for j in state.misplaced
                if not self.is_stuck(state, int(j)) and int(j) not in busy]
        if not pool or not robots:
            return {}
        pool = [pool[k] for k in rng.permutation(len(pool))]
        order = [int(robots[k]) for k in rng.permutation(len(robots))]
        # Reachability at the bare robot radius (σ's fallback when the margin walls off).
        comps = state.ctx.static_grid.components(state.ctx.spec.radius)
        cells = state.robot_cells()
        tasks: dict[int, Task] = {}
        taken = list(taken)
        for r in order:
            label = int(comps[cells[r, 0], cells[r, 1]])
            for j in list(pool):
                if self.pair_stuck(state, r, j) or not self._reachable(state, comps, label, j):
                    continue
                task = self._task_for(state, r, j, taken)
                if task is None or not self.is_safe(state, task):
                    continue
                tasks[r] = task
                taken.append(task.place)
                pool.remove(j)
                break
        return tasks

    def _reachable(self, state: WorldState, comps: np.ndarray, label: int, obj: int) -> bool:
        if label == 0:
            return False
        g = state.ctx.static_grid
        region = reach_region(g, state.ctx.spec, state.objects[obj], state.ctx.spec.radius)
        return bool(np.any(comps[region] == label))

    def _task_for(self, state: WorldState, robot: int, obj: int,
                  taken: list[np.ndarray]) -> Task | None:
        free = [int(t) for t in state.free_targets()
                if state.target_colors[t] == state.colors[obj]
                and state.place_ok(state.targets[t], obj, taken)
                and not walls_off(state, obj, state.targets[t])
                and self.move_allowed(state, obj, state.targets[t])]
        if free:
            cost = state.reach_cost(state.object_distance_map(obj))
            cells = state.grid.point_to_cell(state.targets[free])
            c = cost[cells[:, 0], cells[:, 1]]
            if not np.isfinite(c).any():
                c = np.linalg.norm(state.targets[free] - state.objects[obj], axis=1)
            return self.target_task(state, robot, obj, free[int(np.argmin(c))])
        if np.any(state.occupant == obj):
            return self.park(state, robot, obj, [], taken, "buffer")
        return None

    def choose_spot(self, spots: np.ndarray, costs: np.ndarray) -> int:
        """A uniformly random spot (seeded)."""
        return int(self.rng.integers(len(spots)))


def make_policy(config: BaselineConfig | None = None, **overrides: Any) -> RandomClassical:
    """Registry factory of ``random`` (:class:`RandomClassical`; same keyword arguments)."""
    return RandomClassical(config, **overrides)
