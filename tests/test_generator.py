"""generate_scene: randomization ranges, placement rules, feasibility, determinism, tasks.

Geometry and reachability are re-checked here with independent code (matplotlib paths for
point-in-polygon, a disc dilation + pure-Python BFS for the robots' free space) rather than with
the generator's own helpers.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest
import scipy.ndimage as ndi
from matplotlib.path import Path

from maner_env.config import EnvConfig
from maner_env.generator import OBSTACLE_KINDS, generate_configuration, generate_scene
from maner_env.matching import match_targets
from maner_env.palette import FLOOR_GRAY_RANGE, OBJECT_CLASS_RGB, OBJECT_COLOR_NOISE_STD

SEEDS = range(50)
CONFIG = EnvConfig()  # paper ranges, mixed tasks


@pytest.fixture(scope="module")
def scenes() -> list:
    return [generate_scene(CONFIG, np.random.default_rng(s)) for s in SEEDS]


def _parts(scene) -> list[np.ndarray]:
    return [p for o in scene.obstacles for p in o.parts]


def _dist_to_obstacles(scene, pts: np.ndarray) -> np.ndarray:
    """Exact distance from points to the union of obstacle polygons (0 inside)."""
    pts = np.asarray(pts, dtype=float).reshape(-1, 2)
    out = np.full(len(pts), np.inf)
    for poly in _parts(scene):
        inside = Path(poly).contains_points(pts)
        for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
            ab = b - a
            t = np.clip(((pts - a) @ ab) / (ab @ ab), 0.0, 1.0)
            out = np.minimum(out, np.linalg.norm(pts - (a + t[:, None] * ab), axis=1))
        out[inside] = 0.0
    return out


def _pair_min(a: np.ndarray, b: np.ndarray | None = None) -> float:
    if b is None:
        if len(a) < 2:
            return math.inf
        d = np.linalg.norm(a[:, None] - a[None], axis=-1)
        return float(d[np.triu_indices(len(a), 1)].min())
    return float(np.linalg.norm(a[:, None] - b[None], axis=-1).min())


def _robot_free(scene) -> np.ndarray:
    """Cells whose centre a robot disc may occupy: no overlap with any blocked cell square and
    inside the grid (independent of GridMap: dilation with a disc-vs-square element)."""
    cs, rad = scene.cell_size, scene.robot.radius
    k = int(math.ceil(rad / cs)) + 1
    dr, dc = np.mgrid[-k : k + 1, -k : k + 1]
    gap = np.hypot(np.maximum(np.abs(dr) - 0.5, 0), np.maximum(np.abs(dc) - 0.5, 0)) * cs
    blocked = ndi.binary_dilation(scene.occupancy, structure=gap < rad - 1e-9)
    h, w = scene.occupancy.shape
    yc = (np.arange(h) + 0.5) * cs
    xc = (np.arange(w) + 0.5) * cs
    near_y = (yc < rad - 1e-9) | (yc > h * cs - rad + 1e-9)
    near_x = (xc < rad - 1e-9) | (xc > w * cs - rad + 1e-9)
    blocked |= near_y[:, None] | near_x[None, :]
    return ~blocked


def _bfs(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    seen = np.zeros_like(free)
    if not free[start]:
        return seen
    seen[start] = True
    q = deque([start])
    h, w = free.shape
    while q:
        r, c = q.popleft()
        for nr, nc in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
            if 0 <= nr < h and 0 <= nc < w and free[nr, nc] and not seen[nr, nc]:
                seen[nr, nc] = True
                q.append((nr, nc))
    return seen


def test_counts_and_ranges(scenes) -> None:
    for s in scenes:
        assert s.n_robots == CONFIG.n_agents and s.n_objects == CONFIG.n_objects
        assert s.target_positions.shape == (CONFIG.n_objects, 2)
        assert 5 <= len(s.obstacles) <= 14
        assert 4.5 <= s.arena_size <= 5.5
        lo, hi = FLOOR_GRAY_RANGE
        assert lo <= s.floor_gray <= hi
        assert s.task in ("shuffle", "sort", "random")
        n_cells = int(math.floor(s.arena_size / s.cell_size + 1e-9))
        assert s.occupancy.shape == (n_cells, n_cells) and s.occupancy.dtype == bool
        assert s.robot_poses.shape == (CONFIG.n_agents, 3)
        assert np.all(np.abs(s.robot_poses[:, 2]) <= np.pi)
    assert len({s.floor_gray for s in scenes}) > 20
    assert np.ptp([s.arena_size for s in scenes]) > 0.7
    assert len({len(s.obstacles) for s in scenes}) >= 7


def test_colours_balanced_and_near_their_class(scenes) -> None:
    cls_rgb = np.asarray(OBJECT_CLASS_RGB, dtype=float)
    all_dev = []
    for s in scenes:
        counts = np.bincount(s.object_colors, minlength=3)
        assert counts.max() - counts.min() <= 1
        assert sorted(s.target_colors.tolist()) == sorted(s.object_colors.tolist())
        assert s.object_rgb.dtype == np.uint8 and s.object_rgb.shape == (s.n_objects, 3)
        dev = s.object_rgb.astype(float) - cls_rgb[s.object_colors]
        assert np.all(np.abs(dev) <= 6 * OBJECT_COLOR_NOISE_STD)
        all_dev.append(dev)
    dev = np.concatenate(all_dev)
    assert 0.6 * OBJECT_COLOR_NOISE_STD < dev.std() < 1.3 * OBJECT_COLOR_NOISE_STD
    assert abs(dev.mean()) < 2.0


def test_obstacles_are_convex_ccw_inside_and_diverse(scenes) -> None:
    kinds = set()
    for s in scenes:
        for o in s.obstacles:
            kinds.add(o.kind)
            assert o.kind in OBSTACLE_KINDS
            for p in o.parts:
                assert p.ndim == 2 and p.shape[1] == 2 and len(p) >= 3
                e = np.roll(p, -1, axis=0) - p
                f = np.roll(e, -1, axis=0)
                cross = e[:, 0] * f[:, 1] - e[:, 1] * f[:, 0]
                assert np.all(cross > 0)  # convex and counter-clockwise
                assert p.min() >= -1e-9 and p.max() <= s.arena_size + 1e-9
    assert kinds == set(OBSTACLE_KINDS)


def test_occupancy_marks_exactly_the_covered_cell_centres(scenes) -> None:
    for s in scenes[:10]:
        h, w = s.occupancy.shape
        cs = s.cell_size
        yy, xx = np.mgrid[0:h, 0:w]
        centres = np.stack([(xx.ravel() + 0.5) * cs, (yy.ravel() + 0.5) * cs], axis=1)
        d = _dist_to_obstacles(s, centres).reshape(h, w)
        # inside (distance 0) <=> blocked; allow disagreement only exactly on an edge
        assert np.all(s.occupancy[d > 1e-9] == False)  # noqa: E712
        assert np.all(s.occupancy[d == 0.0])


def test_no_overlaps_and_clearances(scenes) -> None:
    for s in scenes:
        r_o, rad = s.robot.object_radius, s.robot.radius
        ext = s.occupancy.shape[1] * s.cell_size
        obj, tgt, rob = s.object_positions, s.target_positions, s.robot_poses[:, :2]
        assert _pair_min(obj) >= 2 * r_o
        assert _pair_min(tgt) >= 2 * r_o
        assert _pair_min(rob) >= 2 * rad
        assert _pair_min(rob, obj) >= rad + r_o
        for pts, clear in ((obj, 2 * r_o), (tgt, 2 * r_o), (rob, rad)):
            assert np.all(_dist_to_obstacles(s, pts) >= clear - 1e-9)
            assert np.all(pts >= clear - 1e-9) and np.all(pts <= ext - clear + 1e-9)


def test_every_object_and_target_is_reachable_by_some_robot(scenes) -> None:
    for s in scenes:
        free = _robot_free(s)
        cs = s.cell_size
        reach_sets = []
        for x, y, _ in s.robot_poses:
            cell = (int(y // cs), int(x // cs))
            assert free[cell], "robot starts in an inflated-blocked cell"
            reach_sets.append(_bfs(free, cell))
        reachable = np.logical_or.reduce(reach_sets)
        h, w = free.shape
        yc = (np.arange(h) + 0.5) * cs
        xc = (np.arange(w) + 0.5) * cs
        for p in np.vstack([s.object_positions, s.target_positions]):
            near = (yc[:, None] - p[1]) ** 2 + (xc[None, :] - p[0]) ** 2 <= s.robot.reach**2
            assert np.any(near & reachable), f"point {p} unreachable (task {s.task})"


def test_reachability_agrees_with_the_planner_grid(scenes) -> None:
    for s in scenes[:15]:
        g = s.static_grid()
        assert np.array_equal(g.blocked, s.occupancy)
        labels = g.components(s.robot.radius)
        robot_labels = {int(labels[g.point_to_cell(p)[0, 0], g.point_to_cell(p)[0, 1]])
                        for p in s.robot_poses[:, :2]}
        assert 0 not in robot_labels
        for p in np.vstack([s.object_positions, s.target_positions]):
            region = g.reach_region(p, s.robot.reach, s.robot.radius)
            assert set(np.unique(labels[region]).tolist()) & robot_labels


def test_deterministic_per_seed_and_different_across_seeds() -> None:
    a = generate_scene(CONFIG, np.random.default_rng(123))
    b = generate_scene(CONFIG, np.random.default_rng(123))
    c = generate_scene(CONFIG, np.random.default_rng(124))
    for name in ("robot_poses", "object_positions", "object_colors", "object_rgb",
                 "target_positions", "target_colors", "occupancy"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
        assert getattr(a, name).dtype == getattr(b, name).dtype
    assert (a.arena_size, a.floor_gray, a.task) == (b.arena_size, b.floor_gray, b.task)
    assert len(a.obstacles) == len(b.obstacles)
    for oa, ob in zip(a.obstacles, b.obstacles, strict=True):
        assert oa.kind == ob.kind
        assert all(np.array_equal(p, q) for p, q in zip(oa.parts, ob.parts, strict=True))
    assert not np.array_equal(a.object_positions, c.object_positions)
    assert not np.array_equal(a.robot_poses, c.robot_poses)


def test_shuffle_permutes_initial_positions_onto_other_colours() -> None:
    cfg = EnvConfig(task="shuffle", n_objects=13)
    for seed in range(15):
        s = generate_scene(cfg, np.random.default_rng(seed))
        assert s.task == "shuffle"
        key = lambda a: np.lexsort(a.T)  # noqa: E731
        assert np.array_equal(s.target_positions[key(s.target_positions)],
                              s.object_positions[key(s.object_positions)])
        # every goal starts occupied by an object of another colour: nothing placed at reset
        assert match_targets(s, tolerance=0.01).placed == 0


def test_sort_clusters_colours() -> None:
    cfg = EnvConfig(task="sort", n_objects=15)
    for seed in range(15):
        s = generate_scene(cfg, np.random.default_rng(seed))
        assert s.task == "sort"
        t, c = s.target_positions, s.target_colors
        d = np.linalg.norm(t[:, None] - t[None], axis=-1)
        same = (c[:, None] == c[None]) & ~np.eye(len(c), dtype=bool)
        diff = c[:, None] != c[None]
        assert d[same].mean() < d[diff].mean()
        # each colour's targets form one chain: nearest same-colour neighbour within ~spacing
        for cls in np.unique(c):
            dd = d[np.ix_(c == cls, c == cls)] + np.eye(int((c == cls).sum())) * 9
            assert dd.min(axis=1).max() < 0.3


def test_random_targets_are_free_and_separated() -> None:
    cfg = EnvConfig(task="random", n_objects=20)
    s = generate_scene(cfg, np.random.default_rng(5))
    assert s.task == "random"
    assert _pair_min(s.target_positions) >= 2 * s.robot.object_radius
    assert np.all(_dist_to_obstacles(s, s.target_positions) >= 2 * s.robot.object_radius - 1e-9)


def test_mixed_is_roughly_40_30_30() -> None:
    cfg = EnvConfig(n_objects=4, n_agents=1, n_obstacles=(0, 2), arena_size=3.0)
    tasks = [generate_scene(cfg, np.random.default_rng(s)).task for s in range(300)]
    freq = np.array([tasks.count(t) for t in ("shuffle", "sort", "random")]) / len(tasks)
    assert np.all(np.abs(freq - [0.4, 0.3, 0.3]) < 0.09), freq


def test_edge_configs() -> None:
    one = generate_scene(EnvConfig(n_agents=1, n_objects=1, n_obstacles=0, arena_size=2.0,
                                   task="shuffle"), np.random.default_rng(0))
    assert one.n_objects == 1 and len(one.obstacles) == 0 and not one.occupancy.any()
    dense = generate_scene(EnvConfig(n_agents=6, n_objects=32, n_obstacles=20, arena_size=4.5),
                           np.random.default_rng(0))
    assert dense.n_robots == 6 and dense.n_objects == 32 and len(dense.obstacles) == 20


def test_impossible_config_raises_runtime_error() -> None:
    cfg = EnvConfig(n_agents=6, n_objects=32, n_obstacles=14, arena_size=2.0)
    with pytest.raises(RuntimeError, match="no feasible scene"):
        generate_scene(cfg, np.random.default_rng(0))


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="config"):
        generate_scene({"n_agents": 2}, np.random.default_rng(0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rng"):
        generate_scene(CONFIG, 0)  # type: ignore[arg-type]


def test_copy_shares_static_parts_only(scenes) -> None:
    s = scenes[0]
    c = s.copy()
    c.object_positions[0] += 1.0
    assert not np.array_equal(c.object_positions, s.object_positions)
    assert c.static_grid() is s.static_grid() and c.occupancy is s.occupancy
    assert not s.occupancy.flags.writeable


def test_generate_configuration_keeps_the_map_and_redraws_the_rest(scenes) -> None:
    s = scenes[0]
    before = s.object_positions.copy()
    c = generate_configuration(s, np.random.default_rng(7), n_objects=10, task="sort")
    assert np.array_equal(s.object_positions, before)  # the input is not modified
    assert c.occupancy is s.occupancy and c.obstacles == s.obstacles
    assert c.n_objects == 10 and c.n_robots == s.n_robots and c.task == "sort"
    assert len(c.target_positions) == 10 and sorted(c.target_colors) == sorted(c.object_colors)
    # generator rules: objects apart, reachable (reach region meets the robots' component)
    d = np.linalg.norm(c.object_positions[:, None] - c.object_positions[None], axis=-1)
    assert d[~np.eye(10, dtype=bool)].min() >= 2 * c.robot.object_radius
    grid = c.static_grid()
    comp = grid.components(c.robot.radius)
    for p in np.vstack([c.object_positions, c.target_positions]):
        region = grid.reach_region(p, c.robot.reach, c.robot.radius)
        assert region.any() and (comp[region] > 0).any()
    again = generate_configuration(s, np.random.default_rng(7), n_objects=10, task="sort")
    assert np.array_equal(again.object_positions, c.object_positions)  # seeded


def test_generate_configuration_errors(scenes) -> None:
    s = scenes[0]
    with pytest.raises(ValueError, match="n_objects"):
        generate_configuration(s, np.random.default_rng(0), n_objects=0)
    with pytest.raises(ValueError, match="task"):
        generate_configuration(s, np.random.default_rng(0), task="mixed")
    with pytest.raises(ValueError, match="rng"):
        generate_configuration(s, 0)  # type: ignore[arg-type]
    with pytest.raises(RuntimeError, match="no configuration of 500 objects"):
        generate_configuration(s, np.random.default_rng(0), n_objects=500, attempts=2)
