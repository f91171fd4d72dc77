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

The tour bound (:func:`dt_tour_bound`): carrying legs plus the drives to the picks
---------------------------------------------------------------------------------
The carry-only bound counts no metre a robot drives *without* an object. Yet every pick of an
object ``o`` that must move (``o`` is not within ``tolerance`` of any same-coloured target: call
these objects ``F``; every one of them must be carried, since there are exactly as many objects
as targets of each colour) starts with the robot standing in ``P_o``, and the robot got there
from where it was before: its start ``s_r`` if this is its first pick, else the pose at which it
put down its previous object, inside the place region ``R_t`` of that object's final target.

Model (the same as the carry bound's): each object is carried at most once, straight to its
final target; robots move only by driving. Then each robot's distance splits, without overlap,
into carrying legs and empty legs, and its empty legs include one leg ``prev -> P_o`` per object
``o`` it picks, where ``prev`` is its start or its previous place. Across all robots these
predecessors are distinct events: each robot start precedes at most one pick (its first), and
each put-down precedes at most one pick (the same robot's next). Each carried object is put
down once, on its own final target, and distinct objects end on distinct targets, so there is
at most one put-down per target. Hence the map ``o -> prev(o)`` on ``F`` is injective into the
*slots*

* ``s_r`` for every robot ``r`` (cost ``d(s_r, P_o)``), and
* "the put-down at target ``t``" for every target ``t`` (cost ``d(R_t, P_o)``; a slot that no
  put-down fills, or that the object's own put-down fills and so cannot precede it, only adds
  options: the relaxation stays a lower bound),

and the empty metres are at least the cost of a minimum-cost assignment of ``F`` into the slots
(``scipy.optimize.linear_sum_assignment`` on the rectangular ``|F| x (M + N)`` matrix, exact).
Carrying and empty legs are disjoint in time for each robot, and the carry bound minimises over
the final assignment while the slot costs hold for every final assignment, so

    DT >= carry bound + empty-leg assignment bound  =  tour bound.

Distances are the carry bound's (grid distance divided by :data:`OCTILE_FACTOR`, minus one cell
diagonal, never below the straight-line bounds ``|s_r - o| - reach`` and
``|t - o| - 2 reach - tolerance``). The relocation caveat of the carry bound applies to both
parts (an extra put-down/pick pair can shorten a leg by up to ``2 reach + tolerance``); the
benchmark's records let one check that no episode beats the bound (``tests/test_certified.py``
and the harness's ``dt_lower_bound_tour`` field).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

__all__ = ["OCTILE_FACTOR", "LowerBound", "TourBound", "dt_lower_bound", "dt_tour_bound"]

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


@dataclass(frozen=True)
class TourBound:
    """Result of :func:`dt_tour_bound`.

    Attributes
    ----------
    value : float
        ``carry + empty``: lower bound on the total distance travelled, metres.
    carry : float
        The carry-only bound (:func:`dt_lower_bound`).
    empty : float
        The empty-leg assignment bound (drives to the picks).
    n_picks : int
        Objects that must be carried (``|F|``).
    """

    value: float
    carry: float
    empty: float
    n_picks: int


def dt_tour_bound(scene: Any, tolerance: float, grid: Any = None) -> TourBound:
    """Tour lower bound on DT: carrying legs plus the drives to the picks (module docstring).

    Parameters
    ----------
    scene : maner_env.scene.Scene
        Privileged ground truth at the start of the episode.
    tolerance : float
        The env's success tolerance in metres (``EnvConfig.success_tol``), >= 0.
    grid : maner_env.planning.GridMap, optional
        Grid of ``scene.occupancy`` (default: ``scene.static_grid()``).

    Returns
    -------
    TourBound
        Never below :func:`dt_lower_bound`'s value.
    """
    carry = dt_lower_bound(scene, tolerance, grid)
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
    starts = np.asarray(scene.robot_poses, dtype=np.float64).reshape(-1, 3)[:, :2]
    slack = math.sqrt(2.0) * float(grid.cell_size)
    d_ot = np.linalg.norm(obj_p[:, None, :] - tgt_p[None, :, :], axis=-1)
    same = obj_c[:, None] == tgt_c[None, :]
    must = np.flatnonzero(~np.any(same & (d_ot <= tolerance), axis=1))
    if must.size == 0:
        return TourBound(carry.value, carry.value, 0.0, 0)
    place_regions = [grid.reach_region(t, reach + tolerance, radius) for t in tgt_p]
    start_cells = grid.point_to_cell(np.clip(starts, 0.0, np.array(grid.extent) - 1e-9))
    m = len(starts)
    cost = np.zeros((must.size, m + len(tgt_p)))
    for a, o in enumerate(must):
        euclid_s = np.maximum(0.0, np.linalg.norm(starts - obj_p[o], axis=1) - reach)
        euclid_t = np.maximum(0.0, d_ot[o] - 2.0 * reach - tolerance)  # per target
        pick = grid.reach_region(obj_p[o], reach, radius)
        geo_s = np.full(m, np.inf)
        geo_t = np.full(len(tgt_p), np.inf)
        if pick.any():
            dmap = grid.distance_map(pick, radius)
            geo_s = dmap[start_cells[:, 0], start_cells[:, 1]].astype(np.float64)
            for t, region in enumerate(place_regions):
                if region.any():
                    geo_t[t] = float(dmap[region].min())
        lb_s = np.where(np.isfinite(geo_s),
                        np.maximum(np.maximum(0.0, geo_s / OCTILE_FACTOR - slack), euclid_s),
                        euclid_s)
        lb_t = np.where(np.isfinite(geo_t),
                        np.maximum(np.maximum(0.0, geo_t / OCTILE_FACTOR - slack), euclid_t),
                        euclid_t)
        cost[a, :m] = lb_s
        cost[a, m:] = lb_t
    big = 1e9
    finite = np.where(np.isfinite(cost), cost, big)
    rows, cols = linear_sum_assignment(finite)
    empty = float(finite[rows, cols].sum())
    if empty >= big:  # cannot happen: every slot cost is finite
        raise RuntimeError("dt_tour_bound: no finite slot assignment")
    return TourBound(carry.value + empty, carry.value, empty, int(must.size))
