"""AA-SIPP(m): prioritized any-angle SIPP for several disc robots (the paper's planner σ).

Robots are planned one at a time in priority order; each treats the robots planned before it as
moving obstacles (:mod:`maner_env.planning.sipp`). When a robot fails, it is moved to the front
of the order and planning starts over; once that ordering was tried, seeded random re-orderings
follow (``restarts``). Everything runs under one budget: a wall-clock ``time_limit`` and/or a
deterministic ``max_expansions`` counted over the whole call, so the same inputs give the same
plan on any machine when only the expansion budget is set.

Unplanned robots' starts are obstacles for the first ``start_safe_interval`` seconds (as in the
reference implementation's ``startsafeinterval``), so higher-priority robots do not drive
through a robot that has had no chance to get out of the way.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from maner_env.planning._jit import jit_enabled
from maner_env.planning.constraints import INF, SegmentIndex, make_segment
from maner_env.planning.grid import GridMap
from maner_env.planning.sipp import Budget, BudgetExceeded, LegGoal, sipp, warm_up

__all__ = ["ORDERINGS", "PlanResult", "plan"]

ORDERINGS = ("longest-first", "shortest-first", "fifo", "random")
"""Initial priority orderings accepted by :func:`plan`."""


@dataclass(frozen=True, eq=False)
class PlanResult:
    """Outcome of :func:`plan`.

    Attributes
    ----------
    success : bool
        ``True`` when every robot got a collision-free path to all its goals.
    paths : list of np.ndarray
        One ``(K, 3)`` float array of ``t, x, y`` rows per robot (metres, seconds), linear
        between rows, first row at ``t = 0`` at the start; after the last row the robot stays
        put forever. Empty on failure unless ``partial=True`` (then robots in
        ``failed_robots`` have a single row: they stay at their start).
    reason : str
        ``""`` on success, otherwise what went wrong.
    failed_robots : tuple of int
        Robots that could not be planned.
    goal_times : tuple of tuple of float
        Per robot, the arrival time at each of its goals (empty for robots without goals or
        that failed).
    finish_times : tuple of float
        Per robot, arrival at its last goal plus the dwell there (0 for robots without goals).
    expansions : int
        SIPP work units spent by the call (node expansions plus deferred edge evaluations,
        all robots, all orderings); never more than ``max_expansions``.
    cost : float
        Sum of costs: sum over planned robots of the arrival time at the last goal.
    makespan : float
        Largest arrival time at a last goal.
    attempts : int
        Priority orderings tried.
    order : tuple of int
        Priority order of the returned plan (highest first).
    """

    success: bool
    paths: list[np.ndarray]
    reason: str
    failed_robots: tuple[int, ...] = ()
    goal_times: tuple[tuple[float, ...], ...] = ()
    finish_times: tuple[float, ...] = ()
    expansions: int = 0
    cost: float = 0.0
    makespan: float = 0.0
    attempts: int = 0
    order: tuple[int, ...] = field(default_factory=tuple)


# ---------------------------------------------------------------------------- input parsing
def _per_robot(value: Any, m: int, name: str, allow_zero: bool = False) -> list[float]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(m, float(arr))
    if arr.shape != (m,):
        raise ValueError(f"{name} must be a float or a sequence of {m} floats, got {value!r}")
    ok = np.isfinite(arr) & ((arr >= 0) if allow_zero else (arr > 0))
    if not ok.all():
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be finite and {bound}, got {arr.tolist()}")
    return arr.tolist()


def _is_scalar(x: Any) -> bool:
    return bool(np.isscalar(x) or (isinstance(x, np.ndarray) and x.ndim == 0))


def _parse_dwell(dwell: Any, goals: Sequence[Sequence[Any]]) -> list[list[float]]:
    """Per robot, one dwell per goal. ``dwell`` is a float, or one entry per robot (a float or
    one float per goal); the per-robot entries may be ragged (a robot without goals beside one
    with two: ``[[], [2, 2]]``), given as a list, tuple or a 1-D object array. Entries are never
    stacked into one array, so numpy 2's refusal of ragged arrays cannot trigger."""
    m = len(goals)
    out: list[list[float]] = []
    if _is_scalar(dwell):
        per = [dwell] * m
    else:
        try:
            per = list(dwell)
        except TypeError as exc:
            raise ValueError(
                f"dwell must be a float or have one entry per robot ({m}), got {dwell!r}"
            ) from exc
        if len(per) != m:
            raise ValueError(
                f"dwell must be a float or have one entry per robot ({m}), got {dwell!r}"
            )
    for i, (d, gl) in enumerate(zip(per, goals, strict=True)):
        try:
            arr = np.asarray(d, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"dwell[{i}] must be a float or one float per goal ({len(gl)}), got {d!r}"
            ) from exc
        if arr.ndim == 0:
            arr = np.full(len(gl), float(arr))
        if arr.shape != (len(gl),):
            raise ValueError(
                f"dwell[{i}] must be a float or one float per goal ({len(gl)}), got {d!r}"
            )
        if not (np.isfinite(arr).all() and (arr >= 0).all()):
            raise ValueError(f"dwell[{i}] must be finite and >= 0, got {arr.tolist()}")
        out.append(arr.tolist())
    return out


