"""Ground-truth label heatmaps of Φ_pick, Φ_feas and Φ_qual (paper IV-B).

All three labels are ``(H_l, W_l)`` float32 heatmaps in [0, 1] on the patch grid of a
:class:`~maner_agents.maner.encoding.NetGeometry` (patch ``(i, j)`` is scored at its world centre).
Distances are driving ("A*") distances from the planner's own machinery
(:meth:`maner_env.planning.GridMap.distance_map`), on the planning grid the environment gives σ
(:func:`maner_env.rules.scene_planning_grid`: static occupancy ∪ footprints of the floor objects,
robots cannot drive over objects), robot radius ``robot.radius + PLAN_MARGIN``; pick and place
regions are the env's reach regions (:func:`maner_env.rules.reach_region`) and "placeable" is
the env's place rule (:func:`maner_env.rules.place_points_ok`, robots left out: they move). No
second path-finding code or rule exists here.

Distance -> score maps (:class:`LabelConfig` holds every constant)
--------------------------------------------------------------------
* **pick** (robot ``r``): for every floor object ``o``, ``d(r, o)`` = shortest driving distance
  from the robot to any free cell within ``robot.reach`` of ``o`` (the pick region the env
  plans to). ``score = exp(-d / pick_scale)``; ``0`` when unreachable; multiplied by
  ``placed_factor`` (0.1) when ``o`` already satisfies a target (one-to-one same-colour matching
  within ``success_tol``, :func:`maner_env.matching.match_targets`). The score is written on
  the patch holding the object centre (maximum when several objects share a patch); every
  other patch is 0. The nearest reachable misplaced object therefore has the highest value.
* **feas** (object ``o`` picked, objects ``P`` picked by the other robots): the robot starts at
  the pick region of ``o`` (on the grid with ``o`` on the floor, as σ plans the pick leg);
  ``o`` is then lifted (removed from the planning grid). For every patch
  centre ``l`` (the sampled locations), ``d(o, l)`` = driving distance from the pick region to
  the nearest free cell within ``robot.reach`` of ``l`` (a minimum filter of the distance map
  over the reach disc). ``score = exp(-d / feas_scale)``, times ``dense_factor`` (0.5) when the
  location is in a dense area -- at least ``dense_count`` floor objects (``o`` excluded) within
  ``dense_radius``, or within ``dense_radius`` of an object in ``P`` (another robot works
  there) -- and ``0`` on blocked patches: where an object could not be put down by the env's
  rule (disc overlapping an obstacle or leaving the arena, closer than two object radii to
  another floor object) or that no robot can reach.
* **qual** (object ``o``): the *suitable* targets are the targets of ``o``'s colour not already
  satisfied by another object (all targets of that colour if none is left). ``t*`` = the
  suitable target closest (Euclidean) to ``o``. ``score(l) = exp(-||l - t*|| / qual_scale)``:
  maximal (1 up to the patch discretisation) at ``t*``'s patch.

Label modes (``LabelConfig.mode``)
----------------------------------
``"paper"`` is the paper's IV-B reading above, kept exactly (Table IV and the paper comparison).
``"efficient"`` (the default) teaches a plan instead of nearest-first choices; it differs in two
of the three labels, both through one :class:`TargetPlan` of the scene (:func:`target_plan`):

* the misplaced objects are matched to the open targets of their colour by a minimum-cost
  assignment (Hungarian, per colour) on the *carry* cost: driving distance from the object's
  pick region to the reach region of the target (unreachable pairs: Euclidean distance plus
  ``unreachable_penalty``). Each misplaced object has one *planned target*.
* an object is *ready* when no other floor object keeps its planned target from being a valid
  place; otherwise the objects in the way are its *blockers*. Blockers form a directed graph;
  objects on a cycle of it (a shuffle: each waits for the next) are *cycle members*, one of
  which must be parked; the other blocked objects wait for their chain to move.
* **pick** (efficient): ``exp(-(d(r, o) + carry_weight * carry(o)) / pick_scale)`` times
  ``1`` (ready), ``park_factor`` (cycle member), ``wait_factor`` (waits for its chain) or
  ``placed_factor`` (placed). The nearest *useful* object scores highest; with
  ``carry_weight > 0`` also the carry to its planned target counts.
* **qual** (efficient): ``t*`` is the planned target (the matching, not the Euclidean nearest
  free target) for misplaced objects; placed objects keep the paper's ``t*``.
* **feas** is the same in both modes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.ndimage as ndi

from maner_env.matching import match_targets
from maner_env.planning import GridMap
from maner_env.rules import (
    PLAN_MARGIN,
    object_clearance,
    place_points_ok,
    reach_region,
    scene_planning_blocked,
)
from maner_env.scene import Scene

from .encoding import NetGeometry
from .label_config import DEFAULT_LABELS, LABEL_MODES, PAPER_LABELS, LabelConfig

__all__ = [
    "DEFAULT_LABELS",
    "LABEL_MODES",
    "PAPER_LABELS",
    "LabelConfig",
    "TargetPlan",
    "carry_costs",
    "feas_label",
    "pick_label",
    "pick_scores",
    "planning_grid",
    "qual_label",
    "qual_target",
    "route_plan",
    "target_plan",
]

# ============================================================================ helpers
def _plan_radius(scene: Scene) -> float:
    return float(scene.robot.radius + PLAN_MARGIN)


def planning_grid(scene: Scene, exclude: Sequence[int] = ()) -> GridMap:
    """The env's planning grid (:func:`maner_env.rules.scene_planning_blocked`): static
    occupancy ∪ footprints of the floor objects (those a robot already touches left out).

    Parameters
    ----------
    scene : Scene
    exclude : sequence of int
        Objects left out (e.g. the one being carried).

    Returns
    -------
    GridMap
        A fresh grid (its per-radius machinery is built on first use).
    """
    blocked = scene_planning_blocked(scene, None, list(exclude))
    return GridMap(blocked, scene.cell_size)


def _check_index(name: str, value: int, n: int) -> int:
    if isinstance(value, bool) or int(value) != value or not (0 <= int(value) < n):
        raise ValueError(f"{name} must be an int in [0, {n - 1}], got {value!r}")
    return int(value)


def _snap_source(grid: GridMap, xy: np.ndarray, radius: float) -> np.ndarray:
    """Cell mask of the robot's start: its cell, or the nearest free cell when it is inflated-
    blocked (a robot touching clutter would otherwise reach nothing)."""
    free = grid.free_mask(radius)
    rc = grid.point_to_cell(np.asarray(xy, dtype=np.float64).reshape(1, 2))[0]
    mask = np.zeros(grid.shape, dtype=bool)
    if free[rc[0], rc[1]]:
        mask[rc[0], rc[1]] = True
        return mask
    if not free.any():
        return mask
    _, (ri, ci) = ndi.distance_transform_edt(~free, return_indices=True)
    mask[ri[rc[0], rc[1]], ci[rc[0], rc[1]]] = True
    return mask


def _disc_footprint(radius_cells: float) -> np.ndarray:
    k = int(np.floor(radius_cells))
    o = np.arange(-k, k + 1)
    return o[:, None] ** 2 + o[None, :] ** 2 <= radius_cells**2 + 1e-9


def _patch_cells(grid: GridMap, centers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rc = grid.point_to_cell(centers.reshape(-1, 2))
    return rc[:, 0], rc[:, 1]


def _exp_score(d: np.ndarray, scale: float) -> np.ndarray:
    out = np.zeros(np.shape(d), dtype=np.float64)
    ok = np.isfinite(d)
    out[ok] = np.exp(-np.asarray(d)[ok] / scale)
    return out


# ============================================================================ target plan
@dataclass(frozen=True)
class TargetPlan:
    """Which target each object is planned for, and what keeps it from going there now.

    Built by :func:`target_plan` (the efficient labels on the ground truth, and MANER's
    decision procedure on the perceived scene share it).

    Attributes
    ----------
    target : np.ndarray
        ``(N,)`` int: the planned target of each object (a placed object: the target it
        satisfies; a misplaced one: its assignment; ``-1``: none of its colour is open).
    carry : np.ndarray
        ``(N,)`` float: carry cost (m) to the planned target (0 when placed, ``inf`` without one).
    placed : np.ndarray
        ``(N,)`` bool: the object satisfies a target (one-to-one matching within tolerance).
    blockers : tuple of tuple of int
        Per object, the other floor objects closer than two object radii (plus margin) to its
        planned target (it cannot be put down there while they lie there).
    ready : np.ndarray
        ``(N,)`` bool: misplaced, planned target valid for the place rule (robots left out).
    cycle : np.ndarray
        ``(N,)`` int: id of the blocking cycle the object lies on, ``-1`` if none.
    """

    target: np.ndarray
    carry: np.ndarray
    placed: np.ndarray
    blockers: tuple[tuple[int, ...], ...]
    ready: np.ndarray
    cycle: np.ndarray

    @property
    def waiting(self) -> np.ndarray:
        """``(N,)`` bool: misplaced objects neither ready nor on a cycle (their chain moves
        first, or nothing of their colour is open)."""
        return ~self.placed & ~self.ready & (self.cycle < 0)


def carry_costs(scene: Scene, objects: Sequence[int], points: np.ndarray,
                grid: GridMap | None = None) -> np.ndarray:
    """Driving distance (m) from each object's pick region to the reach region of each point.

    Parameters
    ----------
    scene : Scene
    objects : sequence of int
        Object indices.
    points : np.ndarray
        ``(K, 2)`` points (targets).
    grid : GridMap, optional
        :func:`planning_grid` of ``scene``.

    Returns
    -------
    np.ndarray
        ``(len(objects), K)`` float64, ``inf`` where no path exists.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    out = np.full((len(objects), len(pts)), np.inf)
    if not len(objects) or not len(pts):
        return out
    grid = planning_grid(scene) if grid is None else grid
    radius = _plan_radius(scene)
    goals = [reach_region(grid, scene.robot, p, radius) for p in pts]
    for a, o in enumerate(objects):
        src = reach_region(grid, scene.robot, scene.object_positions[int(o)], radius)
        if not src.any():
            continue
        dist = grid.distance_map(src, radius)
        for b, goal in enumerate(goals):
            if goal.any():
                out[a, b] = float(dist[goal].min())
    return out


