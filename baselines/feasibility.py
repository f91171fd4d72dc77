"""σ checks of the classical baselines: plan a step's tasks jointly, the way the env will.

:func:`check_tasks` plans the tasks with σ (:func:`maner_env.planning.plan`) under the env's
goal semantics (reach regions around the object and the place point, dwell = pick / place
durations, the grid = static obstacles ∪ floor objects ∪ chosen place points inflated by the
robot radius plus :data:`maner_env.rules.PLAN_MARGIN`) and a deterministic expansion budget;
the step's query -- grid, goals, dwell, pinned starts, an object walling off its own place
point, robots walled off by the waiting ones -- is the env's own
(:func:`maner_env.rules.step_goals`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from baselines.world import Task, WorldState
from maner_env.planning import plan
from maner_env.rules import robot_reason, step_goals

__all__ = ["PlanCheck", "check_tasks"]


@dataclass(frozen=True)
class PlanCheck:
    """Outcome of :func:`check_tasks`.

    Attributes
    ----------
    failed : frozenset of int
        Robots with a task that σ could not plan.
    reasons : dict
        Robot -> why.
    expansions : int
        σ expansions spent.
    """

    failed: frozenset[int]
    reasons: dict[int, str]
    expansions: int


def check_tasks(state: WorldState, tasks: Mapping[int, Task], budget: int,
                seed: int) -> PlanCheck:
    """Plan the tasks jointly with σ exactly the way the env will (see the module docstring).

    Parameters
    ----------
    state : WorldState
    tasks : mapping robot -> Task
    budget : int
        Deterministic σ expansion budget.
    seed : int
        σ's seed (re-orderings).
    """
    ctx = state.ctx
    spec = ctx.spec
    m = state.robots.shape[0]
    starts = np.nan_to_num(state.robots.copy())
    starts = np.clip(starts, 1e-6, ctx.extent - 1e-6)
    query = step_goals(state.scene, starts, [(r, t.obj, t.place) for r, t in tasks.items()])
    failed: set[int] = set(query.failed)
    reasons: dict[int, str] = dict(query.failed)
    goals = query.goals
    dwell = np.empty(m, dtype=object)  # ragged per-robot lists, one entry per goal
    for i in range(m):
        dwell[i] = query.dwell[i]
    grid, radii = query.grid, query.radii
    if not any(goals):
        return PlanCheck(frozenset(failed), reasons, 0)
    try:
        result = plan(grid, starts, goals, [float(v) for v in radii], spec.max_speed, None,
                      int(seed), dwell=dwell, max_expansions=int(budget), partial=True)
    except ValueError as exc:  # an input σ rejects (the env then fails every robot too)
        for r in tasks:
            failed.add(r)
            reasons.setdefault(r, f"planner rejected the query: {exc}")
        return PlanCheck(frozenset(failed), reasons, 0)
    for r in result.failed_robots:
        if int(r) in tasks:
            failed.add(int(r))
            reasons[int(r)] = robot_reason(str(result.reason or "planner failed"), int(r))
    return PlanCheck(frozenset(failed), reasons, int(result.expansions))