def _link_cells(grid: GridMap, x: float, y: float, radius: float) -> list[int]:
    """Free cells a robot at ``(x, y)`` can reach by one straight clear move (3x3 window)."""
    h, w = grid.shape
    cs = grid.cell_size
    cr = min(max(int(y // cs), 0), h - 1)
    cc = min(max(int(x // cs), 0), w - 1)
    free = grid.free_mask(radius)
    if free[cr, cc] and abs((cc + 0.5) * cs - x) < 1e-9 and abs((cr + 0.5) * cs - y) < 1e-9:
        # A free cell centre: the cell itself and its grid-graph neighbours (all safe moves).
        g = grid.graph(radius)
        k = cr * w + cc
        return [k, *g.indices[g.indptr[k] : g.indptr[k + 1]].tolist()]
    out = []
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            r, c = cr + dr, cc + dc
            if 0 <= r < h and 0 <= c < w and free[r, c]:
                if grid.segment_clear((x, y), ((c + 0.5) * cs, (r + 0.5) * cs), radius):
                    out.append(r * w + c)
    return out


def _parse_goal(
    grid: GridMap, goal: Any, radius: float, name: str
) -> tuple[np.ndarray, tuple[float, float] | None]:
    """Goal -> (acceptable flat cells, exact point or None). Raises ValueError on bad goals."""
    arr = np.asarray(goal)
    free = grid.free_mask(radius)
    if arr.dtype == np.bool_:
        if arr.shape != grid.shape:
            raise ValueError(f"{name} region mask must have shape {grid.shape}, got {arr.shape}")
        if not arr.any():
            raise ValueError(f"{name} region mask is empty")
        cells = np.flatnonzero(arr & free)
        if cells.size == 0:
            raise ValueError(f"{name} region has no cell where a robot of radius {radius} fits")
        return cells, None
    try:
        pts = np.asarray(goal, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an (x, y) point, a bool mask or (K, 2) points") from exc
    if pts.shape == (2,):
        if not np.isfinite(pts).all():
            raise ValueError(f"{name} must be finite, got {pts.tolist()}")
        if not grid.contains(pts)[0]:
            raise ValueError(f"{name} = {pts.tolist()} lies outside the grid {grid.extent} m")
        x, y = float(pts[0]), float(pts[1])
        if not grid.segment_clear((x, y), (x, y), radius):
            raise ValueError(f"{name} = {[x, y]} is inside an (inflated) obstacle")
        # grid.point_to_index for one point, without the array round trip (same floor).
        h, w = grid.shape
        cs = grid.cell_size
        cell = min(max(math.floor(y / cs), 0), h - 1) * w + min(max(math.floor(x / cs), 0), w - 1)
        return np.array([cell], dtype=np.int64), (x, y)
    if pts.ndim == 2 and pts.shape[1] == 2 and pts.shape[0] >= 1:
        if not np.isfinite(pts).all():
            raise ValueError(f"{name} points must be finite")
        inside = grid.contains(pts)
        if not inside.all():
            raise ValueError(f"{name} has points outside the grid {grid.extent} m")
        cells = np.unique(grid.point_to_index(pts))
        cells = cells[free.ravel()[cells]]
        if cells.size == 0:
            raise ValueError(f"{name} region has no cell where a robot of radius {radius} fits")
        return cells, None
    raise ValueError(
        f"{name} must be an (x, y) point, an {grid.shape} bool mask or (K, 2) points, "
        f"got shape {pts.shape}"
    )


@dataclass
class _Robot:
    index: int
    start: tuple[float, float]
    radius: float
    speed: float
    goals: list[LegGoal]
    dwell: list[float]
    dist_maps: list[np.ndarray] = field(default_factory=list)
    lower_bound: float = 0.0
    unreachable: str = ""


def _prepare(
    grid: GridMap,
    starts: Any,
    goals: Any,
    radius: Any,
    speed: Any,
    dwell: Any,
) -> list[_Robot]:
    if not isinstance(grid, GridMap):
        raise ValueError(f"grid must be a GridMap, got {type(grid).__name__}")
    st = np.asarray(starts, dtype=np.float64)
    if st.ndim != 2 or st.shape[1] != 2 or st.shape[0] < 1:
        raise ValueError(f"starts must be a non-empty list of (x, y) points, got shape {st.shape}")
    if not np.isfinite(st).all():
        raise ValueError("starts must be finite (no NaN/inf)")
    m = st.shape[0]
    if isinstance(goals, np.ndarray) or len(goals) != m:
        raise ValueError(f"goals must be a list with one goal list per robot ({m})")
    goals = [list(g) if not isinstance(g, np.ndarray) else [g] for g in goals]
    radii = _per_robot(radius, m, "radius")
    speeds = _per_robot(speed, m, "speed")
    dwells = _parse_dwell(dwell, goals)
    inside = grid.contains(st)
    for i in range(m):
        x, y = float(st[i, 0]), float(st[i, 1])
        if not inside[i]:
            raise ValueError(f"starts[{i}] = {[x, y]} lies outside the grid {grid.extent} m")
        if not grid.segment_clear((x, y), (x, y), radii[i]):
            raise ValueError(f"starts[{i}] = {[x, y]} is inside an (inflated) obstacle")
    d = np.hypot(st[:, None, 0] - st[None, :, 0], st[:, None, 1] - st[None, :, 1])
    rsum = np.asarray(radii)[:, None] + np.asarray(radii)[None, :]
    overlap = np.argwhere(np.triu(d < rsum - 1e-9, k=1))
    if overlap.size:
        i, j = (int(v) for v in overlap[0])
        raise ValueError(
            f"starts[{i}] and starts[{j}] overlap: distance {d[i, j]:.4g} m < radius sum "
            f"{rsum[i, j]:.4g} m"
        )
    robots = []
    for i in range(m):
        legs = []
        for k, gk in enumerate(goals[i]):
            cells, point = _parse_goal(grid, gk, radii[i], f"goals[{i}][{k}]")
            legs.append(LegGoal(cells=cells, point=point))
        robots.append(
            _Robot(
                index=i,
                start=(float(st[i, 0]), float(st[i, 1])),
                radius=radii[i],
                speed=speeds[i],
                goals=legs,
                dwell=dwells[i],
            )
        )
    return robots


def _reachability(grid: GridMap, rob: _Robot) -> None:
    """Fail fast on walled-off goals, prune unreachable region cells, build distance maps."""
    if not rob.goals:
        return
    comps = grid.components(rob.radius).ravel()
    links = _link_cells(grid, rob.start[0], rob.start[1], rob.radius)
    current = {int(comps[c]) for c in links}
    pruned: list[LegGoal] = []
    for k, goal in enumerate(rob.goals):
        if goal.point is not None:
            glinks = _link_cells(grid, goal.point[0], goal.point[1], rob.radius)
            ok = {int(comps[c]) for c in glinks} & current
            if not ok:
                rob.unreachable = _walled_off(rob.index, k)
                return
            current = ok
            pruned.append(goal)
        else:
            keep = goal.cells[np.isin(comps[goal.cells], list(current))]
            if keep.size == 0:
                rob.unreachable = _walled_off(rob.index, k)
                return
            current = {int(c) for c in np.unique(comps[keep])}
            pruned.append(LegGoal(cells=keep, point=None))
    rob.goals = pruned
    maps = []
    for goal in pruned:
        cells = goal.cells if goal.point is None else _point_cells(grid, goal, rob.radius)
        maps.append(goal_distance_map(grid, cells, rob.radius))
    rob.dist_maps = maps
    # Lower bound of the robot's solo arrival time at its last goal (for the orderings).
    lb = min((maps[0][c] for c in links), default=INF)
    for k in range(1, len(pruned)):
        prev = pruned[k - 1].cells
        lb += float(maps[k][prev].min())
    rob.lower_bound = lb / rob.speed + sum(rob.dwell[:-1])


GOAL_MAP_CACHE_BYTES = 16 * 2**20
"""Memory bound of the per-grid, per-radius LRU of goal distance maps (``goal_distance_map``)."""


class _MapLRU:
    """Bounded least-recently-used store of flat goal distance maps (private to this module;
    lives in :meth:`GridMap.cached`, one per grid and radius)."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.maps: OrderedDict[bytes, np.ndarray] = OrderedDict()

    def get(self, key: bytes) -> np.ndarray | None:
        value = self.maps.get(key)
        if value is not None:
            self.maps.move_to_end(key)
        return value

    def put(self, key: bytes, value: np.ndarray) -> None:
        self.maps[key] = value
        self.maps.move_to_end(key)
        while len(self.maps) > self.capacity:
            self.maps.popitem(last=False)


def goal_distance_map(grid: GridMap, cells: Any, radius: float) -> np.ndarray:
    """Flat driving-distance map (metres) to the nearest of ``cells`` (flat cell indices).

    Same values as ``grid.distance_map(mask_of(cells), radius).ravel()``, read-only, kept in a
    bounded LRU on the grid (per radius, at most :data:`GOAL_MAP_CACHE_BYTES`), so planning
    the same goal again on the same map (the env re-plans a robot whose step failed, the
    policies query σ repeatedly) skips the Dijkstra.

    Parameters
    ----------
    grid : GridMap
    cells : array_like of int
        Flat indices of the goal cells (order and repeats do not matter).
    radius : float
        Robot radius in metres.

    Returns
    -------
    np.ndarray
        ``(H * W,)`` float64, ``inf`` where unreachable.
    """
    idx = np.unique(np.asarray(cells, dtype=np.int64))
    n = grid.shape[0] * grid.shape[1]
    lru: _MapLRU = grid.cached(
        "maner_env.planning.goal_map_lru",
        radius,
        lambda _r: _MapLRU(max(4, GOAL_MAP_CACHE_BYTES // (8 * n))),
    )
    key = idx.tobytes()
    out = lru.get(key)
    if out is None:
        mask = np.zeros(n, dtype=bool)
        mask[idx] = True
        out = grid.distance_map(mask.reshape(grid.shape), radius).ravel()
        out.setflags(write=False)
        lru.put(key, out)
    return out


def _final_conflicts(robots: list[_Robot]) -> None:
    """Mark robots whose last goal is a point overlapping another robot's resting place."""
    rest: list[tuple[int, float, float, float]] = []
    for rob in robots:
        if not rob.goals:
            rest.append((rob.index, rob.start[0], rob.start[1], rob.radius))
        elif rob.goals[-1].point is not None:
            px, py = rob.goals[-1].point
            rest.append((rob.index, px, py, rob.radius))
    for a in range(len(rest)):
        for b in range(a + 1, len(rest)):
            i, xi, yi, ri = rest[a]
            j, xj, yj, rj = rest[b]
            if math.hypot(xi - xj, yi - yj) < ri + rj - 1e-9:
                for k, other in ((i, j), (j, i)):
                    rob = robots[k]
                    if rob.goals and not rob.unreachable:
                        rob.unreachable = (
                            f"no path for robot {k}: its last goal overlaps where robot {other} "
                            "must end"
                        )


def _walled_off(i: int, k: int) -> str:
    return f"no path for robot {i}: goal {k} is unreachable from its start (walled off)"


def _point_cells(grid: GridMap, goal: LegGoal, radius: float) -> np.ndarray:
    assert goal.point is not None
    links = _link_cells(grid, goal.point[0], goal.point[1], radius)
    return np.asarray(links if links else goal.cells, dtype=np.int64)


def _segments(path: np.ndarray, radius: float, max_len: float = INF) -> list[Any]:
    """Timed segments of a path (for the spatial hash), long moves cut into ``max_len`` pieces.

    Cutting keeps every piece's bounding box and time span small, so a query only meets the
    pieces that are near it in space *and* time.
    """
    segs = []
    for a in range(len(path) - 1):
        t0, x0, y0 = (float(v) for v in path[a])
        t1, x1, y1 = (float(v) for v in path[a + 1])
        n = max(1, math.ceil(math.hypot(x1 - x0, y1 - y0) / max_len)) if max_len < INF else 1
        for k in range(n):
            f0, f1 = k / n, (k + 1) / n
            segs.append(
                make_segment(
                    t0 + f0 * (t1 - t0),
                    t0 + f1 * (t1 - t0),
                    x0 + f0 * (x1 - x0),
                    y0 + f0 * (y1 - y0),
                    x0 + f1 * (x1 - x0),
                    y0 + f1 * (y1 - y0),
                    radius,
                )
            )
    t, x, y = path[-1]
    segs.append(make_segment(float(t), INF, x, y, x, y, radius))
    return segs


def _static_path(rob: _Robot) -> np.ndarray:
    return np.array([[0.0, rob.start[0], rob.start[1]]])


def _path_hits_static(path: np.ndarray, r: float, sx: float, sy: float, rs: float) -> bool:
    """Whether a path comes closer than ``r + rs`` to a disc standing at ``(sx, sy)``."""
    pts = path[:, 1:]
    lim = r + rs - 1e-7
    if len(pts) == 1:
        return bool(math.hypot(pts[0, 0] - sx, pts[0, 1] - sy) < lim)
    a = pts[:-1]
    b = pts[1:]
    ab = b - a
    q = np.array([sx, sy])
    den = np.einsum("ij,ij->i", ab, ab)
    t = np.where(den > 0, np.einsum("ij,ij->i", q - a, ab) / np.where(den > 0, den, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    closest = a + t[:, None] * ab
    return bool((np.hypot(closest[:, 0] - sx, closest[:, 1] - sy) < lim).any())


# ---------------------------------------------------------------------------- the planner
def plan(
    grid: GridMap,
    starts: Sequence[Sequence[float]],
    goals: Sequence[Sequence[Any]],
    radius: float | Sequence[float],
    speed: float | Sequence[float] = 1.0,
    time_limit: float | None = 1.0,
    seed: int = 0,
    *,
    dwell: float | Sequence[Any] = 0.0,
    any_angle: bool = True,
    heuristic_weight: float = 2.0,
    ordering: str = "longest-first",
    max_expansions: int | None = None,
    partial: bool = False,
    restarts: int = 8,
    start_safe_interval: float | None = None,
) -> PlanResult:
    """Plan collision-free timed paths for disc robots visiting goal sequences (AA-SIPP(m)).

    Parameters
    ----------
    grid : GridMap
        Static occupancy (``True`` = blocked) and cell size.
    starts : sequence of (x, y)
        One start per robot, metres. Starts may be anywhere free (not only cell centres).
    goals : sequence of sequences
        Per robot, its goals in visiting order. A goal is an ``(x, y)`` point, an ``(H, W)``
        bool *region* mask (any free cell of it is acceptable; the robot stops at that cell's
        centre) or a ``(K, 2)`` array of acceptable points (= the mask of their cells). A robot
        with no goals stays at its start and is an obstacle for the others.
    radius, speed : float or sequence of float
        Disc radius (m) and driving speed (m/s), shared or one per robot.
    time_limit : float or None, default 1.0
        Wall-clock seconds for the whole call (``None``: no limit).
    seed : int, default 0
        Seeds the random re-orderings (and the ``"random"`` ordering).
    dwell : float or sequence, default 0.0
        Seconds to stay still at each reached goal (pick/place durations): a float, or per
        robot a float or one float per goal.
    any_angle : bool, default True
        Theta*-style parent shortcuts (line of sight widened by the radius).
    heuristic_weight : float, default 2.0
        Weight ``w >= 1`` of the heuristic (``1``: optimal per robot for fixed priorities).
        2 is the largest tested weight that keeps the flowtime within 2 % of ``w = 1`` on the
        arena and 32 x 32 MAPF benchmarks (``benchmarks/planner.py``: +1.8 % / +1.3 %; ``w = 8``,
        the default before, +3.8 % / +4.2 %), at about half the runtime of ``w = 1``.
    ordering : {"longest-first", "shortest-first", "fifo", "random"}
        Initial priorities by the robots' solo lower-bound cost, input order or random.
    max_expansions : int or None
        Deterministic budget over the whole call: SIPP work units, i.e. node expansions plus
        deferred edge evaluations (each is one pop of the search queue).
    partial : bool, default False
        If True, robots that cannot be planned (walled-off goal, repeated failure, budget)
        stay at their start, are listed in ``failed_robots``, and the others are planned
        around them; ``success`` is then True only if no robot failed.
    restarts : int, default 8
        Random re-orderings allowed after moving the failed robot to the front was tried.
    start_safe_interval : float or None
        Seconds during which unplanned robots' starts are obstacles for the robots planned
        before them (``None``: each robot's time to drive its own diameter).

    Returns
    -------
    PlanResult

    Raises
    ------
    ValueError
        Bad input: non-bool grid, a start or goal outside the grid or inside an inflated
        obstacle, overlapping starts, radius/speed <= 0, NaN/inf, empty region mask, bad
        option values. The message names the argument.
    """
    warm_up()  # numba kernels loaded before the clock starts (no-op on the Python path)
    compiled = jit_enabled()  # the compiled search rebuilds the spatial hash itself
    budget = Budget(max_expansions, time_limit)
    if time_limit is not None and not (math.isfinite(time_limit) and time_limit > 0):
        raise ValueError(f"time_limit must be None or a finite float > 0, got {time_limit!r}")
    if max_expansions is not None and (int(max_expansions) != max_expansions or max_expansions < 1):
        raise ValueError(f"max_expansions must be None or an int >= 1, got {max_expansions!r}")
    if not (math.isfinite(heuristic_weight) and heuristic_weight >= 1.0):
        raise ValueError(f"heuristic_weight must be a finite float >= 1, got {heuristic_weight!r}")
    if ordering not in ORDERINGS:
        raise ValueError(f"ordering must be one of {ORDERINGS}, got {ordering!r}")
    if int(restarts) != restarts or restarts < 0:
        raise ValueError(f"restarts must be an int >= 0, got {restarts!r}")
    if start_safe_interval is not None and not (
        math.isfinite(start_safe_interval) and start_safe_interval >= 0
    ):
        raise ValueError(
            f"start_safe_interval must be None or a finite float >= 0, got {start_safe_interval!r}"
        )
    robots = _prepare(grid, starts, goals, radius, speed, dwell)
    m = len(robots)
    rng = np.random.default_rng(seed)
    for rob in robots:
        _reachability(grid, rob)
        if budget.deadline < INF and budget.time_up():  # checked per robot (many robots)
            break
    if budget.deadline < INF and budget.time_up():
        return PlanResult(success=False, paths=[], reason=f"{budget.exceeded} while preparing",
                          failed_robots=tuple(range(m)))
    _final_conflicts(robots)
    unreachable = [r.index for r in robots if r.unreachable]
    if unreachable and not partial:
        return PlanResult(
            success=False,
            paths=[],
            reason="; ".join(robots[i].unreachable for i in unreachable),
            failed_robots=tuple(unreachable),
            expansions=0,
        )
    failed: list[int] = list(unreachable)
    static = {r.index for r in robots if not r.goals} | set(unreachable)
    ssi = [
        (2.0 * r.radius / r.speed) if start_safe_interval is None else float(start_safe_interval)
        for r in robots
    ]
    r_max = max(r.radius for r in robots)
    bucket = max(4.0 * grid.cell_size, 2.0 * r_max)
    pad = 2.0 * r_max + math.sqrt(2.0) * grid.cell_size  # + one grid move (sipp queries)

    def initial_order(active: list[int]) -> list[int]:
        if ordering == "fifo":
            return list(active)
        if ordering == "random":
            return [active[i] for i in rng.permutation(len(active))]
        sign = -1.0 if ordering == "longest-first" else 1.0
        return sorted(active, key=lambda i: (sign * robots[i].lower_bound, i))

    active = [i for i in range(m) if i not in static]
    order = initial_order(active)
    tried: set[tuple[int, ...]] = {tuple(order)}
    fails = [0] * m
    n_random = 0
    attempts = 0
    reason = ""
    paths: dict[int, np.ndarray] = {}
    times: dict[int, tuple[float, ...]] = {}
    last_failed = -1
    exhausted = False
    while True:
        attempts += 1
        index = SegmentIndex(bucket, pad, hashed=not compiled)
        for i in sorted(static):
            index.extend(_segments(_static_path(robots[i]), robots[i].radius))
        paths = {i: _static_path(robots[i]) for i in static}
        times = {}
        last_failed = -1
        # Unplanned robots' starts are obstacles during [0, ssi]; a robot's own one is removed
        # just before it is planned (its real path replaces it).
        overlay = {}
        for j in order:
            if ssi[j] > 0:
                sx, sy = robots[j].start
                overlay[j] = make_segment(0.0, ssi[j], sx, sy, sx, sy, robots[j].radius)
                index.add(overlay[j])
        for i in order:
            rob = robots[i]
            if i in overlay:
                index.remove(overlay.pop(i))
            if budget.deadline < INF and budget.time_up():
                exhausted = True
                last_failed = i
                break
            try:
                out = sipp(
                    grid,
                    rob.start,
                    rob.goals,
                    rob.dwell,
                    rob.radius,
                    rob.speed,
                    index,
                    budget,
                    any_angle=any_angle,
                    heuristic_weight=heuristic_weight,
                    dist_maps=rob.dist_maps,
                )
            except BudgetExceeded:
                exhausted = True
                last_failed = i
                break
            if out.path is None:
                last_failed = i
                reason = f"no path for robot {i}: {out.reason}"
                break
            paths[i] = out.path
            times[i] = out.goal_times
            index.extend(_segments(out.path, rob.radius, bucket))
        if last_failed < 0:
            break
        if not exhausted and budget.deadline < INF and budget.time_up():
            exhausted = True
        if exhausted:
            break
        i = last_failed
        fails[i] += 1
        if partial and fails[i] >= 2:
            static.add(i)
            failed.append(i)
            order = [j for j in order if j != i]
            tried = {tuple(order)}
            continue
        new = [i] + [j for j in order if j != i]
        if tuple(new) not in tried:
            order = new
            tried.add(tuple(new))
            continue
        if n_random < restarts:
            n_random += 1
            order = [order[k] for k in rng.permutation(len(order))]
            tried.add(tuple(order))
            continue
        break

    if exhausted:
        reason = f"{budget.exceeded} after {attempts} ordering(s)"
        if last_failed >= 0:
            reason += f" (robot {last_failed} unplanned)"
    complete = last_failed < 0
    if not complete and not partial:
        return PlanResult(
            success=False,
            paths=[],
            reason=reason,
            failed_robots=(last_failed,),
            expansions=budget.expansions,
            attempts=attempts,
            order=tuple(order),
        )
    if not complete:
        # Partial: every robot not planned in the last ordering stays at its start; planned
        # robots that would cross such a start also stay put, until nothing conflicts.
        for i in range(m):
            if i not in paths:
                failed.append(i)
                static.add(i)
                paths[i] = _static_path(robots[i])
        changed = True
        while changed:
            changed = False
            for i in range(m):
                if i in static:
                    continue
                ri = robots[i]
                for j in static:
                    rj = robots[j]
                    if _path_hits_static(paths[i], ri.radius, rj.start[0], rj.start[1], rj.radius):
                        failed.append(i)
                        static.add(i)
                        paths[i] = _static_path(ri)
                        times.pop(i, None)
                        changed = True
                        break
    failed_t = tuple(sorted(set(failed)))
    goal_times = tuple(times.get(i, ()) for i in range(m))
    finish = tuple(
        (goal_times[i][-1] + robots[i].dwell[-1]) if goal_times[i] else 0.0 for i in range(m)
    )
    last = [gt[-1] for gt in goal_times if gt]
    if failed_t:
        parts = [robots[i].unreachable for i in failed_t if robots[i].unreachable]
        others = [i for i in failed_t if not robots[i].unreachable]
        if others:
            why = reason if reason else "no path given the other robots"
            parts.append(f"robots {others} stay at their start: {why}")
        reason = "; ".join(parts)
    return PlanResult(
        success=not failed_t,
        paths=[paths[i] for i in range(m)],
        reason="" if not failed_t else reason,
        failed_robots=failed_t,
        goal_times=goal_times,
        finish_times=finish,
        expansions=budget.expansions,
        cost=float(sum(last)),
        makespan=float(max(last, default=0.0)),
        attempts=attempts,
        order=tuple(order),
    )