def _blocking_cycles(blockers: Sequence[Sequence[int]], active: np.ndarray) -> np.ndarray:
    """Cycle id per node of the blocker graph (edges o -> q for q in blockers[o], both active),
    ``-1`` for nodes on no cycle (strongly connected components of two or more nodes)."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(blockers)
    rows = [o for o in range(n) if active[o] for q in blockers[o] if active[q]]
    cols = [q for o in range(n) if active[o] for q in blockers[o] if active[q]]
    out = np.full(n, -1, dtype=np.int64)
    if not rows:
        return out
    graph = csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    _, comp = connected_components(graph, directed=True, connection="strong")
    sizes = np.bincount(comp, minlength=comp.max() + 1)
    ids = {int(c): i for i, c in enumerate(np.flatnonzero(sizes >= 2))}
    for o in range(n):
        if sizes[comp[o]] >= 2:
            out[o] = ids[int(comp[o])]
    return out


def target_plan(
    scene: Scene,
    config: LabelConfig = DEFAULT_LABELS,
    carry: Callable[[int, np.ndarray], np.ndarray] | None = None,
    grid: GridMap | None = None,
    margin: float = 0.0,
) -> TargetPlan:
    """The :class:`TargetPlan` of ``scene`` (see the module docstring, "efficient").

    Parameters
    ----------
    scene : Scene
        Ground truth (labels) or the perceived scene (decisions).
    config : LabelConfig
        ``success_tol`` and ``unreachable_penalty``.
    carry : callable, optional
        ``carry(obj, points) -> (K,)`` driving costs; default :func:`carry_costs` on ``grid``.
    grid : GridMap, optional
        :func:`planning_grid` of ``scene`` (used by the default ``carry``).
    margin : float
        Metres added to the place rule's clearances (blockers, readiness).

    Returns
    -------
    TargetPlan
    """
    from scipy.optimize import linear_sum_assignment

    n = scene.n_objects
    pos = np.asarray(scene.object_positions, dtype=np.float64).reshape(-1, 2)
    tpos = np.asarray(scene.target_positions, dtype=np.float64).reshape(-1, 2)
    ocol = np.asarray(scene.object_colors)
    tcol = np.asarray(scene.target_colors)
    match = match_targets(pos, ocol, tpos, tcol, tolerance=config.success_tol)
    placed = match.object_target >= 0
    target = np.where(placed, match.object_target, -1).astype(np.int64)
    cost = np.where(placed, 0.0, np.inf)
    open_t = np.flatnonzero(match.target_object < 0)
    misplaced = np.flatnonzero(~placed)
    if carry is None:
        g = planning_grid(scene) if grid is None else grid

        def carry(o: int, pts: np.ndarray) -> np.ndarray:
            return carry_costs(scene, [o], pts, g)[0]

    for color in np.unique(ocol[misplaced]) if misplaced.size else ():
        oi = misplaced[ocol[misplaced] == color]
        ti = open_t[tcol[open_t] == color]
        if not ti.size:
            continue
        c = np.stack([np.asarray(carry(int(o), tpos[ti]), dtype=np.float64) for o in oi])
        euclid = np.linalg.norm(pos[oi][:, None] - tpos[ti][None], axis=-1)
        c = np.where(np.isfinite(c), c, euclid + config.unreachable_penalty)
        rows, cols = linear_sum_assignment(c)
        target[oi[rows]] = ti[cols]
        cost[oi[rows]] = c[rows, cols]
    sep = object_clearance(scene.robot, margin)
    blockers: list[tuple[int, ...]] = []
    ready = np.zeros(n, dtype=bool)
    for o in range(n):
        if placed[o] or target[o] < 0:
            blockers.append(())
            continue
        d = np.linalg.norm(pos - tpos[target[o]], axis=1)
        d[o] = np.inf
        blockers.append(tuple(int(q) for q in np.flatnonzero(d < sep)))
        ready[o] = not blockers[-1] and bool(place_points_ok(
            scene, tpos[target[o]], o, margin=margin, check_robots=False)[0])
    cycle = _blocking_cycles(blockers, ~placed & (target >= 0))
    return TargetPlan(target, cost, placed, tuple(blockers), ready, cycle)


# ============================================================================ route plan
def _robot_distances(scene: Scene, robot_index: int, grid: GridMap) -> np.ndarray:
    """``(N,)`` driving distance of a robot to each object's pick region (``inf``: none)."""
    radius = _plan_radius(scene)
    dist = grid.distance_map(_snap_source(grid, scene.robot_poses[robot_index, :2], radius),
                             radius)
    return np.array([
        np.min(dist[reach_region(grid, scene.robot, p, radius)], initial=np.inf)
        for p in scene.object_positions
    ])


