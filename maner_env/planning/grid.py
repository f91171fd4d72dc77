"""Occupancy grids for disc robots: :class:`GridMap` and its cached per-radius machinery.

Conventions (shared by the whole package)
-----------------------------------------
* ``blocked`` is a bool ``(H, W)`` array, ``True`` = blocked.
* Cell ``(r, c)`` covers ``[c*s, (c+1)*s) x [r*s, (r+1)*s)`` in metres (``s`` = ``cell_size``)
  and is centred at ``((c + 0.5) * s, (r + 0.5) * s)``: ``x`` runs along columns, ``y`` along
  rows. Points are always ``(x, y)``; cells are always ``(row, col)``.
* Everything outside the grid counts as blocked (the arena border is a wall).
* A robot of radius ``rho`` may stand at a cell centre when its disc does not overlap any blocked
  cell square (touching is allowed) and stays inside the grid. That set of centres is the
  *free mask* for ``rho``; its complement is the map *inflated* by ``rho``. Robots move between
  free cell centres along the 8-connected grid without corner cutting (a diagonal move needs
  both orthogonal neighbours free); such moves keep the whole disc off the blocked cells.

Per-radius products (inflated mask, CSR grid graph, connected components) are computed on first
use and cached *on the instance* (never in module globals), so a ``GridMap`` built once per
episode makes every later query cheap. Treat ``GridMap`` as immutable: its ``blocked`` array is
a read-only copy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.ndimage as ndi
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from maner_env.planning._jit import jit_enabled

__all__ = ["GridMap"]

# Slack used when comparing a disc against a cell square (robots may touch obstacles).
_TOUCH_EPS = 1e-9


def _check_radius(radius: float, name: str = "radius") -> float:
    radius = float(radius)
    if not math.isfinite(radius) or radius <= 0:
        raise ValueError(f"{name} must be a finite float > 0, got {radius!r}")
    return radius


def _radius_key(radius: float) -> float:
    # Radii that agree to 1e-12 m share one cache entry.
    return round(radius, 12)


class GridMap:
    """A static occupancy grid with cached planning machinery for disc robots.

    Parameters
    ----------
    blocked : np.ndarray
        ``(H, W)`` bool array, ``True`` = blocked. Copied and made read-only.
    cell_size : float, default 1.0
        Side of a cell in metres (``1.0`` for MovingAI-style MAPF grids).

    Raises
    ------
    ValueError
        If ``blocked`` is not a 2-D bool array with at least one cell, or ``cell_size`` is not a
        finite positive float.

    Examples
    --------
    >>> import numpy as np
    >>> g = GridMap(np.zeros((4, 6), dtype=bool), cell_size=0.5)
    >>> g.point_to_cell([(0.3, 1.2)]).tolist()
    [[2, 0]]
    >>> round(g.path_length((0.25, 0.25), (2.75, 0.25), radius=0.2), 3)
    2.5
    """

    def __init__(self, blocked: np.ndarray, cell_size: float = 1.0) -> None:
        arr = np.asarray(blocked)
        if arr.dtype != np.bool_:
            raise ValueError(
                f"blocked must be a bool array (True = blocked), got dtype {arr.dtype}"
            )
        if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
            raise ValueError(f"blocked must be a non-empty 2-D (H, W) array, got shape {arr.shape}")
        cell_size = float(cell_size)
        if not math.isfinite(cell_size) or cell_size <= 0:
            raise ValueError(f"cell_size must be a finite float > 0, got {cell_size!r}")
        self._blocked = np.array(arr, dtype=bool, copy=True)
        self._blocked.setflags(write=False)
        self._cell_size = cell_size
        self._cache: dict[tuple[str, float], Any] = {}

    # ------------------------------------------------------------------ basic geometry
    @property
    def blocked(self) -> np.ndarray:
        """The read-only ``(H, W)`` bool occupancy (``True`` = blocked)."""
        return self._blocked

    @property
    def cell_size(self) -> float:
        """Side of a cell in metres."""
        return self._cell_size

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)``: rows, columns."""
        return (int(self._blocked.shape[0]), int(self._blocked.shape[1]))

    @property
    def height(self) -> int:
        """Number of rows ``H``."""
        return self.shape[0]

    @property
    def width(self) -> int:
        """Number of columns ``W``."""
        return self.shape[1]

    @property
    def extent(self) -> tuple[float, float]:
        """``(W * cell_size, H * cell_size)``: the map size in metres along ``x`` and ``y``."""
        return (self.width * self._cell_size, self.height * self._cell_size)

    def __repr__(self) -> str:
        return (
            f"GridMap(shape={self.shape}, cell_size={self._cell_size}, "
            f"blocked={int(self._blocked.sum())} cells)"
        )

    @staticmethod
    def _as_points(points: Any, name: str) -> np.ndarray:
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim == 1:
            pts = pts.reshape(1, -1)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"{name} must be an (x, y) point or an (N, 2) array, got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError(f"{name} must be finite, got {pts.tolist()}")
        return pts

    def contains(self, points: Any) -> np.ndarray:
        """Whether each ``(x, y)`` point lies inside the map rectangle.

        Returns
        -------
        np.ndarray
            ``(N,)`` bool.
        """
        pts = self._as_points(points, "points")
        w, h = self.extent
        return (pts[:, 0] >= 0) & (pts[:, 0] < w) & (pts[:, 1] >= 0) & (pts[:, 1] < h)

    def point_to_cell(self, points: Any) -> np.ndarray:
        """Cells ``(row, col)`` containing the ``(x, y)`` points.

        Parameters
        ----------
        points : array_like
            One ``(x, y)`` point or an ``(N, 2)`` array, metres.

        Returns
        -------
        np.ndarray
            ``(N, 2)`` int64 ``(row, col)``.

        Raises
        ------
        ValueError
            If a point is not finite or lies outside ``[0, W*s) x [0, H*s)``.
        """
        pts = self._as_points(points, "points")
        inside = self.contains(pts)
        if not np.all(inside):
            bad = pts[~inside][0].tolist()
            w, h = self.extent
            raise ValueError(f"points must lie inside [0, {w}) x [0, {h}) metres, got {bad}")
        cells = np.floor(pts[:, ::-1] / self._cell_size).astype(np.int64)
        # Guard against floating rounding at the upper edge.
        np.clip(cells[:, 0], 0, self.height - 1, out=cells[:, 0])
        np.clip(cells[:, 1], 0, self.width - 1, out=cells[:, 1])
        return cells

    def cell_to_point(self, cells: Any) -> np.ndarray:
        """Centres ``(x, y)`` in metres of the ``(row, col)`` cells.

        Returns
        -------
        np.ndarray
            ``(N, 2)`` float64.
        """
        c = np.asarray(cells, dtype=np.int64)
        if c.ndim == 1:
            c = c.reshape(1, -1)
        if c.ndim != 2 or c.shape[1] != 2:
            raise ValueError(f"cells must be a (row, col) pair or an (N, 2) array, got {c.shape}")
        return (c[:, ::-1].astype(np.float64) + 0.5) * self._cell_size

    def cell_index(self, cells: Any) -> np.ndarray:
        """Flat (row-major) node indices ``row * W + col`` of ``(row, col)`` cells."""
        c = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        return c[:, 0] * self.width + c[:, 1]

    def point_to_index(self, points: Any) -> np.ndarray:
        """Flat node indices of the cells containing the ``(x, y)`` points."""
        return self.cell_index(self.point_to_cell(points))

    def index_to_point(self, index: Any) -> np.ndarray:
        """Centres ``(x, y)`` of flat node indices; ``(N, 2)`` float64."""
        idx = np.asarray(index, dtype=np.int64).reshape(-1)
        rows, cols = np.divmod(idx, self.width)
        return np.stack([(cols + 0.5) * self._cell_size, (rows + 0.5) * self._cell_size], axis=1)

    @property
    def cell_centers_x(self) -> np.ndarray:
        """``(W,)`` x coordinate of each column's centres."""
        return (np.arange(self.width) + 0.5) * self._cell_size

    @property
    def cell_centers_y(self) -> np.ndarray:
        """``(H,)`` y coordinate of each row's centres."""
        return (np.arange(self.height) + 0.5) * self._cell_size

    # ------------------------------------------------------------------ per-radius machinery
    def _cached(self, kind: str, radius: float, build: Any) -> Any:
        key = (kind, _radius_key(radius))
        value = self._cache.get(key)
        if value is None:
            value = build(radius)
            self._cache[key] = value
        return value

    def cached(self, name: str, radius: float, build: Any) -> Any:
        """Per-instance cache for derived per-radius data (for the planner and label code).

        Parameters
        ----------
        name : str
            Name of the product; use a module-qualified name (``"mypkg.thing"``) so that
            different users never collide. Names without a dot are reserved for ``GridMap``.
        radius : float
            Robot radius the product depends on (use ``1.0`` if it does not).
        build : callable
            ``build(radius) -> value``, called once on a cache miss. The value should be
            treated as immutable by everyone who reads it.

        Returns
        -------
        Any
            The cached value.
        """
        if "." not in name:
            raise ValueError(f"name must be module-qualified (contain a '.'), got {name!r}")
        return self._cached(name, float(radius), build)

    def clear_cache(self) -> None:
        """Drop every cached per-radius product (inflation, graph, components)."""
        self._cache.clear()

    def inflated(self, radius: float) -> np.ndarray:
        """Cells whose centre a robot of ``radius`` cannot occupy (read-only, cached).

        A cell is inflated-blocked when a disc of ``radius`` at its centre overlaps (more than
        touches) a blocked cell square or leaves the grid, i.e. when
        ``clearance() < radius``.

        Parameters
        ----------
        radius : float
            Robot radius in metres, > 0.

        Returns
        -------
        np.ndarray
            ``(H, W)`` bool, ``True`` = the robot centre may not be there.
        """
        radius = _check_radius(radius)
        return self._cached(
            "inflated", radius, lambda r: _readonly(self.clearance() < r - _TOUCH_EPS)
        )

    def free_mask(self, radius: float) -> np.ndarray:
        """``~inflated(radius)``: cells whose centre a robot of ``radius`` may occupy (cached)."""
        radius = _check_radius(radius)
        return self._cached("free", radius, lambda r: _readonly(~self.inflated(r)))

    def clearance(self) -> np.ndarray:
        """Distance in metres from each cell centre to the nearest blocked square or the border.

        Exact, from one Euclidean distance transform (scipy.ndimage) over the lattice of
        half-cell corners. Cached; ``0`` on blocked cells.

        Returns
        -------
        np.ndarray
            ``(H, W)`` float64.
        """
        return self._cached("clearance", 1.0, lambda _r: self._build_clearance())

    def _build_clearance(self) -> np.ndarray:
        # Split every cell into 2x2 half-cells. Cell centres and all square edges then lie on
        # the lattice of half-cell corners, and the nearest point of an axis-aligned square to a
        # lattice point is a lattice point, so the exact distance from a centre to the blocked
        # squares (and the border) is the Euclidean distance transform over the corner lattice
        # where a corner is "blocked" if it touches a blocked half-cell.
        s = self._cell_size
        if jit_enabled():
            from maner_env.planning import _grid_jit  # numba: loaded on first use

            d2 = _grid_jit.corner_sq_distance(self._blocked)
            out = np.sqrt(d2.astype(np.float64)) * (0.5 * s)
            out[self._blocked] = 0.0
            out.setflags(write=False)
            return out
        up = np.kron(self._blocked, np.ones((2, 2), dtype=bool))
        up = np.pad(up, 1, mode="constant", constant_values=True)
        touch = up[:-1, :-1] | up[1:, :-1] | up[:-1, 1:] | up[1:, 1:]
        edt = ndi.distance_transform_edt(~touch) * (0.5 * s)
        # Cell (r, c) centre = corner (2r + 1, 2c + 1).
        out = np.ascontiguousarray(edt[1::2, 1::2], dtype=np.float64)
        out[self._blocked] = 0.0
        out.setflags(write=False)
        return out

    def graph(self, radius: float) -> sp.csr_matrix:
        """The 8-connected grid graph over free cells for ``radius`` (CSR, cached).

        Nodes are flat cell indices ``row * W + col`` (all ``H*W`` cells; blocked ones have no
        edges). Axis moves cost ``cell_size``, diagonal moves ``sqrt(2) * cell_size`` and need
        both orthogonal neighbours free (no corner cutting). The matrix is symmetric.

        Returns
        -------
        scipy.sparse.csr_matrix
            ``(H*W, H*W)`` float64 edge weights in metres.
        """
        radius = _check_radius(radius)
        return self._cached("graph", radius, self._build_graph)

    def _build_graph(self, radius: float) -> sp.csr_matrix:
        free = self.free_mask(radius)
        h, w = self.shape
        s = self._cell_size
        if jit_enabled():
            from maner_env.planning import _grid_jit  # numba: loaded on first use

            indptr, indices, data = _grid_jit.grid_graph(free, s)
            return sp.csr_matrix((data, indices, indptr), shape=(h * w, h * w))
        idx = np.arange(h * w, dtype=np.int64).reshape(h, w)
        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        vals: list[np.ndarray] = []

        def add(a: np.ndarray, b: np.ndarray, cost: float) -> None:
            rows.extend((a, b))
            cols.extend((b, a))
            vals.extend((np.full(a.size, cost), np.full(a.size, cost)))

        # right and down
        m = free[:, :-1] & free[:, 1:]
        add(idx[:, :-1][m], idx[:, 1:][m], s)
        m = free[:-1, :] & free[1:, :]
        add(idx[:-1, :][m], idx[1:, :][m], s)
        # diagonals, no corner cutting
        d = math.sqrt(2.0) * s
        core = free[:-1, :-1] & free[1:, 1:] & free[:-1, 1:] & free[1:, :-1]
        add(idx[:-1, :-1][core], idx[1:, 1:][core], d)
        add(idx[:-1, 1:][core], idx[1:, :-1][core], d)
        n = h * w
        if rows:
            r = np.concatenate(rows)
            c = np.concatenate(cols)
            v = np.concatenate(vals)
        else:  # pragma: no cover - empty concatenation guard
            r = c = np.zeros(0, dtype=np.int64)
            v = np.zeros(0)
        g = sp.csr_matrix((v, (r, c)), shape=(n, n))
        g.sort_indices()
        return g

    def components(self, radius: float) -> np.ndarray:
        """Connected components of the free cells for ``radius`` (cached).

        Returns
        -------
        np.ndarray
            ``(H, W)`` int32 labels, ``0`` on inflated-blocked cells, ``1..K`` otherwise. Two
            free cells share a label iff a robot can drive between them (4-connectivity is
            exact here since diagonal moves need both orthogonal neighbours free).
        """
        radius = _check_radius(radius)
        return self._cached("components", radius, self._build_components)

    def _build_components(self, radius: float) -> np.ndarray:
        labels, _ = ndi.label(self.free_mask(radius))
        labels = labels.astype(np.int32)
        labels.setflags(write=False)
        return labels

    # ------------------------------------------------------------------ distances
    def _sources_to_indices(self, sources: Any, radius: float, name: str) -> np.ndarray:
        src = np.asarray(sources)
        if src.dtype == np.bool_:
            if src.shape != self.shape:
                raise ValueError(f"{name} mask must have shape {self.shape}, got {src.shape}")
            idx = np.flatnonzero(src & self.free_mask(radius))
        else:
            idx = self.point_to_index(self._as_points(src, name))
        return idx

    def distance_map(self, sources: Any, radius: float) -> np.ndarray:
        """Shortest driving distance (metres) from the nearest source to every cell.

        Parameters
        ----------
        sources : array_like
            One ``(x, y)`` point, an ``(N, 2)`` array of points (each stands for its cell), or an
            ``(H, W)`` bool mask of source cells (only free cells are used).
        radius : float
            Robot radius in metres.

        Returns
        -------
        np.ndarray
            ``(H, W)`` float64; ``inf`` where unreachable (including every inflated-blocked cell
            that is not itself a source). A source in an inflated-blocked cell reaches nothing
            but itself.
        """
        radius = _check_radius(radius)
        idx = self._sources_to_indices(sources, radius, "sources")
        if idx.size == 0:
            return np.full(self.shape, np.inf)
        if jit_enabled():
            from maner_env.planning import _grid_jit  # numba: loaded on first use

            g = self.graph(radius)
            d = _grid_jit.dijkstra_min(g.indptr, g.indices, g.data, idx.astype(np.int64))
            return d.reshape(self.shape)
        d = dijkstra(self.graph(radius), directed=True, indices=idx, min_only=True)
        return np.asarray(d, dtype=np.float64).reshape(self.shape)

    def distance_maps(self, points: Any, radius: float) -> np.ndarray:
        """One distance map per source point: ``(N, H, W)`` float64 (``inf`` = unreachable)."""
        radius = _check_radius(radius)
        pts = self._as_points(points, "points")
        idx = self.point_to_index(pts)
        if idx.size == 0:
            return np.zeros((0, *self.shape))
        d = dijkstra(self.graph(radius), directed=True, indices=idx)
        return np.asarray(d, dtype=np.float64).reshape(len(idx), *self.shape)

    def path_lengths(self, a_points: Any, b_points: Any, radius: float) -> np.ndarray:
        """Matrix of shortest-path ("A*") distances between two point sets, metres.

        Each point stands for the cell containing it; the distance runs between cell centres
        on the 8-connected graph. ``inf`` where no path exists (e.g. a point in an
        inflated-blocked cell, or different components).

        Returns
        -------
        np.ndarray
            ``(len(a_points), len(b_points))`` float64.
        """
        radius = _check_radius(radius)
        a = self.point_to_index(self._as_points(a_points, "a_points"))
        b = self.point_to_index(self._as_points(b_points, "b_points"))
        if a.size == 0 or b.size == 0:
            return np.zeros((a.size, b.size))
        # Run Dijkstra from the smaller side (the graph is symmetric).
        if a.size <= b.size:
            d = dijkstra(self.graph(radius), directed=True, indices=a)
            return np.asarray(d[:, b], dtype=np.float64)
        d = dijkstra(self.graph(radius), directed=True, indices=b)
        return np.asarray(d[:, a].T, dtype=np.float64)

    def path_length(self, a: Sequence[float], b: Sequence[float], radius: float) -> float:
        """Shortest-path distance between two points (see :meth:`path_lengths`)."""
        return float(self.path_lengths([a], [b], radius)[0, 0])

    def octile_distance(self, a: Any, b: Any) -> np.ndarray:
        """Obstacle-free 8-connected grid distance between the cells of two point sets.

        Returns an ``(N,)`` array for equal-length point arrays (a lower bound of
        :meth:`path_lengths`' diagonal).
        """
        ca = self.point_to_cell(a)
        cb = self.point_to_cell(b)
        d = np.abs(ca - cb)
        lo, hi = d.min(axis=1), d.max(axis=1)
        return ((hi - lo) + math.sqrt(2.0) * lo) * self._cell_size

    # ------------------------------------------------------------------ goal regions
    def reach_region(
        self,
        point: Sequence[float],
        reach: float,
        radius: float,
        min_distance: float = 0.0,
    ) -> np.ndarray:
        """Region goal: free cells whose centre lies within ``reach`` of ``point``.

        This is how the env says "get within reach of this object": any cell of the mask is an
        acceptable goal for the planner.

        Parameters
        ----------
        point : (x, y)
            Centre in metres (need not be free nor inside the map).
        reach : float
            Largest centre distance in metres, > 0.
        radius : float
            Robot radius; only cells free for it are kept.
        min_distance : float, default 0.0
            Smallest centre distance (gives an annulus), ``0 <= min_distance < reach``.

        Returns
        -------
        np.ndarray
            ``(H, W)`` bool mask (may be empty when nothing is reachable).
        """
        radius = _check_radius(radius)
        reach = _check_radius(reach, "reach")
        min_distance = float(min_distance)
        if not (math.isfinite(min_distance) and 0.0 <= min_distance < reach):
            raise ValueError(f"min_distance must be in [0, reach={reach}), got {min_distance!r}")
        p = self._as_points(point, "point")[0]
        dx = self.cell_centers_x - p[0]
        dy = self.cell_centers_y - p[1]
        d2 = dy[:, None] ** 2 + dx[None, :] ** 2
        mask = (d2 <= reach * reach) & (d2 >= min_distance * min_distance)
        return mask & self.free_mask(radius)

    # ------------------------------------------------------------------ line of sight
    def segment_clear(self, p: Sequence[float], q: Sequence[float], radius: float) -> bool:
        """Whether a disc of ``radius`` swept from ``p`` to ``q`` stays off blocked cells.

        Exact test: the capsule around segment ``pq`` must not overlap (beyond touching) any
        blocked cell square, and must stay inside the map rectangle.

        Returns
        -------
        bool
        """
        radius = _check_radius(radius)
        return _segment_clear(self._blocked, self._cell_size, p, q, radius)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def _segment_clear(
    blocked: np.ndarray, s: float, p: Sequence[float], q: Sequence[float], radius: float
) -> bool:
    px, py = float(p[0]), float(p[1])
    qx, qy = float(q[0]), float(q[1])
    h, w = blocked.shape
    lim = radius - _TOUCH_EPS
    if min(px, qx) < lim or min(py, qy) < lim:
        return False
    if max(px, qx) > w * s - lim or max(py, qy) > h * s - lim:
        return False
    c0 = max(int(math.floor((min(px, qx) - radius) / s)), 0)
    c1 = min(int(math.floor((max(px, qx) + radius) / s)), w - 1)
    r0 = max(int(math.floor((min(py, qy) - radius) / s)), 0)
    r1 = min(int(math.floor((max(py, qy) + radius) / s)), h - 1)
    sub = blocked[r0 : r1 + 1, c0 : c1 + 1]
    if not sub.any():
        return True
    rr, cc = np.nonzero(sub)
    x0 = (cc + c0) * s
    y0 = (rr + r0) * s
    return bool(np.all(_segment_box_distance(px, py, qx, qy, x0, y0, x0 + s, y0 + s) >= lim))


