"""Random scenes with a feasibility guarantee: :func:`generate_scene` (paper IV-A).

One call draws an episode from an :class:`~maner_env.config.EnvConfig`:

1. **Episode values** (:meth:`EnvConfig.sample`): arena side, number of obstacles, the task
   (``"mixed"`` draws shuffle/sort/random 40/30/30). Floor grey uniform in
   :data:`~maner_env.palette.FLOOR_GRAY_RANGE`.
2. **Obstacles**: ``n_obstacles`` shapes from :data:`OBSTACLE_KINDS` (box, disc as a 16-gon,
   triangle, L, T, thin wall), sizes scaled by ``arena_size / 5``, random rotation, fully inside
   the arena. Each is a union of convex counter-clockwise polygons (pymunk-ready). Obstacles
   may touch or overlap a little (heavy stacking is avoided), so corridors and pockets arise.
3. **Occupancy**: ``W = H = floor(arena_size / cell_size)`` cells; cell ``(r, c)`` is centred
   at ``((c + .5) * cs, (r + .5) * cs)`` and is blocked iff an obstacle polygon covers its
   centre. The grid never extends past the arena (a sliver narrower than one cell along the
   far borders is outside the grid, which the planner treats as wall).
4. **Robots** (0.4 m discs) in the largest free component of the static map inflated by the
   robot radius (:meth:`GridMap.components`), at least ``radius + ROBOT_CLEARANCE`` from every
   obstacle polygon and the border, ``2 * radius + ROBOT_CLEARANCE`` apart, random headings.
5. **Objects** (0.1 m discs): colour classes balanced (counts differ by at most one, which
   class gets the extra is random), rendered colour = class RGB + Gaussian noise of std
   :data:`~maner_env.palette.OBJECT_COLOR_NOISE_STD` per channel. Centres keep ``2 *
   object_radius`` from obstacle polygons and the border (one object radius of free gap),
   ``2 * object_radius + OBJECT_GAP`` from each other and ``radius + object_radius +
   ROBOT_CLEARANCE`` from robots.
6. **Targets** by task (same placement rules as objects, targets apart from each other):

   * ``shuffle``: targets are the objects' own initial positions, permuted so that as many
     positions as possible (all, for balanced colours and ``N >= 2``) must receive an object of
     a *different* colour: every goal starts occupied by a wrong object (non-monotone). With a
     single object shuffle is degenerate and falls back to a random target.
   * ``sort``: each colour class is arranged in one compact pattern (a row, a block or an arc
     with spacing :data:`SORT_SPACING`) at a random free place, clusters at least
     :data:`SORT_CLUSTER_GAP` apart.
   * ``random``: targets at random free places; target colours are a permutation of the
     object colours.

**Feasibility guarantee.** Every object and every target has a non-empty reach region
(``grid.reach_region(point, robot.reach, robot.radius)``) that intersects the free component
that holds the robots, so some robot (in fact every robot) can drive within reach of it in the
static map. Candidates are rejection-sampled in vectorized batches; when a scene cannot be
completed (e.g. obstacles leave too little room) the whole scene is redrawn, at most
:data:`MAX_SCENE_ATTEMPTS` times, then a ``RuntimeError`` explains what did not fit.

Same config + same generator state -> bit-identical scene.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from maner_env.config import EnvConfig, EpisodeSpec
from maner_env.palette import FLOOR_GRAY_RANGE, OBJECT_CLASS_RGB, OBJECT_COLOR_NOISE_STD
from maner_env.planning import GridMap
from maner_env.robot import RobotSpec
from maner_env.scene import Obstacle, Scene

#: Obstacle shape families, drawn uniformly.
OBSTACLE_KINDS: tuple[str, ...] = ("box", "disc", "triangle", "L", "T", "wall")

#: Extra free gap (m) between robots and obstacles/border/objects/other robots at the start.
ROBOT_CLEARANCE: float = 0.03

#: Extra free gap (m) between two objects' (or two targets') discs.
OBJECT_GAP: float = 0.05

#: Centre spacing (m) of the targets inside a ``sort`` pattern.
SORT_SPACING: float = 0.18

#: Smallest distance (m) between targets of different ``sort`` clusters.
SORT_CLUSTER_GAP: float = 0.4

#: Whole-scene redraws before :func:`generate_scene` gives up.
MAX_SCENE_ATTEMPTS: int = 50

#: Vertices of the polygon that stands for a disc obstacle.
DISC_VERTICES: int = 16

_SORT_PATTERNS: tuple[str, ...] = ("row", "block", "arc")


class SamplingError(Exception):
    """One draw could not be completed (no room for the points asked for); redraw."""


# ---------------------------------------------------------------------------------- shapes
def _ccw(poly: np.ndarray) -> np.ndarray:
    x, y = poly[:, 0], poly[:, 1]
    area2 = float(x[:-1] @ y[1:] - x[1:] @ y[:-1] + x[-1] * y[0] - x[0] * y[-1])
    return poly if area2 > 0 else poly[::-1].copy()


def _rect(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


def _shape_parts(kind: str, scale: float, rng: np.random.Generator) -> list[np.ndarray]:
    """Convex parts of one obstacle in its local frame (roughly centred on the origin)."""
    u = rng.uniform
    if kind == "box":
        w, h = u(0.25, 0.9) * scale, u(0.25, 0.9) * scale
        return [_rect(-w / 2, -h / 2, w / 2, h / 2)]
    if kind == "disc":
        r = u(0.15, 0.45) * scale
        a = np.arange(DISC_VERTICES) * (2 * np.pi / DISC_VERTICES)
        return [np.stack([r * np.cos(a), r * np.sin(a)], axis=1)]
    if kind == "triangle":
        r = u(0.3, 0.6) * scale
        a = np.arange(3) * (2 * np.pi / 3) + u(-0.35, 0.35, 3)
        rr = r * u(0.75, 1.0, 3)
        return [np.stack([rr * np.cos(a), rr * np.sin(a)], axis=1)]
    if kind == "L":
        a, b, t = u(0.5, 1.1) * scale, u(0.5, 1.1) * scale, u(0.15, 0.3) * scale
        cx, cy = a / 3, b / 3
        return [_rect(-cx, -cy, a - cx, t - cy), _rect(-cx, -cy, t - cx, b - cy)]
    if kind == "T":
        a, b, t = u(0.6, 1.2) * scale, u(0.4, 0.9) * scale, u(0.15, 0.3) * scale
        top = _rect(-a / 2, b / 2 - t, a / 2, b / 2)
        stem = _rect(-t / 2, -b / 2, t / 2, b / 2 - t + 1e-3)
        return [top, stem]
    if kind == "wall":
        length, t = u(0.8, 1.8) * scale, u(0.08, 0.14) * scale
        return [_rect(-length / 2, -t / 2, length / 2, t / 2)]
    raise ValueError(f"kind must be one of {OBSTACLE_KINDS}, got {kind!r}")


def _make_obstacles(n: int, arena: float, rng: np.random.Generator) -> tuple[Obstacle, ...]:
    scale = arena / 5.0
    obstacles: list[Obstacle] = []
    centres = np.zeros((0, 2))
    radii = np.zeros(0)
    for _ in range(n):
        kind = OBSTACLE_KINDS[int(rng.integers(len(OBSTACLE_KINDS)))]
        parts = _shape_parts(kind, scale, rng)
        th = rng.uniform(-np.pi, np.pi)
        c, s = math.cos(th), math.sin(th)
        rot = np.array([[c, -s], [s, c]])
        parts = [p @ rot.T for p in parts]
        allv = np.concatenate(parts)
        lo, hi = allv.min(axis=0), allv.max(axis=0)
        bound = float(np.linalg.norm(allv, axis=1).max())
        span_lo, span_hi = -lo, arena - hi
        if np.any(span_hi <= span_lo):  # too big for this arena: shrink it to fit
            f = 0.95 * arena / float((hi - lo).max())
            parts = [p * f for p in parts]
            lo, hi, bound = lo * f, hi * f, bound * f
            span_lo, span_hi = -lo, arena - hi
        # A few tries to avoid stacking obstacles on top of each other, then accept.
        cand = rng.uniform(span_lo, span_hi, size=(8, 2))
        if len(obstacles):
            d = np.linalg.norm(cand[:, None, :] - centres[None], axis=-1)
            ok = np.all(d >= 0.6 * (bound + radii[None]), axis=1)
            pos = cand[int(np.argmax(ok))] if ok.any() else cand[0]
        else:
            pos = cand[0]
        parts_w = tuple(_ccw(p + pos) for p in parts)
        obstacles.append(Obstacle(kind, parts_w))
        centres = np.vstack([centres, pos])
        radii = np.append(radii, bound)
    return tuple(obstacles)


class _Edges:
    """All obstacle edges, for vectorized point-to-obstacle distances."""

    def __init__(self, obstacles: tuple[Obstacle, ...]) -> None:
        parts = [p for o in obstacles for p in o.parts]
        self.n_parts = len(parts)
        if parts:
            self.a = np.concatenate(parts)
            self.b = np.concatenate([np.roll(p, -1, axis=0) for p in parts])
            sizes = np.array([len(p) for p in parts])
            self.starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
            self.ab = self.b - self.a
            self.ab2 = np.einsum("ij,ij->i", self.ab, self.ab)

    def distance(self, pts: np.ndarray) -> np.ndarray:
        """Distance from each point to the union of obstacles (0 inside); ``inf`` if none."""
        if self.n_parts == 0 or len(pts) == 0:
            return np.full(len(pts), np.inf)
        ap = pts[:, None, :] - self.a[None]
        t = np.clip((ap[..., 0] * self.ab[:, 0] + ap[..., 1] * self.ab[:, 1]) / self.ab2, 0, 1)
        dx = ap[..., 0] - t * self.ab[:, 0]
        dy = ap[..., 1] - t * self.ab[:, 1]
        d = np.sqrt(dx * dx + dy * dy).min(axis=1)
        cross = self.ab[:, 0] * ap[..., 1] - self.ab[:, 1] * ap[..., 0]
        inside = (np.minimum.reduceat(cross, self.starts, axis=1) >= 0).any(axis=1)
        d[inside] = 0.0
        return d


def rasterize(
    obstacles: tuple[Obstacle, ...], shape: tuple[int, int], cell_size: float
) -> np.ndarray:
    """Occupancy of ``obstacles``: cell ``(r, c)`` is blocked iff a polygon covers its centre.

    Parameters
    ----------
    obstacles : tuple of Obstacle
        Convex counter-clockwise parts in metres.
    shape : (H, W)
        Grid size in cells.
    cell_size : float
        Cell side in metres.

    Returns
    -------
    np.ndarray
        ``(H, W)`` bool, True = blocked (centres on an edge count as covered).
    """
    h, w = shape
    occ = np.zeros((h, w), dtype=bool)
    for ob in obstacles:
        for p in ob.parts:
            c0 = max(int(math.floor(p[:, 0].min() / cell_size - 0.5)), 0)
            c1 = min(int(math.ceil(p[:, 0].max() / cell_size - 0.5)), w - 1)
            r0 = max(int(math.floor(p[:, 1].min() / cell_size - 0.5)), 0)
            r1 = min(int(math.ceil(p[:, 1].max() / cell_size - 0.5)), h - 1)
            if c1 < c0 or r1 < r0:
                continue
            xs = (np.arange(c0, c1 + 1) + 0.5) * cell_size
            ys = (np.arange(r0, r1 + 1) + 0.5) * cell_size
            ab = np.roll(p, -1, axis=0) - p
            # cross(ab, q - a) >= 0 for every edge  <=>  q inside the CCW convex polygon
            cx = ab[:, 0, None, None] * (ys[None, :, None] - p[:, 1, None, None])
            cy = ab[:, 1, None, None] * (xs[None, None, :] - p[:, 0, None, None])
            inside = np.all(cx - cy >= -1e-12, axis=0)
            occ[r0 : r1 + 1, c0 : c1 + 1] |= inside
    return occ


# ---------------------------------------------------------------------------------- sampler
class PlacementSampler:
    """Vectorized validity tests of object and robot positions on one static map.

    ``object_ok(pts)`` / ``robot_ok(pts)`` take ``(K, 2)`` points (m) and return ``(K,)`` bool:
    clearance from walls and obstacles, and reachability (within ``robot.reach``) from the main
    free component, as :func:`generate_scene` requires.

    Raises
    ------
    SamplingError
        If the map has no free cell for a robot.
    """

    def __init__(self, obstacles: tuple[Obstacle, ...], grid: GridMap, robot: RobotSpec) -> None:
        self.edges = _Edges(obstacles)
        self.grid = grid
        self.robot = robot
        labels = grid.components(robot.radius)
        counts = np.bincount(labels.ravel())
        counts[0] = 0
        if counts.max(initial=0) == 0:
            raise SamplingError("no free cell for a robot")
        self.main = labels == int(np.argmax(counts))
        cs = grid.cell_size
        # Exact distance from every cell centre to the nearest centre of a robot-component cell
        # (OpenCV's precise Euclidean transform); points whose cell is clearly within / beyond
        # reach skip the exact window test below.
        self.to_main = cv2.distanceTransform(
            (~self.main).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE
        ).astype(np.float64) * cs
        self.slack = cs * math.sqrt(0.5)
        k = int(math.ceil(robot.reach / cs)) + 1
        dr, dc = np.mgrid[-k : k + 1, -k : k + 1]
        self.win = np.stack([dr.ravel(), dc.ravel()], axis=1)
        self.xmax = grid.width * cs
        self.ymax = grid.height * cs

    def _border(self, pts: np.ndarray) -> np.ndarray:
        """Distance to the arena walls (the grid's extent is the usable arena)."""
        return np.minimum.reduce(
            [pts[:, 0], pts[:, 1], self.xmax - pts[:, 0], self.ymax - pts[:, 1]]
        )

    def reachable(self, pts: np.ndarray) -> np.ndarray:
        """Whether ``reach_region(p, reach, radius)`` meets the robots' component, per point."""
        cs = self.grid.cell_size
        h, w = self.grid.shape
        cell = np.floor(pts[:, ::-1] / cs).astype(np.int64)
        d = self.to_main[np.clip(cell[:, 0], 0, h - 1), np.clip(cell[:, 1], 0, w - 1)]
        # (1e-6 m absorbs the float32 rounding of OpenCV's transform)
        out = d + self.slack + 1e-6 <= self.robot.reach
        unsure = ~out & (d - self.slack - 1e-6 <= self.robot.reach)
        if unsure.any():
            out[unsure] = self._reachable_exact(pts[unsure], cell[unsure])
        return out

    def _reachable_exact(self, pts: np.ndarray, cell: np.ndarray) -> np.ndarray:
        cs = self.grid.cell_size
        h, w = self.grid.shape
        rc = cell[:, None, :] + self.win[None]
        inb = (rc[..., 0] >= 0) & (rc[..., 0] < h) & (rc[..., 1] >= 0) & (rc[..., 1] < w)
        rr = np.clip(rc[..., 0], 0, h - 1)
        cc = np.clip(rc[..., 1], 0, w - 1)
        cx = (cc + 0.5) * cs - pts[:, None, 0]
        cy = (rr + 0.5) * cs - pts[:, None, 1]
        near = cx * cx + cy * cy <= self.robot.reach**2
        return np.any(inb & near & self.main[rr, cc], axis=1)

    def object_ok(self, pts: np.ndarray) -> np.ndarray:
        """Valid object/target centres: wall/obstacle clearance and reachability."""
        clear = 2.0 * self.robot.object_radius
        ok = self._border(pts) >= clear
        if ok.any():
            idx = np.flatnonzero(ok)
            ok[idx] = self.edges.distance(pts[idx]) >= clear
        if ok.any():
            idx = np.flatnonzero(ok)
            ok[idx] = self.reachable(pts[idx])
        return ok

    def robot_ok(self, pts: np.ndarray) -> np.ndarray:
        """Valid robot centres: clearance and inside the robots' free component."""
        clear = self.robot.radius + ROBOT_CLEARANCE
        ok = self._border(pts) >= clear
        if ok.any():
            idx = np.flatnonzero(ok)
            cells = np.floor(pts[idx, ::-1] / self.grid.cell_size).astype(np.int64)
            ok[idx] = self.main[cells[:, 0], cells[:, 1]]
        if ok.any():
            idx = np.flatnonzero(ok)
            ok[idx] = self.edges.distance(pts[idx]) >= clear
        return ok


def _far_from(cand: np.ndarray, pts: np.ndarray, dist: float) -> np.ndarray:
    """Mask of candidates at least ``dist`` from every point of ``pts``."""
    if len(pts) == 0 or len(cand) == 0:
        return np.ones(len(cand), dtype=bool)
    d2 = ((cand[:, None, :] - pts[None]) ** 2).sum(axis=-1)
    return np.all(d2 >= dist * dist, axis=1)


def _greedy_pick(cand: np.ndarray, n: int, sep: float) -> np.ndarray:
    """First ``n`` candidates (in order) that are pairwise at least ``sep`` apart."""
    if len(cand) == 0:
        return cand
    close = ((cand[:, None, :] - cand[None]) ** 2).sum(axis=-1) < sep * sep
    alive = np.ones(len(cand), dtype=bool)
    chosen: list[int] = []
    for i in range(len(cand)):
        if alive[i]:
            chosen.append(i)
            if len(chosen) == n:
                break
            alive &= ~close[i]
    return cand[chosen]


def sample_points(
    rng: np.random.Generator,
    n: int,
    valid: Callable[[np.ndarray], np.ndarray],
    hi: float,
    sep: float,
    avoid: np.ndarray,
    avoid_sep: float,
    what: str,
    batches: int = 8,
) -> np.ndarray:
    """Rejection-sample ``n`` points in ``[0, hi]^2`` that pass ``valid``, are pairwise
    ``>= sep`` apart and ``>= avoid_sep`` from every point of ``avoid`` (``(n, 2)`` float64).

    Raises
    ------
    SamplingError
        If ``batches`` rounds of candidates did not yield ``n`` points (``what`` names them in
        the message).
    """
    got = np.zeros((0, 2))
    for _ in range(batches):
        need = n - len(got)
        cand = rng.uniform(0.0, hi, size=(4 * need + 32, 2))
        cand = cand[valid(cand)]
        cand = cand[_far_from(cand, avoid, avoid_sep) & _far_from(cand, got, sep)]
        got = np.vstack([got, _greedy_pick(cand, need, sep)])
        if len(got) >= n:
            return got
    raise SamplingError(f"could not place {n} {what} (placed {len(got)})")


def _balanced_colors(n: int, rng: np.random.Generator) -> np.ndarray:
    n_cls = len(OBJECT_CLASS_RGB)
    order = rng.permutation(n_cls)
    return rng.permutation(order[np.arange(n) % n_cls]).astype(np.int64)


def _pattern(kind: str, k: int) -> np.ndarray:
    s = SORT_SPACING
    if kind == "row":
        pts = np.stack([(np.arange(k) - (k - 1) / 2) * s, np.zeros(k)], axis=1)
    elif kind == "block":
        cols = int(math.ceil(math.sqrt(k)))
        i = np.arange(k)
        pts = np.stack([(i % cols) * s, (i // cols) * s], axis=1).astype(np.float64)
    else:  # arc: chord s between neighbours, spanning about half a circle
        radius = max(k * s / math.pi, s)
        step = 2.0 * math.asin(min(s / (2.0 * radius), 1.0))
        a = (np.arange(k) - (k - 1) / 2) * step
        pts = np.stack([radius * np.cos(a), radius * np.sin(a)], axis=1)
    return pts - pts.mean(axis=0)


def _sort_targets(
    rng: np.random.Generator, colors: np.ndarray, sampler: PlacementSampler, lo: float, hi: float
) -> tuple[np.ndarray, np.ndarray]:
    positions: list[np.ndarray] = []
    tcolors: list[np.ndarray] = []
    placed = np.zeros((0, 2))
    for cls in rng.permutation(np.unique(colors)):
        k = int(np.count_nonzero(colors == cls))
        first = _SORT_PATTERNS[int(rng.integers(len(_SORT_PATTERNS)))]
        tries = [first, first, "block", "block"]
        for kind in tries:
            local = _pattern(kind, k)
            b = 48
            anchor = rng.uniform(lo, hi, size=(b, 2))
            th = rng.uniform(-np.pi, np.pi, size=b)
            c, s = np.cos(th), np.sin(th)
            x = c[:, None] * local[None, :, 0] - s[:, None] * local[None, :, 1]
            y = s[:, None] * local[None, :, 0] + c[:, None] * local[None, :, 1]
            pts = np.stack([x, y], axis=-1) + anchor[:, None, :]
            ok = sampler.object_ok(pts.reshape(-1, 2)).reshape(b, k).all(axis=1)
            if len(placed) and ok.any():
                d = np.linalg.norm(pts[ok][:, :, None, :] - placed[None, None], axis=-1)
                ok[np.flatnonzero(ok)] = d.min(axis=(1, 2)) >= SORT_CLUSTER_GAP
            if ok.any():
                chosen = pts[int(np.argmax(ok))]
                positions.append(chosen)
                tcolors.append(np.full(k, cls, dtype=np.int64))
                placed = np.vstack([placed, chosen])
                break
        else:
            raise SamplingError(f"no room for a sort pattern of {k} targets")
    return np.concatenate(positions), np.concatenate(tcolors)


def _shuffle_targets(
    rng: np.random.Generator, positions: np.ndarray, colors: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    n = len(positions)
    # Random permutation sigma minimising the number of positions that keep their colour:
    # object i goes to the position of object sigma(i).
    same = colors[:, None] == colors[None, :]
    cost = rng.random((n, n)) + same * float(n + 1)
    rows, sigma = linear_sum_assignment(cost)
    tpos = positions[sigma[rows]]
    tcol = colors[rows]
    order = rng.permutation(n)
    return tpos[order].copy(), tcol[order].copy()


def _populate(rng: np.random.Generator, sampler: PlacementSampler, ext: float, n_agents: int,
              n_objects: int, task: str) -> tuple[np.ndarray, ...]:
    """Robots, objects (colours, RGB) and targets on a fixed static map."""
    robot = sampler.robot
    empty = np.zeros((0, 2))
    robots_xy = sample_points(
        rng, n_agents, sampler.robot_ok, ext, 2 * robot.radius + ROBOT_CLEARANCE,
        empty, 0.0, "robots",
    )
    obj_sep = 2 * robot.object_radius + OBJECT_GAP
    robot_obj = robot.radius + robot.object_radius + ROBOT_CLEARANCE
    n = n_objects
    objects_xy = sample_points(
        rng, n, sampler.object_ok, ext, obj_sep, robots_xy, robot_obj, "objects"
    )
    colors = _balanced_colors(n, rng)
    noise = rng.normal(0.0, OBJECT_COLOR_NOISE_STD, size=(n, 3))
    rgb = np.clip(np.rint(np.asarray(OBJECT_CLASS_RGB, dtype=np.float64)[colors] + noise), 0, 255)
    if task == "shuffle" and n >= 2:
        tpos, tcol = _shuffle_targets(rng, objects_xy, colors)
    elif task == "sort":
        tpos, tcol = _sort_targets(rng, colors, sampler, 0.0, ext)
    else:
        tpos = sample_points(rng, n, sampler.object_ok, ext, obj_sep, empty, 0.0, "targets")
        tcol = rng.permutation(colors)
    heading = rng.uniform(-np.pi, np.pi, size=(n_agents, 1))
    return (np.hstack([robots_xy, heading]), objects_xy, colors, rgb.astype(np.uint8),
            np.ascontiguousarray(tpos, dtype=np.float64),
            np.ascontiguousarray(tcol, dtype=np.int64))


def _attempt(config: EnvConfig, spec: EpisodeSpec, rng: np.random.Generator) -> Scene:
    robot = config.robot
    arena = spec.arena_size
    cs = config.cell_size
    floor_gray = int(rng.integers(FLOOR_GRAY_RANGE[0], FLOOR_GRAY_RANGE[1] + 1))
    obstacles = _make_obstacles(spec.n_obstacles, arena, rng)
    n_cells = int(math.floor(arena / cs + 1e-9))
    occupancy = rasterize(obstacles, (n_cells, n_cells), cs)
    grid = GridMap(occupancy, cs)
    sampler = PlacementSampler(obstacles, grid, robot)
    poses, objects_xy, colors, rgb, tpos, tcol = _populate(
        rng, sampler, n_cells * cs, spec.n_agents, spec.n_objects, spec.task)
    occupancy.setflags(write=False)
    return Scene(
        arena_size=float(arena),
        robot_poses=poses,
        object_positions=objects_xy,
        object_colors=colors,
        object_rgb=rgb,
        target_positions=tpos,
        target_colors=tcol,
        obstacles=obstacles,
        occupancy=occupancy,
        cell_size=cs,
        floor_gray=floor_gray,
        task=spec.task,
        robot=robot,
        _grid=grid,
    )


def generate_configuration(scene: Scene, rng: np.random.Generator, *,
                           n_objects: int | None = None, task: str | None = None,
                           attempts: int = 20) -> Scene:
    """A new configuration of ``scene``'s environment: same arena, obstacles and floor, new
    robots, objects and targets drawn by the rules of :func:`generate_scene` (paper IV-B draws
    20 configurations per environment).

    Parameters
    ----------
    scene : Scene
        The environment (its obstacles, occupancy and robot spec are kept; not modified).
    rng : np.random.Generator
        Random generator of the draw.
    n_objects : int, optional
        Objects of the new configuration (default: as many as ``scene``).
    task : {"random", "sort", "shuffle"}, optional
        Target layout (default ``scene.task``).
    attempts : int
        Draws tried before giving up (>= 1).

    Returns
    -------
    Scene
        A new scene (``scene.copy()`` with the moving parts redrawn).

    Raises
    ------
    ValueError
        Bad arguments.
    RuntimeError
        If every attempt failed (no room for that many objects on this map).
    """
    if not isinstance(scene, Scene):
        raise ValueError(f"scene must be a Scene, got {type(scene).__name__}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    n = scene.n_objects if n_objects is None else n_objects
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n_objects must be an int >= 1, got {n_objects!r}")
    task = scene.task if task is None else task
    if task not in ("random", "sort", "shuffle"):
        raise ValueError(f"task must be 'random', 'sort' or 'shuffle', got {task!r}")
    if isinstance(attempts, bool) or not isinstance(attempts, int) or attempts < 1:
        raise ValueError(f"attempts must be an int >= 1, got {attempts!r}")
    grid = scene.static_grid()
    reasons: dict[str, int] = {}
    for _ in range(attempts):
        try:
            sampler = PlacementSampler(scene.obstacles, grid, scene.robot)
            parts = _populate(rng, sampler, grid.width * grid.cell_size, scene.n_robots,
                              int(n), task)
        except SamplingError as exc:
            reasons[str(exc)] = reasons.get(str(exc), 0) + 1
            continue
        out = scene.copy()
        (out.robot_poses, out.object_positions, out.object_colors, out.object_rgb,
         out.target_positions, out.target_colors) = parts
        out.task = task
        return out
    raise RuntimeError(
        f"generate_configuration: no configuration of {n} objects fits this map in {attempts} "
        f"attempts; failures: {reasons}"
    )


def generate_scene(config: EnvConfig, rng: np.random.Generator) -> Scene:
    """Draw one feasible random scene (see the module docstring for every rule).

    Parameters
    ----------
    config : EnvConfig
        Ranges and counts; the episode's concrete values are drawn with ``config.sample(rng)``.
    rng : np.random.Generator
        The episode's random generator; the scene is a deterministic function of its state.

    Returns
    -------
    Scene
        Ground truth with robots, objects, targets, obstacles and occupancy. Every object and
        target is reachable (within ``robot.reach``) by every robot in the static map.

    Raises
    ------
    ValueError
        If ``config`` is not an :class:`EnvConfig` or ``rng`` not a ``np.random.Generator``.
    RuntimeError
        If :data:`MAX_SCENE_ATTEMPTS` draws all failed (the config asks for more than fits,
        e.g. many objects in a small, cluttered arena).
    """
    if not isinstance(config, EnvConfig):
        raise ValueError(f"config must be an EnvConfig, got {type(config).__name__}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    reasons: dict[str, int] = {}
    for _ in range(MAX_SCENE_ATTEMPTS):
        spec = config.sample(rng)
        try:
            return _attempt(config, spec, rng)
        except SamplingError as exc:
            reasons[str(exc)] = reasons.get(str(exc), 0) + 1
    raise RuntimeError(
        f"generate_scene: no feasible scene in {MAX_SCENE_ATTEMPTS} attempts for "
        f"n_agents={config.n_agents}, n_objects={config.n_objects}, "
        f"n_obstacles={config.n_obstacles}, arena_size={config.arena_size}; failures: {reasons}. "
        "Use fewer objects/obstacles or a larger arena."
    )
