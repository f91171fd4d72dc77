"""Oracle lower bound on the distance travelled (DT) of an episode, from the privileged scene.

Why it is a bound
-----------------
Every target needs a distinct object of its colour at the end, so the final state defines a
one-to-one same-colour assignment of objects to targets. An object ``o`` assigned to target
``t`` that is not already within ``tolerance`` of ``t`` must be carried there: a robot picks it
from a pose within ``reach`` of ``o`` (the pick region ``P_o``) and puts it down within
``tolerance`` of ``t`` from a pose within ``reach`` of the place point, i.e. within
``reach + tolerance`` of ``t`` (the place region ``R_t``). While carrying, that robot drives at
least ``d(P_o, R_t)``, the shortest driving distance between the two regions in the static map
(obstacles inflated by the robot radius; other objects and robots can only make it longer).
Robots carry one object at a time, so carrying legs of different objects never share metres,
and

    DT >= min over same-colour assignments  sum_o d(P_o, R_assigned(o)),

which ``scipy.optimize.linear_sum_assignment`` computes exactly per colour. Nothing else is
added (the drives to the pick regions, detours around clutter and relocations of blockers only
add distance), which is why this bound is optimistic for cluttered scenes.

Two caveats keep it honest:

* ``d`` is the planner's 8-connected grid distance between cell centres
  (:meth:`maner_env.planning.GridMap.distance_map`). Robots follow any-angle paths, which can
  be shorter than the octile grid path by up to a factor ``1 / cos(pi / 8) ≈ 1.0824`` and by
  the offset of a pose from its cell centre, so the grid distance is divided by that factor and
  reduced by one cell diagonal; the result is never below the straight-line bound
  ``max(0, |o - t| - 2 reach - tolerance)``.
* The argument assumes each object is carried to its final target in one pick-and-place. An
  object relocated ``k`` extra times can gain up to ``2 reach + tolerance`` per extra carry
  (picking at the far edge of one region and placing at the far edge of the next), so a
  policy could in principle beat the bound by that much per relocation. In practice
  relocations cost far more than they gain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

__all__ = ["OCTILE_FACTOR", "LowerBound", "dt_lower_bound"]

#: Largest ratio of an 8-connected (octile) path length to the straight line it follows.
OCTILE_FACTOR = 1.0 / math.cos(math.pi / 8.0)


@dataclass(frozen=True)
class LowerBound:
    """Result of :func:`dt_lower_bound`.

    Attributes
    ----------
    value : float
        Lower bound on the total distance travelled, metres.
    n_misplaced : int
        Objects the optimal assignment has to move (cost > 0).
    n_unreachable : int
        Object-target pairs of the assignment with no grid path (scored with the straight-line
        bound instead); the scene generator guarantees 0 for generated scenes.
    """

    value: float
    n_misplaced: int
    n_unreachable: int


def dt_lower_bound(scene: Any, tolerance: float, grid: Any = None) -> LowerBound:
    """Lower bound on DT for rearranging ``scene`` (see the module docstring).

    Parameters
    ----------
    scene : maner_env.scene.Scene
        Privileged ground truth at the start of the episode.
    tolerance : float
        The env's success tolerance in metres (``EnvConfig.success_tol``), >= 0.
    grid : maner_env.planning.GridMap, optional
        Grid of ``scene.occupancy`` (default: ``scene.static_grid()``, the episode's cached one).

    Returns
    -------
    LowerBound
    """
    if not (isinstance(tolerance, int | float) and math.isfinite(tolerance) and tolerance >= 0):
        raise ValueError(f"tolerance must be a finite float >= 0 (metres), got {tolerance!r}")
    from maner_env.planning import GridMap

    if grid is None:
        if hasattr(scene, "static_grid"):
            grid = scene.static_grid()
        else:
            grid = GridMap(np.asarray(scene.occupancy, dtype=bool), float(scene.cell_size))
    radius = float(scene.robot.radius)
    reach = float(scene.robot.reach)
    obj_p = np.asarray(scene.object_positions, dtype=np.float64).reshape(-1, 2)
    tgt_p = np.asarray(scene.target_positions, dtype=np.float64).reshape(-1, 2)
    obj_c = np.asarray(scene.object_colors).reshape(-1)
    tgt_c = np.asarray(scene.target_colors).reshape(-1)
    slack = math.sqrt(2.0) * float(grid.cell_size)

    place_regions = [grid.reach_region(t, reach + tolerance, radius) for t in tgt_p]
    total = 0.0
    misplaced = 0
    unreachable = 0
    for color in np.unique(tgt_c):
        oi = np.flatnonzero(obj_c == color)
        ti = np.flatnonzero(tgt_c == color)
        if oi.size == 0:
            continue
        straight = np.linalg.norm(obj_p[oi, None, :] - tgt_p[None, ti, :], axis=-1)
        euclid = np.maximum(0.0, straight - 2.0 * reach - tolerance)
        geo = np.full((oi.size, ti.size), np.inf)
        for a, o in enumerate(oi):
            if np.all(straight[a] <= tolerance):
                continue  # already placed for every candidate target: no distance needed
            pick = grid.reach_region(obj_p[o], reach, radius)
            if not pick.any():
                continue
            dmap = grid.distance_map(pick, radius)
            for b, t in enumerate(ti):
                region = place_regions[t]
                if region.any():
                    geo[a, b] = float(dmap[region].min())
        geo_lb = np.maximum(0.0, geo / OCTILE_FACTOR - slack)
        cost = np.where(np.isfinite(geo_lb), np.maximum(geo_lb, euclid), euclid)
        cost = np.where(straight <= tolerance, 0.0, cost)
        rows, cols = linear_sum_assignment(cost)
        total += float(cost[rows, cols].sum())
        misplaced += int(np.count_nonzero(straight[rows, cols] > tolerance))
        unreachable += int(np.count_nonzero(~np.isfinite(geo[rows, cols])
                                            & (straight[rows, cols] > tolerance)))
    return LowerBound(value=total, n_misplaced=misplaced, n_unreachable=unreachable)