def _segment_box_distance(
    px: float,
    py: float,
    qx: float,
    qy: float,
    x0: np.ndarray,
    y0: np.ndarray,
    x1: np.ndarray,
    y1: np.ndarray,
) -> np.ndarray:
    """Distance between segment ``pq`` and each axis-aligned box ``[x0,x1] x [y0,y1]``.

    The minimum of the convex function ``dist(p + t (q - p), box)`` over ``t in [0, 1]``
    is found exactly by checking the segment endpoints, the box corners projected onto the
    segment, and intersection (distance 0) via a slab test.
    """

    def point_box(x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        dx = np.maximum(np.maximum(x0 - x, x - x1), 0.0)
        dy = np.maximum(np.maximum(y0 - y, y - y1), 0.0)
        return np.hypot(dx, dy)

    best = np.minimum(point_box(px, py), point_box(qx, qy))
    vx, vy = qx - px, qy - py
    vv = vx * vx + vy * vy
    if vv > 0:
        for cx, cy in ((x0, y0), (x0, y1), (x1, y0), (x1, y1)):
            t = np.clip(((cx - px) * vx + (cy - py) * vy) / vv, 0.0, 1.0)
            best = np.minimum(best, np.hypot(px + t * vx - cx, py + t * vy - cy))
        # Slab test: does the segment intersect the box?
        with np.errstate(divide="ignore", invalid="ignore"):
            tmin = np.zeros_like(x0, dtype=np.float64)
            tmax = np.ones_like(x0, dtype=np.float64)
            for lo, hi, o, v in ((x0, x1, px, vx), (y0, y1, py, vy)):
                if v == 0.0:
                    outside = (o < lo) | (o > hi)
                    tmax = np.where(outside, -1.0, tmax)
                else:
                    t1 = (lo - o) / v
                    t2 = (hi - o) / v
                    tmin = np.maximum(tmin, np.minimum(t1, t2))
                    tmax = np.minimum(tmax, np.maximum(t1, t2))
        best = np.where(tmin <= tmax, 0.0, best)
    return best
