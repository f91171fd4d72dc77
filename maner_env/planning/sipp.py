"""Single-robot multi-leg (any-angle) Safe Interval Path Planning.

Search space: ``(location, safe interval, leg)``. Locations are the grid's cell centres plus a
few exact points (a start or goal that is not a cell centre). A location's safe intervals are
the maximal time intervals in which a disc standing there keeps clear of every higher-priority
robot (:func:`~maner_env.planning.constraints.stand_window`); a move's earliest collision-free
departure comes from :func:`~maner_env.planning.constraints.move_window`. The robot visits its
goal sets in order (leg ``k`` ends in goal set ``k``), stays still for ``dwell[k]`` at each
goal, and must be able to stay at its last goal forever.

Edges are evaluated lazily: expanding a node queues each neighbour under an optimistic key
(arrival without waiting); the exact earliest arrival (dynamic obstacles, any-angle shortcut)
is computed only when that entry reaches the top of the queue, so most of the 8 neighbours of
a node are never checked against the other robots.

Heuristic: the backward Dijkstra distance map of each goal set (inflated map, 8-connected) plus
the lower bound of the remaining legs, divided by the speed, optionally weighted. With
``any_angle`` (Theta*-style parent shortcuts with line of sight widened by the radius) the
heuristic is scaled by ``cos(pi/8)``, the largest ratio between an octile and a Euclidean path.
"""

from __future__ import annotations

import heapq
import math
import time
from bisect import bisect_left, bisect_right
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from maner_env.planning._jit import jit_enabled
from maner_env.planning.constraints import (
    CONTACT_SLACK,
    INF,
    Segment,
    SegmentIndex,
    TimeView,
    make_segment,
    move_window_end,
    time_view,
)
from maner_env.planning.grid import GridMap

__all__ = ["Budget", "BudgetExceeded", "LegGoal", "SippOutcome", "prepare", "sipp", "warm_up"]

_ANY_ANGLE_SCALE = math.cos(math.pi / 8.0)
_EPS = 1e-9
_EPS_T = 1e-9  # as in constraints.stand_window
_ALWAYS: tuple[tuple[float, float], ...] = ((0.0, INF),)  # cells no robot comes near


class BudgetExceeded(Exception):
    """Raised inside a search when the wall-clock limit or the expansion budget runs out."""


class Budget:
    """Shared search budget of one :func:`~maner_env.planning.plan` call.

    Parameters
    ----------
    max_expansions : int or None
        Total work units (node expansions + deferred edge evaluations) allowed across every
        search of the call (deterministic).
    time_limit : float or None
        Wall-clock seconds from construction.
    """

    def __init__(self, max_expansions: int | None, time_limit: float | None) -> None:
        self.max_expansions = max_expansions
        self.time_limit = time_limit
        self.started = time.perf_counter()
        self.deadline = INF if time_limit is None else self.started + float(time_limit)
        self.expansions = 0
        self.exceeded = ""

    def time_up(self) -> bool:
        """Whether the wall-clock limit has passed (also records the reason)."""
        if time.perf_counter() >= self.deadline:
            self.exceeded = f"time limit of {self.time_limit:g} s reached"
            return True
        return False

    def spend(self) -> None:
        """Count one expansion; raise :class:`BudgetExceeded` when a limit is hit."""
        self.expansions += 1
        if self.max_expansions is not None and self.expansions > self.max_expansions:
            self.expansions = self.max_expansions
            self.exceeded = f"expansion budget of {self.max_expansions} exhausted"
            raise BudgetExceeded(self.exceeded)
        if (self.expansions & 3) == 0 and self.deadline < INF and self.time_up():
            raise BudgetExceeded(self.exceeded)


@dataclass(frozen=True)
class LegGoal:
    """One goal of a robot, resolved for the search.

    Attributes
    ----------
    cells : np.ndarray
        Flat indices of the acceptable cells (cell-centre goals).
    point : tuple of float or None
        Exact goal point when the goal is a point that is not a cell centre (then ``cells``
        holds its cell, used only for the heuristic).
    """

    cells: np.ndarray
    point: tuple[float, float] | None = None


@dataclass(frozen=True)
class SippOutcome:
    """Result of one single-robot search."""

    path: np.ndarray | None
    goal_times: tuple[float, ...]
    reason: str


def _neighbour_lists(
    grid: GridMap, radius: float
) -> list[list[tuple[int, float, float, float]]]:
    """Per flat cell, its grid-graph neighbours as ``(cell, length, x, y)`` tuples (``x, y``:
    the neighbour's centre, the same floats as :func:`_centre_lists`)."""
    g = grid.graph(radius)
    ptr = g.indptr.tolist()
    xs, ys = _centre_lists(grid)
    idx = g.indices.tolist()
    quads = [(v, d, xs[v], ys[v]) for v, d in zip(idx, g.data.tolist(), strict=True)]
    return [quads[ptr[i] : ptr[i + 1]] for i in range(len(ptr) - 1)]


