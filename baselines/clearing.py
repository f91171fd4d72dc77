"""Clearing and relocation of the classical baselines: obstructors, relocation spots, walls.

A task σ cannot plan gets the *obstructing* objects of its route cleared instead:
:func:`task_route` is the shortest route on the static map (first avoiding the objects that
already sit on their targets), :func:`find_obstructors` lists the movable objects whose discs
come within robot radius + object radius of it (in route order), and
:func:`relocation_spots` lists the free spots an obstructor can be parked at (away from
targets, objects, robots and the routes of the step's tasks). :func:`walls_off` tells whether
a placement would cut the robots off another pending goal.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from baselines.grids import snap_to_free, static_route
from baselines.world import Task, WorldState
from maner_env.rules import planning_grid, reach_region

__all__ = ["find_obstructors", "relocation_spots", "task_route", "walls_off"]


def find_obstructors(route: np.ndarray, objects: np.ndarray, exclude: Sequence[int],
                     radius: float, object_radius: float, cell_size: float) -> list[int]:
    """Objects whose discs come within ``radius + object_radius`` of a route, in route order.

    Parameters
    ----------
    route : np.ndarray
        ``(K, 2)`` route points (cell centres, at most one diagonal apart).
    objects : np.ndarray
        ``(N, 2)`` object centres.
    exclude : sequence of int
        Object indices never reported (the carried object, objects already being moved).
    radius, object_radius, cell_size : float
        Planning radius of the robot, object radius, grid cell side (a half diagonal is added
        because the grid blocks every cell an object disc touches).
    """
    objects = np.asarray(objects, dtype=np.float64).reshape(-1, 2)
    if route is None or len(route) == 0 or objects.size == 0:
        return []
    d = np.linalg.norm(objects[:, None, :] - route[None, :, :], axis=-1)  # (N, K)
    lim = radius + object_radius + cell_size * math.sqrt(0.5)
    hit = d < lim
    skip = set(int(i) for i in exclude)
    out = [(int(np.argmax(hit[j])), j) for j in range(objects.shape[0])
           if hit[j].any() and j not in skip]
    out.sort()
    return [j for _, j in out]



def relocation_spots(state: WorldState, source_dm: np.ndarray, keep_out: Sequence[np.ndarray],
                     taken: Sequence[np.ndarray], obj: int, clearance: float,
                     max_candidates: int, avoid: tuple[np.ndarray, float] | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Free spots an object could be parked at, with their driving cost from ``source_dm``.

    A spot is a cell centre (on a lattice thinned to at most ``max_candidates`` spots) where the
    env would accept the object (:meth:`WorldState.place_ok`), at least ``clearance`` from every
    target, off the routes in ``keep_out`` (by robot radius + object radius), and within reach
    of a cell reachable in ``source_dm``.

    Parameters
    ----------
    state : WorldState
    source_dm : np.ndarray
        ``(H, W)`` driving distance from where the carrying robot picks the object.
    keep_out : sequence of (K, 2) arrays
        Routes of the step's tasks (spots must not obstruct them).
    taken : sequence of (2,) arrays
        Place points already chosen this step.
    obj : int
        The object to park (ignored by the overlap test).
    clearance : float
        Smallest spot-target distance (m).
    max_candidates : int
        Lattice thinning target.
    avoid : (points, distance), optional
        Extra points every spot must stay ``distance`` away from.

    Returns
    -------
    spots : np.ndarray
        ``(S, 2)`` candidate points in metres (deterministic order: row-major).
    costs : np.ndarray
        ``(S,)`` driving distance (m) to a cell within reach of each spot.
    """
    ctx = state.ctx
    ro = ctx.spec.object_radius
    grid = state.grid
    cost_map = state.reach_cost(source_dm)
    ok = np.isfinite(cost_map) & ~grid.inflated(ro + 0.5 * ctx.cell_size)
    n_ok = int(ok.sum())
    if n_ok == 0:
        return np.zeros((0, 2)), np.zeros(0)
    step = max(1, int(math.ceil(math.sqrt(n_ok / max_candidates))))
    lattice = np.zeros_like(ok)
    lattice[::step, ::step] = True
    rows, cols = np.nonzero(ok & lattice)
    pts = np.stack([grid.cell_centers_x[cols], grid.cell_centers_y[rows]], axis=1)
    costs = cost_map[rows, cols]
    sel = np.ones(len(pts), dtype=bool)
    if state.targets.size and clearance > 0:
        d = np.linalg.norm(pts[:, None, :] - state.targets[None, :, :], axis=-1).min(axis=1)
        sel &= d >= clearance
    if avoid is not None and len(avoid[0]):
        d = np.linalg.norm(pts[:, None, :] - np.asarray(avoid[0])[None, :, :], axis=-1)
        sel &= d.min(axis=1) >= avoid[1]
    lim = ctx.plan_radius + ro + ctx.cell_size
    for route in keep_out:
        if route is None or len(route) == 0 or not sel.any():
            continue
        d = np.linalg.norm(pts[sel, None, :] - route[None, :, :], axis=-1).min(axis=1)
        idx = np.flatnonzero(sel)
        sel[idx[d < lim]] = False
    idx = np.flatnonzero(sel)
    good = [int(i) for i in idx if state.place_ok(pts[i], obj, taken)]
    return pts[good], costs[good]