def _route_cost(slots: np.ndarray, first: np.ndarray, carry: np.ndarray, trans: np.ndarray,
                weight: float) -> float:
    m, k = slots.shape
    legs = np.zeros((m, k))
    for r in range(m):
        prev = -1
        for c in range(k):
            j = slots[r, c]
            if j < 0:
                continue
            legs[r, c] = (first[r, j] if prev < 0 else trans[prev, j]) + carry[j]
            prev = j
    # A robot idle in the first macro-step while others work is not a plan to follow (the
    # decision gives it a job anyway): idle slots go to the later macro-steps.
    busy = int((slots[:, 0] >= 0).sum())
    idle_now = min(m, int((slots >= 0).sum())) - busy
    return float(legs.sum() + weight * legs.max(axis=0).sum() + 1e3 * idle_now)


def _route_search(first: np.ndarray, carry: np.ndarray, trans: np.ndarray, weight: float,
                  iters: int, rng: np.random.Generator) -> np.ndarray:
    """Macro-step slots ``(m, K)`` (job index, -1 idle): greedy rounds (Hungarian on the next
    leg), then swaps of two slots kept when they lower :func:`_route_cost`."""
    from scipy.optimize import linear_sum_assignment

    m, n = first.shape
    k = -(-n // m)
    slots = np.full((m, k), -1, dtype=np.int64)
    left = list(range(n))
    prev = np.full(m, -1)
    for c in range(k):
        if not left:
            break
        cost = np.array([[(first[r, j] if prev[r] < 0 else trans[prev[r], j]) + carry[j]
                          for j in left] for r in range(m)])
        rows, cols = linear_sum_assignment(cost)
        taken = []
        for r, b in zip(rows, cols, strict=True):
            slots[r, c] = left[b]
            prev[r] = left[b]
            taken.append(left[b])
        left = [j for j in left if j not in taken]
    best = _route_cost(slots, first, carry, trans, weight)
    cells = m * k
    for _ in range(iters * n):
        a, b = rng.integers(cells, size=2)
        if a == b:
            continue
        ra, ca = divmod(int(a), k)
        rb, cb = divmod(int(b), k)
        if slots[ra, ca] < 0 and slots[rb, cb] < 0:
            continue
        slots[ra, ca], slots[rb, cb] = slots[rb, cb], slots[ra, ca]
        v = _route_cost(slots, first, carry, trans, weight)
        if v < best - 1e-9:
            best = v
        else:
            slots[ra, ca], slots[rb, cb] = slots[rb, cb], slots[ra, ca]
    return slots


def route_plan(scene: Scene, plan: TargetPlan, config: LabelConfig = DEFAULT_LABELS,
               grid: GridMap | None = None) -> np.ndarray:
    """The object each robot moves in this macro-step by a route plan over the ready objects.

    Every ready object of ``plan`` is a job (its pick region, then its planned target); each
    macro-step every robot does at most one job, and a robot starts its next job where it
    put the last one down. The plan minimises ``sum(legs) + route_weight * sum over
    macro-steps of max(legs)`` (driving distance, and completion time times the speed) over
    ``ceil(jobs / robots)`` macro-steps, every robot busy in the first one when there are
    enough jobs: greedy rounds, then ``route_iters`` seeded local search moves per job (the
    seed is the scene's content, so the labels are deterministic).

    Parameters
    ----------
    scene : Scene
    plan : TargetPlan
        :func:`target_plan` of ``scene``.
    config : LabelConfig
    grid : GridMap, optional
        :func:`planning_grid` of ``scene``.

    Returns
    -------
    np.ndarray
        ``(M,)`` int: object of each robot in the first macro-step, ``-1`` (idle) if none.
    """
    m = scene.n_robots
    out = np.full(m, -1, dtype=np.int64)
    jobs = np.flatnonzero(plan.ready & np.isfinite(plan.carry))
    if not len(jobs) or m == 0:
        return out
    grid = planning_grid(scene) if grid is None else grid
    radius = _plan_radius(scene)
    big = 1e3
    first = np.stack([_robot_distances(scene, r, grid)[jobs] for r in range(m)])
    first = np.where(np.isfinite(first), first, big)
    tpos = np.asarray(scene.target_positions, dtype=np.float64)
    ends = [reach_region(grid, scene.robot, tpos[plan.target[j]], radius) for j in jobs]
    trans = np.full((len(jobs), len(jobs)), big)
    for b, j in enumerate(jobs):
        src = reach_region(grid, scene.robot, scene.object_positions[j], radius)
        if not src.any():
            continue
        dist = grid.distance_map(src, radius)
        for a, end in enumerate(ends):
            if end.any():
                v = float(dist[end].min())
                trans[a, b] = v if np.isfinite(v) else big
    seed = int.from_bytes(_scene_key(scene, config)[:8], "little")
    slots = _route_search(first, plan.carry[jobs], trans, config.route_weight,
                          config.route_iters, np.random.default_rng(seed))
    for r in range(m):
        if slots[r, 0] >= 0:
            out[r] = jobs[slots[r, 0]]
    return out


# ============================================================================ pick
def pick_scores(
    scene: Scene,
    robot_index: int,
    config: LabelConfig = DEFAULT_LABELS,
    grid: GridMap | None = None,
) -> np.ndarray:
    """Per-object pick score of robot ``robot_index`` (``(N,)`` float64 in [0, 1]).

    Parameters
    ----------
    scene : Scene
    robot_index : int
    config : LabelConfig
    grid : GridMap, optional
        :func:`planning_grid` of ``scene`` (pass it to share it between robots).
    """
    r = _check_index("robot_index", robot_index, scene.n_robots)
    if scene.n_objects == 0:
        return np.zeros(0)
    grid = planning_grid(scene) if grid is None else grid
    radius = _plan_radius(scene)
    dist = grid.distance_map(_snap_source(grid, scene.robot_poses[r, :2], radius), radius)
    d = np.array([
        np.min(dist[reach_region(grid, scene.robot, p, radius)], initial=np.inf)
        for p in scene.object_positions
    ])
    if config.mode == "paper":
        score = _exp_score(d, config.pick_scale)
        placed = match_targets(scene, tolerance=config.success_tol).object_target >= 0
        score[placed] *= config.placed_factor
        return score
    plan = _cached_plan(scene, config, grid)
    extra = np.where(np.isfinite(plan.carry), plan.carry, 0.0) * config.carry_weight
    score = _exp_score(d + np.where(plan.placed, 0.0, extra), config.pick_scale)
    score[plan.placed] *= config.placed_factor
    score[plan.cycle >= 0] *= config.park_factor
    score[plan.waiting] *= config.wait_factor
    if config.route_factor < 1.0:
        routed = _cached_routes(scene, config, grid)
        other = plan.ready.copy()
        if routed[r] >= 0:
            other[routed[r]] = False
        score[other] *= config.route_factor
    return score


_PLAN_CACHE: dict[str, tuple[bytes, Any]] = {}


def _cached_routes(scene: Scene, config: LabelConfig, grid: GridMap | None) -> np.ndarray:
    """:func:`route_plan` of the ground truth (one-entry cache, like :func:`_cached_plan`)."""
    key = _scene_key(scene, config)
    hit = _PLAN_CACHE.get("routes")
    if hit is not None and hit[0] == key:
        return hit[1]
    routes = route_plan(scene, _cached_plan(scene, config, grid), config, grid)
    _PLAN_CACHE["routes"] = (key, routes)
    return routes


def _scene_key(scene: Scene, config: LabelConfig) -> bytes:
    """Digest of what a :class:`TargetPlan` depends on (objects, targets, robots -- the grid
    leaves out objects a robot touches --, static map, config)."""
    import hashlib

    h = hashlib.sha1()
    for a in (scene.object_positions, scene.object_colors, scene.target_positions,
              scene.target_colors, scene.robot_poses, scene.occupancy):
        arr = np.ascontiguousarray(a)
        h.update(str(arr.dtype).encode() + str(arr.shape).encode())
        h.update(arr.tobytes())
    h.update(repr(config).encode())
    return h.digest()


def _cached_plan(scene: Scene, config: LabelConfig, grid: GridMap | None) -> TargetPlan:
    """:func:`target_plan` of the ground truth, shared by the robots' pick labels and the
    qual labels of one state (one-entry cache keyed on the scene's content)."""
    key = _scene_key(scene, config)
    hit = _PLAN_CACHE.get("last")
    if hit is not None and hit[0] == key:
        return hit[1]
    plan = target_plan(scene, config, grid=grid)
    _PLAN_CACHE["last"] = (key, plan)
    return plan


def pick_label(
    scene: Scene,
    robot_index: int,
    geometry: NetGeometry,
    config: LabelConfig = DEFAULT_LABELS,
    grid: GridMap | None = None,
) -> np.ndarray:
    """Φ_pick label of robot ``robot_index``: ``(H_l, W_l)`` float32 (see the module docstring)."""
    scores = pick_scores(scene, robot_index, config, grid)
    g = geometry.grid_size
    label = np.zeros((g, g), dtype=np.float32)
    if scores.size:
        ij = geometry.patch_of_world(scene.object_positions)
        np.maximum.at(label, (ij[:, 0], ij[:, 1]), scores.astype(np.float32))
    return label


# ============================================================================ feas
def feas_label(
    scene: Scene,
    picked_object: int,
    other_picked: Sequence[int],
    geometry: NetGeometry,
    config: LabelConfig = DEFAULT_LABELS,
) -> np.ndarray:
    """Φ_feas label for placing ``picked_object``: ``(H_l, W_l)`` float32.

    Parameters
    ----------
    scene : Scene
    picked_object : int
        Object this robot picks.
    other_picked : sequence of int
        Objects the other robots pick this step (their surroundings count as dense).
    geometry : NetGeometry
    config : LabelConfig
    """
    o = _check_index("picked_object", picked_object, scene.n_objects)
    others = [_check_index("other_picked", p, scene.n_objects) for p in other_picked]
    g = geometry.grid_size
    radius = _plan_radius(scene)
    src = reach_region(planning_grid(scene), scene.robot, scene.object_positions[o], radius)
    grid = planning_grid(scene, exclude=[o])
    if not src.any():
        return np.zeros((g, g), dtype=np.float32)
    dist = grid.distance_map(src, radius)
    foot = _disc_footprint(scene.robot.reach / scene.cell_size)
    near = ndi.minimum_filter(dist, footprint=foot, mode="constant", cval=np.inf)
    centers = geometry.patch_centers_world().reshape(-1, 2)
    rows, cols = _patch_cells(grid, centers)
    score = _exp_score(near[rows, cols], config.feas_scale)
    score[~place_points_ok(scene, centers, o, check_robots=False)] = 0.0
    floor = np.delete(scene.object_positions, o, axis=0)
    dense = np.zeros(len(centers), dtype=bool)
    if len(floor):
        d = np.linalg.norm(centers[:, None, :] - floor[None, :, :], axis=-1)
        dense |= (d <= config.dense_radius).sum(axis=1) >= config.dense_count
    if others:
        d = np.linalg.norm(centers[:, None, :] - scene.object_positions[others][None], axis=-1)
        dense |= (d <= config.dense_radius).any(axis=1)
    score[dense] *= config.dense_factor
    return score.reshape(g, g).astype(np.float32)


# ============================================================================ qual
def qual_target(scene: Scene, picked_object: int, config: LabelConfig = DEFAULT_LABELS) -> int:
    """Index of ``t*``: the closest suitable target of ``picked_object``'s colour (``"paper"``
    mode), or its planned target of :func:`target_plan` (``"efficient"`` mode, misplaced
    objects; placed ones as in the paper).

    Raises
    ------
    ValueError
        If no target has the object's colour.
    """
    o = _check_index("picked_object", picked_object, scene.n_objects)
    color = scene.object_colors[o]
    same = np.flatnonzero(scene.target_colors == color)
    if same.size == 0:
        raise ValueError(f"no target has the colour {int(color)} of object {o}")
    if config.mode != "paper":
        plan = _cached_plan(scene, config, None)
        if not plan.placed[o] and plan.target[o] >= 0:
            return int(plan.target[o])
    keep = np.ones(scene.n_objects, dtype=bool)
    keep[o] = False
    match = match_targets(
        scene.object_positions[keep], scene.object_colors[keep],
        scene.target_positions, scene.target_colors, tolerance=config.success_tol,
    )
    free = same[match.target_object[same] < 0]
    cand = free if free.size else same
    d = np.linalg.norm(scene.target_positions[cand] - scene.object_positions[o], axis=1)
    return int(cand[int(np.argmin(d))])


def qual_label(
    scene: Scene,
    picked_object: int,
    geometry: NetGeometry,
    config: LabelConfig = DEFAULT_LABELS,
) -> np.ndarray:
    """Φ_qual label for ``picked_object``: ``(H_l, W_l)`` float32, peak at ``t*``'s patch."""
    t = qual_target(scene, picked_object, config)
    centers = geometry.patch_centers_world()
    d = np.linalg.norm(centers - scene.target_positions[t], axis=-1)
    return np.exp(-d / config.qual_scale).astype(np.float32)