def _centre_lists(grid: GridMap) -> tuple[list[float], list[float]]:
    h, w = grid.shape
    cs = grid.cell_size
    cols = np.tile(np.arange(w), h)
    rows = np.repeat(np.arange(h), w)
    return (((cols + 0.5) * cs).tolist(), ((rows + 0.5) * cs).tolist())


def _centre_arrays(grid: GridMap) -> tuple[np.ndarray, np.ndarray]:
    h, w = grid.shape
    cs = grid.cell_size
    cols = np.tile(np.arange(w), h)
    rows = np.repeat(np.arange(h), w)
    return (_readonly((cols + 0.5) * cs), _readonly((rows + 0.5) * cs))


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def _graph_arrays(grid: GridMap, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    g = grid.graph(radius)
    return (
        _readonly_copy(g.indptr, np.int64),
        _readonly_copy(g.indices, np.int64),
        _readonly_copy(g.data, np.float64),
    )


def _readonly_copy(a: np.ndarray, dtype: Any) -> np.ndarray:
    out = np.array(a, dtype=dtype, copy=True)
    out.setflags(write=False)
    return out


_CODES_REASON = {
    1: "no collision-free path given the higher-priority robots",
    4: "start is in collision with a higher-priority robot at t=0",
    5: "goal unreachable from the start",
}


def _search_compiled(
    grid: GridMap,
    radius: float,
    inv_speed: float,
    index: SegmentIndex,
    budget: Budget,
    any_angle: bool,
    wgt: float,
    start_loc: int,
    ncell: int,
    base_x: np.ndarray,
    base_y: np.ndarray,
    sx: list[float],
    sy: list[float],
    extra: dict[int, list[tuple[int, float, float, float]]],
    h_all: Sequence[Any],
    goal_sets: Sequence[set[int] | frozenset[int]],
    dwell: Sequence[float],
) -> SippOutcome:
    """The search loop of :func:`sipp`, run by :func:`maner_env.planning._sipp_jit.search`
    (same plans; see that module)."""
    from maner_env.planning import _sipp_jit as jit  # numba: loaded on first use

    xs = np.concatenate([base_x, np.asarray(sx, dtype=np.float64)])
    ys = np.concatenate([base_y, np.asarray(sy, dtype=np.float64)])
    n_loc = xs.shape[0]
    n_legs = len(h_all)
    h_arr = np.empty((n_legs, n_loc))
    goal_mask = np.zeros((n_legs, n_loc), dtype=np.bool_)
    for k in range(n_legs):
        h_arr[k] = np.asarray(h_all[k])
        goal_mask[k, list(goal_sets[k])] = True
    indptr, indices, gdata = grid.cached(
        "maner_env.planning.graph_arrays", radius, lambda r: _graph_arrays(grid, r)
    )
    counts = np.zeros(n_loc + 1, dtype=np.int64)
    for loc, links in extra.items():
        counts[loc + 1] = len(links)
    ext_ptr = np.cumsum(counts)
    ext_v = np.empty(int(ext_ptr[-1]), dtype=np.int64)
    ext_d = np.empty(int(ext_ptr[-1]))
    for loc, links in extra.items():
        a = int(ext_ptr[loc])
        for q, (v, d, _x, _y) in enumerate(links):
            ext_v[a + q] = v
            ext_d[a + q] = d
    segs = index.rows()
    h_, w_ = grid.shape
    deadline = budget.deadline
    if deadline < INF:  # the kernel's clock (CLOCK_MONOTONIC) may have another origin
        deadline = deadline - time.perf_counter() + jit.now(jit.CLOCK_MONOTONIC)
    code, exp, cl, cg, ck = jit.search(
        xs, ys, ncell, indptr, indices, gdata, ext_ptr, ext_v, ext_d, h_arr, goal_mask,
        np.asarray(dwell, dtype=np.float64), segs, float(index.bucket), float(index.pad),
        grid.clearance().ravel(), float(grid.cell_size), h_, w_, float(radius),
        float(radius - CONTACT_SLACK), float(inv_speed), bool(any_angle), float(wgt),
        int(start_loc), int(budget.expansions),
        -1 if budget.max_expansions is None else int(budget.max_expansions),
        deadline, jit.CLOCK_MONOTONIC,
    )
    budget.expansions = int(exp)
    if code == jit.EXPANSIONS:
        budget.exceeded = f"expansion budget of {budget.max_expansions} exhausted"
        raise BudgetExceeded(budget.exceeded)
    if code == jit.TIME_UP:
        budget.exceeded = f"time limit of {budget.time_limit:g} s reached"
        raise BudgetExceeded(budget.exceeded)
    if code != jit.FOUND:
        return SippOutcome(None, (), _CODES_REASON[int(code)])
    locs = cl.tolist()
    gs = cg.tolist()
    kinds = ck.tolist()
    nodes = [(locs[i], 0, 0, gs[i], i - 1, kinds[i]) for i in range(len(locs))]
    pts = dict(zip(locs, zip(xs[cl].tolist(), ys[cl].tolist(), strict=True), strict=True))
    return _reconstruct(len(nodes) - 1, nodes, pts.__getitem__, inv_speed)


def warm_up() -> None:
    """Load (or compile, on a fresh install) the numba kernels now, outside any time limit.

    :func:`~maner_env.planning.plan` calls this before it starts its clock; the first call in
    a process imports numba and loads the cached machine code (about a second; a first
    compile takes tens of seconds), later calls return at once. No-op on the pure-Python path.
    """
    if not jit_enabled():
        return
    from maner_env.planning import _sipp_jit as jit

    if jit.search.signatures:
        return
    # A tiny problem through the real code path, so every kernel gets the argument types
    # (dtypes, read-only flags) that planning calls give it.
    grid = GridMap(np.zeros((3, 4), dtype=bool), 1.0)
    index = SegmentIndex(4.0, 2.0)
    index.add(make_segment(0.0, 1.0, 3.5, 2.5, 3.5, 1.5, 0.4))
    index.add(make_segment(1.0, INF, 3.5, 1.5, 3.5, 1.5, 0.4))
    goal = LegGoal(cells=np.array([1], dtype=np.int64), point=(1.5, 0.6))
    sipp(grid, (0.5, 0.5), [goal, LegGoal(cells=np.array([8], dtype=np.int64))], [0.0, 0.0],
         0.4, 1.0, index, Budget(None, None))


def _heuristic_list(grid: GridMap, radius: float, cells: np.ndarray) -> np.ndarray:
    mask = np.zeros(grid.shape, dtype=bool)
    mask.flat[cells] = True
    return grid.distance_map(mask, radius).ravel()


def prepare(grid: GridMap, radius: float) -> None:
    """Build (and cache on ``grid``) everything the planner needs for robots of ``radius``.

    Planning calls build these lazily; call this once per map (per episode) to keep the
    one-off cost out of the first :func:`~maner_env.planning.plan` call and its time limit.
    With the numba kernels (the default, see :mod:`maner_env.planning._jit`) this also loads
    them (:func:`warm_up`) and builds the CSR arrays they read instead of the pure-Python
    path's per-cell neighbour lists.
    """
    grid.components(radius)
    if jit_enabled():
        warm_up()
        grid.cached("maner_env.planning.graph_arrays", radius, lambda r: _graph_arrays(grid, r))
        grid.cached("maner_env.planning.centre_arrays", 1.0, lambda _r: _centre_arrays(grid))
        return
    grid.cached(
        "maner_env.planning.neighbour_lists_xy", radius, lambda r: _neighbour_lists(grid, r)
    )
    grid.cached("maner_env.planning.centre_lists", 1.0, lambda _r: _centre_lists(grid))
    grid.cached(
        "maner_env.planning.clearance_list", 1.0, lambda _r: grid.clearance().ravel().tolist()
    )


def sipp(
    grid: GridMap,
    start: tuple[float, float],
    goals: Sequence[LegGoal],
    dwell: Sequence[float],
    radius: float,
    speed: float,
    index: SegmentIndex,
    budget: Budget,
    any_angle: bool = True,
    heuristic_weight: float = 1.0,
    dist_maps: Sequence[np.ndarray] | None = None,
) -> SippOutcome:
    """Plan one robot around the higher-priority robots in ``index``.

    Parameters
    ----------
    grid : GridMap
    start : (x, y)
        Start point (metres); the disc there must be clear of the static map.
    goals : sequence of LegGoal
        Goals in visiting order (at least one).
    dwell : sequence of float
        Seconds to stay still at each goal (same length as ``goals``).
    radius, speed : float
        Robot disc radius (m) and speed (m/s).
    index : SegmentIndex
        Higher-priority robots' timed segments.
    budget : Budget
        Shared expansion/time budget (raises :class:`BudgetExceeded`).
    any_angle : bool
        Theta*-style parent shortcuts.
    heuristic_weight : float
        ``f = g + w * h`` (``w >= 1``; 1 = optimal for the fixed priorities, up to any-angle).
    dist_maps : sequence of np.ndarray, optional
        Precomputed flat distance maps (metres) to each goal's cells.

    Returns
    -------
    SippOutcome
        ``path`` is a ``(K, 3)`` array of ``t, x, y`` rows or ``None`` with a ``reason``.
    """
    h_, w_ = grid.shape
    ncell = h_ * w_
    cs = grid.cell_size
    use_jit = jit_enabled()
    if use_jit:
        # Compiled search: centre coordinates as arrays (the same floats as the lists).
        base_x, base_y = grid.cached(
            "maner_env.planning.centre_arrays", 1.0, lambda _r: _centre_arrays(grid)
        )
    else:
        base_x, base_y = grid.cached(
            "maner_env.planning.centre_lists", 1.0, lambda _r: _centre_lists(grid)
        )
    free = grid.free_mask(radius).ravel()
    n_legs = len(goals)
    inv_speed = 1.0 / speed

    # ---------------------------------------------------------------- locations
    sx: list[float] = []  # coordinates of special (non-centre) locations
    sy: list[float] = []
    extra: dict[int, list[tuple[int, float, float, float]]] = {}

    def centre(loc: int) -> tuple[float, float]:
        if loc < ncell:
            return (base_x[loc], base_y[loc])
        return (sx[loc - ncell], sy[loc - ncell])

    def add_special(x: float, y: float) -> int:
        """A location at an exact point, linked both ways to nearby free cell centres."""
        cr = min(max(int(y // cs), 0), h_ - 1)
        cc = min(max(int(x // cs), 0), w_ - 1)
        cx, cy = (cc + 0.5) * cs, (cr + 0.5) * cs
        if abs(cx - x) < 1e-9 and abs(cy - y) < 1e-9 and free[cr * w_ + cc]:
            return cr * w_ + cc
        loc = ncell + len(sx)
        sx.append(x)
        sy.append(y)
        links: list[tuple[int, float, float, float]] = []
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                r, c = cr + dr, cc + dc
                if 0 <= r < h_ and 0 <= c < w_ and free[r * w_ + c]:
                    px, py = (c + 0.5) * cs, (r + 0.5) * cs
                    if grid.segment_clear((x, y), (px, py), radius):
                        v = r * w_ + c
                        d = math.hypot(px - x, py - y)
                        links.append((v, d, base_x[v], base_y[v]))
                        extra.setdefault(v, []).append((loc, d, x, y))
        extra[loc] = links
        return loc

    start_loc = add_special(float(start[0]), float(start[1]))
    goal_sets: list[set[int] | frozenset[int]] = []
    goal_arrays: list[np.ndarray] = []
    for goal in goals:
        if goal.point is not None:
            gl = add_special(goal.point[0], goal.point[1])
            goal_sets.append(frozenset((gl,)))
            goal_arrays.append(np.asarray(goal.cells, dtype=np.int64))
        else:
            cells = np.asarray(goal.cells, dtype=np.int64)
            goal_sets.append(frozenset(cells.tolist()))
            goal_arrays.append(cells)

    # ---------------------------------------------------------------- heuristic
    if dist_maps is None:
        dist_maps = [_heuristic_list(grid, radius, c) for c in goal_arrays]
    scale = (_ANY_ANGLE_SCALE if any_angle else 1.0) * inv_speed
    # Lower bound of the time from goal k's set to the end (next legs + their dwells).
    tail = [0.0] * n_legs
    for k in range(n_legs - 2, -1, -1):
        nxt = dist_maps[k + 1][goal_arrays[k]]
        hop = float(nxt.min()) if nxt.size else INF
        tail[k] = tail[k + 1] + dwell[k] + hop * scale
    # Flat float64 heuristic arrays read through memoryviews: indexing one yields a Python
    # float (as a list would) without converting the whole map to a list on every call.
    h_lists = [
        memoryview(np.ascontiguousarray(np.asarray(dm, dtype=np.float64) * scale + tail[k]))
        for k, dm in enumerate(dist_maps)
    ]
    wgt = float(heuristic_weight)
    if budget.deadline < INF and budget.time_up():
        raise BudgetExceeded(budget.exceeded)

    def heur(loc: int, leg: int) -> float:
        if loc < ncell:
            return h_lists[leg][loc]
        x, y = sx[loc - ncell], sy[loc - ncell]
        cr = min(max(int(y // cs), 0), h_ - 1)
        cc = min(max(int(x // cs), 0), w_ - 1)
        if loc in goal_sets[leg]:
            return tail[leg]
        base = h_lists[leg][cr * w_ + cc]
        if base == INF:
            # The point's own cell is blocked at this radius (a start off the cell centres,
            # in clutter): estimate through the free cells it links to.
            hl = h_lists[leg]
            base = min((hl[v] for v, *_ in extra.get(loc, ()) if v < ncell), default=INF)
        return max(tail[leg], base - cs * scale)

    # Every location's coordinates and heuristic in flat sequences (cell centres, then the
    # special points), so the hot loops index them without branching on ``loc < ncell``.
    xs = base_x + sx if not use_jit else []
    ys = base_y + sy if not use_jit else []
    if sx:
        h_all = [
            memoryview(
                np.concatenate(
                    [np.asarray(h_lists[k]), [heur(ncell + i, k) for i in range(len(sx))]]
                )
            )
            for k in range(n_legs)
        ]
    else:
        h_all = h_lists
    if use_jit:
        return _search_compiled(
            grid, radius, inv_speed, index, budget, any_angle, wgt, start_loc, ncell,
            base_x, base_y, sx, sy, extra, h_all, goal_sets, dwell,
        )
    nbr_lists: list[list[tuple[int, float, float, float]]] = grid.cached(
        "maner_env.planning.neighbour_lists_xy", radius, lambda r: _neighbour_lists(grid, r)
    )

    # ---------------------------------------------------------------- safe intervals
    rel = radius - CONTACT_SLACK
    iv_cache: dict[int, Sequence[tuple[float, float]]] = {}
    near_point = index.near_point

    def grown(segs: Sequence[Segment]) -> list[Segment]:
        """The segments with this search's contact distance folded in: field 6 becomes
        ``rr = rel + radius``, fields 7-10 the box grown by ``rr`` (``xmin - rr``, ``xmax + rr``,
        ``ymin - rr``, ``ymax + rr``: the same floats the tests computed inline), field 11
        ``rr * rr`` and field 12 the squared speed ``vx * vx + vy * vy``. Fields 0-5 are
        unchanged, so :func:`move_window_end` takes them as is."""
        out = []
        for s in segs:
            rr = rel + s[6]
            out.append(
                (s[0], s[1], s[2], s[3], s[4], s[5], rr,
                 s[7] - rr, s[8] + rr, s[9] - rr, s[10] + rr, rr * rr, s[4] * s[4] + s[5] * s[5])
            )
        return out

    # id(bucket list) -> its grown segments; the index (hence every bucket) is fixed during
    # the search, so the ids stay unique.
    grown_cache: dict[int, list[Segment]] = {}

    def near_grown(x: float, y: float) -> list[Segment]:
        bucket = near_point(x, y)
        gb = grown_cache.get(id(bucket))
        if gb is None:
            gb = grown(bucket)
            grown_cache[id(bucket)] = gb
        return gb

    def intervals(loc: int) -> Sequence[tuple[float, float]]:
        """Safe intervals of a location (cached); the stand windows are inlined from
        :func:`~maner_env.planning.constraints.stand_window` (same arithmetic)."""
        ivs = iv_cache.get(loc)
        if ivs is not None:
            return ivs
        x = xs[loc]
        y = ys[loc]
        wins = []
        for t0, t1, px, py, vx, vy, _rr, xlo, xhi, ylo, yhi, rr2, a in near_grown(x, y):
            # Outside the segment's box grown by rr: never within contact.
            if xlo > x or xhi < x or ylo > y or yhi < y:
                continue
            dx = px - x
            dy = py - y
            c = dx * dx + dy * dy - rr2
            if a == 0.0:
                if c < 0.0:
                    wins.append((t0, t1))
                continue
            b = dx * vx + dy * vy
            disc = b * b - a * c
            if disc <= 0.0:
                continue
            sq = math.sqrt(disc)
            lo = t0 + (-b - sq) / a
            hi = t0 + (-b + sq) / a
            if lo < t0:
                lo = t0
            if hi > t1:
                hi = t1
            if hi - lo <= _EPS_T:
                continue
            wins.append((lo, hi))
        if not wins:
            ivs = _ALWAYS
        else:
            wins.sort()
            ivs = []
            cur = 0.0
            for lo, hi in wins:
                if lo > cur + _EPS:
                    ivs.append((cur, lo))
                if hi > cur:
                    cur = hi
            if cur < INF:
                ivs.append((cur, INF))
        iv_cache[loc] = ivs
        return ivs

    step_max = math.sqrt(2.0) * cs + 1e-9
    window_end = move_window_end

    # id(bucket list) -> time_view of its grown segments (empty buckets: no view).
    bucket_cache: dict[int, tuple[TimeView, ...]] = {}
    # location -> the views of its bucket (saves the hash lookup of every grid move).
    src_view: dict[int, tuple[TimeView, ...]] = {}
    src_view_get = src_view.get
    # Long moves select their segments by time from every segment of the index (empty views
    # dropped: with none left, earliest() returns at once).
    all_by_time = tuple(
        (grown(segs), t0s, t1max) for segs, t0s, t1max in index.by_time() if segs
    )

    def earliest(
        ux: float, uy: float, vx: float, vy: float, tau: float, d: float, dhi: float,
        parts: Sequence[TimeView],
    ) -> float:
        """Earliest collision-free departure ``>= d`` and ``<= dhi`` (``INF`` if none).

        Only segments overlapping ``[d, d + tau]`` in time can forbid departing at ``d``; when
        some do, jump to the end of their forbidden windows and look again. ``parts`` are
        disjoint time views (:func:`~maner_env.planning.constraints.time_view`): only the
        slice of each whose time span can meet ``[d, d + tau]`` is scanned.
        """
        if not parts:
            return d if d <= dhi else INF
        ex, ey = ux + vx * tau, uy + vy * tau
        xmin, xmax = (ux, ex) if ux <= ex else (ex, ux)
        ymin, ymax = (uy, ey) if uy <= ey else (ey, uy)
        while d <= dhi:
            tend = d + tau
            nd = d
            for segs, t0s, t1max in parts:
                for seg in segs[bisect_right(t1max, d) : bisect_left(t0s, tend)]:
                    t0, t1, sx_, sy_, svx, svy, _rr, xlo, xhi, ylo, yhi, rr2, _a = seg
                    if t1 <= d:
                        continue
                    if xlo > xmax or xhi < xmin or ylo > ymax or yhi < ymin:
                        continue
                    # Does departing exactly at d collide? Closest approach of the two linear
                    # motions over their common time [ta, tb] (one clamped quadratic minimum).
                    ta = t0 if t0 > d else d
                    tb = t1 if t1 < tend else tend
                    ax_ = ux - d * vx - sx_ + t0 * svx
                    ay_ = uy - d * vy - sy_ + t0 * svy
                    wx = vx - svx
                    wy = vy - svy
                    ww = wx * wx + wy * wy
                    t = ta if ww == 0.0 else -(ax_ * wx + ay_ * wy) / ww
                    if t < ta:
                        t = ta
                    elif t > tb:
                        t = tb
                    qx = ax_ + t * wx
                    qy = ay_ + t * wy
                    if qx * qx + qy * qy >= rr2:
                        continue
                    we = window_end(ux, uy, vx, vy, tau, rr2, seg)
                    if we > nd:
                        nd = we
            if nd == d:
                return d
            if nd == INF:
                return INF
            d = nd
        return INF

    clear_list: list[float] = grid.cached(
        "maner_env.planning.clearance_list", 1.0, lambda _r: grid.clearance().ravel().tolist()
    )
    min_step = 0.25 * cs

    def line_of_sight(a: int, b: int) -> bool:
        """Swept-disc line of sight between two locations by sphere tracing (cached).

        At a point ``p`` of the segment in cell ``c``, ``clear(c) - |p - centre(c)|`` is a lower
        bound of p's distance to the obstacles (triangle inequality), so the disc is safe
        anywhere within ``bound - radius`` further along the line: jump there. The answer is
        conservative: a line that would pass closer than about ``min_step`` to touching an
        obstacle is refused (a few valid shortcuts along walls are lost, none is unsafe).
        """
        key = (a, b) if a < b else (b, a)
        res = los_cache.get(key)
        if res is not None:
            return res
        ax = xs[a]
        ay = ys[a]
        bx = xs[b]
        by = ys[b]
        length = hypot(bx - ax, by - ay)
        res = True
        if length > 0.0:
            ux = (bx - ax) / length
            uy = (by - ay) / length
            s_ = 0.0
            while True:
                px = ax + ux * s_
                py = ay + uy * s_
                r = int(py // cs)
                c = int(px // cs)
                if r < 0 or c < 0 or r >= h_ or c >= w_:
                    res = False
                    break
                if s_ >= length:
                    # At the endpoint (a free location): accepted whatever its bound.
                    break
                k = r * w_ + c
                # clear(c) - |p - centre(c)| - radius (xs, ys: the cell centres' floats)
                step = clear_list[k] - hypot(px - xs[k], py - ys[k]) - radius
                if step < min_step:
                    # Not provably clear here (and not at the endpoint).
                    res = False
                    break
                s_ += step
                if s_ > length:
                    s_ = length
        los_cache[key] = res
        return res

    los_cache: dict[tuple[int, int], bool] = {}
    hypot = math.hypot

    # ---------------------------------------------------------------- search
    ivs0 = intervals(start_loc)
    if not ivs0 or ivs0[0][0] > 0.0:
        return SippOutcome(None, (), "start is in collision with a higher-priority robot at t=0")
    # Nodes: (location, safe-interval index, leg, arrival time g, parent node, kind) with kind
    # 0 move, 1 goal (dwell) transition, 2 root.
    nodes: list[tuple[int, int, int, float, int, int]] = [(start_loc, 0, 0, 0.0, -1, 2)]
    best: dict[tuple[int, int, int], float] = {(start_loc, 0, 0): 0.0}
    closed: set[tuple[int, int, int]] = set()
    h0 = heur(start_loc, 0)
    if h0 == INF:
        return SippOutcome(None, (), "goal unreachable from the start")
    heap: list[tuple[Any, ...]] = [(wgt * h0, 0.0, 0)]
    push = heapq.heappush
    pop = heapq.heappop
    iv_get = iv_cache.get
    best_get = best.get
    spend = budget.spend
    # budget.spend() inlined on its fast path: when neither limit can trigger on this unit of
    # work, only the counter moves; otherwise spend() itself counts it (and may raise).
    max_exp = INF if budget.max_expansions is None else budget.max_expansions
    timed = budget.deadline < INF

    def arrivals(
        src: int, t_src: float, e_src: float, v: int, dist: float
    ) -> list[tuple[int, float]]:
        """Earliest arrival in each safe interval of ``v`` moving straight from ``src``."""
        tau = dist * inv_speed
        ux = xs[src]
        uy = ys[src]
        vxp = xs[v]
        vyp = ys[v]
        vx = (vxp - ux) / tau
        vy = (vyp - uy) / tau
        t_first = t_src + tau
        e_tau = e_src + tau
        res = []
        segs = None
        ivs = iv_get(v)
        if ivs is None:
            ivs = intervals(v)
        j = -1
        for js, je in ivs:
            j += 1
            if je < t_first:
                continue
            if js > e_tau:
                break
            dlo = t_src if js - tau < t_src else js - tau
            dhi = e_src if e_src < je - tau else je - tau
            if dhi < dlo:
                continue
            if segs is None:
                if dist > step_max:
                    # Long (any-angle) move: every segment whose time span meets the move's
                    # (no bucket walk along the line; the box test does the spatial part).
                    segs = all_by_time
                else:
                    # Grid move: the bucket of its start holds every segment that can come
                    # within contact of it (the hash's pad includes one grid move). Sort it
                    # by time once per search.
                    segs = src_view_get(src)
                    if segs is None:
                        bucket = near_point(ux, uy)
                        segs = bucket_cache.get(id(bucket))
                        if segs is None:
                            segs = (time_view(near_grown(ux, uy)),) if bucket else ()
                            bucket_cache[id(bucket)] = segs
                        src_view[src] = segs
            d = earliest(ux, uy, vx, vy, tau, dlo, dhi, segs)
            if d <= dhi:
                res.append((j, d + tau))
        return res

    # Deferred ("lazy") edges: expanding a node pushes each neighbour with an optimistic key
    # (arrival without any wait); its exact arrivals (dynamic obstacles, any-angle shortcut)
    # are computed only if that entry reaches the top of the queue. Heap entries are
    # ``(f, h, id)`` for nodes (``id >= 0``) and ``(f, h, -k, node, v, dist, t_opt)`` for the k-th
    # deferred edge (``-k < 0``; the unique third field decides every tie).
    n_edges = 0
    n_loc = ncell + len(sx)  # every location exists before the search starts
    via_cache: dict[int, list[tuple[int, float]]] = {}

    def evaluate(nid: int, v: int, dist: float) -> None:
        loc, iv, leg, g, par, kind = nodes[nid]
        hv = h_all[leg][v]
        # Theta*-style: try the parent's straight shortcut first; fall back to the move from
        # this node when the shortcut misses the first safe interval this move could reach.
        via_par: list[tuple[int, float]] = []
        if par >= 0 and kind == 0 and any_angle:
            # The shortcut depends only on (parent node, v), and a parent's children share
            # most neighbours: evaluate it once per pair.
            vk = par * n_loc + v
            cached_via = via_cache.get(vk)
            if cached_via is not None:
                via_par = cached_via
            else:
                ploc, piv, _pl, pg, _pp, _pk = nodes[par]
                if v != ploc:
                    res = los_cache.get((ploc, v) if ploc < v else (v, ploc))
                    if res is None:
                        res = line_of_sight(ploc, v)
                    if res:
                        via_par = arrivals(
                            ploc,
                            pg,
                            iv_cache[ploc][piv][1],
                            v,
                            hypot(xs[v] - xs[ploc], ys[v] - ys[ploc]),
                        )
                via_cache[vk] = via_par
        else:
            par = -1
        if via_par:
            # First safe interval of v still open when the move from this node could arrive.
            t_here = g + dist * inv_speed
            j_first = 0
            for _s, e_ in iv_cache[v]:
                if e_ >= t_here:
                    break
                j_first += 1
            else:
                j_first = -1
        if via_par and via_par[0][0] == j_first:
            cand = [(j, ta, par) for j, ta in via_par]
        else:
            e = iv_cache[loc][iv][1]
            cand = [(j, ta, nid) for j, ta in arrivals(loc, g, e, v, dist)]
            if via_par:
                have = {c[0]: i for i, c in enumerate(cand)}
                for j, ta in via_par:
                    i = have.get(j)
                    if i is None:
                        cand.append((j, ta, par))
                    elif ta <= cand[i][1] + _EPS:
                        cand[i] = (j, ta, par)
        for j, ta, parent in cand:
            k2 = (v, j, leg)
            if ta >= best_get(k2, INF) or k2 in closed:
                continue
            best[k2] = ta
            push(heap, (ta + wgt * hv, hv, len(nodes)))
            nodes.append((v, j, leg, ta, parent, 0))

    while heap:
        item = pop(heap)
        nid = item[2]
        if nid < 0:
            bx = budget.expansions + 1
            if bx > max_exp or (timed and not bx & 3):
                spend()
            else:
                budget.expansions = bx
            v = item[4]
            ivs = iv_get(v)
            if ivs is _ALWAYS:
                # One interval, open forever: the loop below with j = 0.
                k0 = (v, 0, nodes[item[3]][2])
                if k0 in closed or best_get(k0, INF) <= item[6]:
                    continue
            elif ivs is not None:
                # Exact skip: every safe interval of v still open at the optimistic arrival
                # t_opt is closed or already reached by t_opt, so the evaluation could not
                # push anything (its arrivals are >= t_opt). The pop still counts as work,
                # so budgets and plans are unchanged.
                t_opt = item[6]
                leg_v = nodes[item[3]][2]
                useless = True
                for j in range(len(ivs) - 1, -1, -1):
                    if ivs[j][1] < t_opt:
                        break
                    k0 = (v, j, leg_v)
                    if k0 not in closed and best_get(k0, INF) > t_opt:
                        useless = False
                        break
                if useless:
                    continue
            evaluate(item[3], v, item[5])
            continue
        loc, iv, leg, g, par, kind = nodes[nid]
        key = (loc, iv, leg)
        if key in closed:
            continue
        closed.add(key)
        bx = budget.expansions + 1
        if bx > max_exp or (timed and not bx & 3):
            spend()
        else:
            budget.expansions = bx
        e = iv_cache[loc][iv][1]
        if loc in goal_sets[leg]:
            if leg == n_legs - 1:
                if e == INF:
                    return _reconstruct(nid, nodes, centre, inv_speed)
            else:
                gt = g + dwell[leg]
                if gt <= e:
                    k2 = (loc, iv, leg + 1)
                    if gt < best_get(k2, INF):
                        hv = heur(loc, leg + 1)
                        if hv < INF:
                            best[k2] = gt
                            push(heap, (gt + wgt * hv, hv, len(nodes)))
                            nodes.append((loc, iv, leg + 1, gt, nid, 1))
        if loc < ncell:
            nb = nbr_lists[loc]
            more = extra.get(loc)
            if more:
                nb = nb + more
        else:
            nb = extra[loc]
        hl = h_all[leg]
        if not any_angle or kind != 0:
            par = -1
        if par >= 0:
            ploc = nodes[par][0]
            pg = nodes[par][3]
            px_ = xs[ploc]
            py_ = ys[ploc]
        else:
            pg = INF
        for v, dist, vx_, vy_ in nb:
            hv = hl[v]
            if hv == INF:
                continue
            t_opt = g + dist * inv_speed
            if pg < t_opt:
                t_par = pg + hypot(vx_ - px_, vy_ - py_) * inv_speed
                if t_par < t_opt:
                    t_opt = t_par
            ivs = iv_get(v)
            if ivs is _ALWAYS:
                # One interval, open forever (the general test below with j0 = 0).
                k0 = (v, 0, leg)
                if k0 in closed or best_get(k0, INF) <= t_opt:
                    continue
            elif ivs is not None:
                # v has been reached before (its safe intervals are known): skip the edge if
                # no interval is open at t_opt, or if only one is left and it cannot improve.
                # Unseen locations get their intervals computed only if the edge is evaluated.
                j0 = 0
                for _s, e_ in ivs:
                    if e_ >= t_opt:
                        break
                    j0 += 1
                else:
                    continue
                if j0 == len(ivs) - 1:
                    k0 = (v, j0, leg)
                    if k0 in closed or best_get(k0, INF) <= t_opt:
                        continue
            n_edges += 1
            push(heap, (t_opt + wgt * hv, hv, -n_edges, nid, v, dist, t_opt))
    return SippOutcome(None, (), "no collision-free path given the higher-priority robots")


def _first_interval(ivs: list[tuple[float, float]], t: float) -> int:
    """Index of the first safe interval that is still open at time ``t`` (-1 if none)."""
    for j, (_s, e) in enumerate(ivs):
        if e >= t:
            return j
    return -1


def _reconstruct(
    nid: int,
    nodes: list[tuple[int, int, int, float, int, int]],
    centre: Callable[[int], tuple[float, float]],
    inv_speed: float,
) -> SippOutcome:
    chain = []
    while nid >= 0:
        chain.append(nid)
        nid = nodes[nid][4]
    chain.reverse()
    rows: list[tuple[float, float, float]] = []
    goal_times: list[float] = []
    x0, y0 = centre(nodes[chain[0]][0])
    rows.append((0.0, x0, y0))
    for a, b in zip(chain[:-1], chain[1:], strict=True):
        xa, ya = centre(nodes[a][0])
        xb, yb = centre(nodes[b][0])
        gb = nodes[b][3]
        if nodes[b][5] == 1:
            goal_times.append(nodes[a][3])
            if gb > rows[-1][0] + _EPS:
                rows.append((gb, xb, yb))
            continue
        dep = gb - math.hypot(xb - xa, yb - ya) * inv_speed
        if dep > rows[-1][0] + _EPS:
            rows.append((dep, xa, ya))
        rows.append((gb, xb, yb))
    goal_times.append(nodes[chain[-1]][3])
    return SippOutcome(np.asarray(rows, dtype=np.float64), tuple(goal_times), "")