def task_route(state: WorldState, task: Task) -> np.ndarray | None:
    """Static-map route of a task (start -> object -> place), avoiding placed objects first.

    Routed at the planning radius, else at the bare robot radius (σ's margin fallback).
    """
    ctx = state.ctx
    placed = np.flatnonzero(state.object_target >= 0)
    placed = placed[placed != task.obj]
    grids = []
    if placed.size:
        grids.append(planning_grid(ctx.static_blocked, ctx.cell_size, ctx.spec,
                                   state.objects[placed])[0])
    grids.append(ctx.static_grid)
    for rad in (ctx.plan_radius, ctx.spec.radius):
        for g in grids:
            regions = [reach_region(g, ctx.spec, state.objects[task.obj], rad),
                       reach_region(g, ctx.spec, task.place, rad)]
            route = static_route(g, state.robots[task.robot], regions, rad)
            if route is not None:
                return route
    return None



def walls_off(state: WorldState, obj: int, place: np.ndarray) -> bool:
    """Whether putting ``obj`` at ``place`` cuts the robots off another pending goal.

    Pending goals: the other misplaced objects and the other open targets. A goal is
    reachable when its reach region meets the free component of some robot on the static
    map with the placed objects; a placement that makes a reachable goal unreachable (an
    object put back into the only corridor before the others went through) is deferred.
    """
    others = [int(j) for j in state.misplaced if int(j) != obj]
    pois = [state.objects[j] for j in others]
    pois += [state.targets[t] for t in state.open_targets
             if np.hypot(*(state.targets[t] - place)) > 1e-6]
    if not pois:
        return False
    placed = state.objects[state.object_target >= 0]
    key = "walls_off_base"
    if key not in state.cache:
        state.cache[key] = _reachable_goals(state, placed, pois)
    before = state.cache[key]
    after = _reachable_goals(state, placed, pois, np.asarray(place, dtype=np.float64)[None])
    return bool(np.any(before & ~after))


def _reachable_goals(state: WorldState, discs: np.ndarray, pois: list[np.ndarray],
                     places: np.ndarray | None = None) -> np.ndarray:
    """Per point of interest, whether its reach region meets a robot's free component."""
    ctx = state.ctx
    rad = ctx.plan_radius
    grid, _ = planning_grid(ctx.static_blocked, ctx.cell_size, ctx.spec, discs, places)
    comps = grid.components(rad)
    labels = []
    for p in state.robots:
        if not np.isfinite(p).all():
            continue
        s = snap_to_free(grid, p, rad, window=4)
        if s is not None:
            c = grid.point_to_cell(s[None])[0]
            labels.append(int(comps[c[0], c[1]]))
    labels = [v for v in labels if v > 0]
    out = np.zeros(len(pois), dtype=bool)
    for k, p in enumerate(pois):
        region = reach_region(grid, ctx.spec, p, rad)
        out[k] = bool(np.isin(comps[region], labels).any())
    return out
