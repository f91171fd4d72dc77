"""MANER labels (paper IV-B) on hand-made scenes, and the network-input encodings."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from maner_agents.maner import encoding as E
from maner_agents.maner import labels as L
from maner_agents.maner.config import preset
from maner_env.camera import Camera

ARENA = 4.0
CS = 0.05


@pytest.fixture
def make_scene(make_scene):
    """The shared builder (tests/conftest.py) on an ARENA-metre square, targets by default on a
    column at x = 3.8 m (away from the objects), ``walls`` the obstacles."""

    def make(objects, colors, robots, targets=None, target_colors=None, walls=()):
        tgt = targets if targets is not None else [(3.8, 0.2 + 0.3 * i)
                                                    for i in range(len(objects))]
        return make_scene(ARENA, robots, objects, colors, tgt, target_colors, walls,
                          cell_size=CS, floor_gray=200)

    return make


@pytest.fixture
def geometry() -> E.NetGeometry:
    return E.NetGeometry.from_config(Camera.for_arena(ARENA, 480), preset("cpu").net)


# ================================================================================ pick
def test_pick_nearest_reachable_object_scores_highest(geometry: E.NetGeometry, make_scene) -> None:
    sc = make_scene([(1.2, 1.0), (2.8, 1.0), (1.0, 3.0)], [0, 1, 2], [(0.5, 1.0)])
    lab = L.pick_label(sc, 0, geometry, L.PAPER_LABELS)
    ij = geometry.patch_of_world(sc.object_positions)
    vals = lab[ij[:, 0], ij[:, 1]]
    assert vals[0] > vals[2] > vals[1] > 0
    assert lab.max() == pytest.approx(vals[0])
    assert np.count_nonzero(lab) == 3  # only the objects' patches
    assert lab.dtype == np.float32 and lab.shape == (geometry.grid_size,) * 2


def test_pick_placed_object_scaled_by_tenth(geometry: E.NetGeometry, make_scene) -> None:
    objs = [(1.2, 1.0), (2.8, 1.0)]
    away = make_scene(objs, [0, 1], [(0.5, 1.0)])
    placed = make_scene(objs, [0, 1], [(0.5, 1.0)], targets=[(1.2, 1.0), (3.6, 3.6)])
    s_away = L.pick_scores(away, 0, L.PAPER_LABELS)
    s_placed = L.pick_scores(placed, 0, L.PAPER_LABELS)
    assert s_placed[0] == pytest.approx(0.1 * s_away[0])
    assert s_placed[1] == pytest.approx(s_away[1])
    assert s_placed[1] > s_placed[0]  # the misplaced object is now preferred


def test_pick_object_behind_wall_is_farther_than_euclid(geometry: E.NetGeometry, make_scene,
                                                        box) -> None:
    wall = box(1.4, 0.0, 1.6, 3.0)  # gap of 1 m at the top
    robot = (0.6, 1.0)
    behind, open_ = (2.2, 1.0), (0.6, 2.9)  # Euclidean 1.6 m vs 1.9 m
    sc = make_scene([behind, open_], [0, 1], [robot], walls=(wall,))
    s = L.pick_scores(sc, 0, L.PAPER_LABELS)
    cfg = L.PAPER_LABELS
    d_behind = -cfg.pick_scale * np.log(s[0])
    assert s[1] > s[0]
    assert d_behind > np.hypot(2.2 - 0.6, 0) + 2.0  # the detour over the wall's end
    no_wall = make_scene([behind, open_], [0, 1], [robot])
    assert (L.pick_scores(no_wall, 0, L.PAPER_LABELS)[0]
            > L.pick_scores(no_wall, 0, L.PAPER_LABELS)[1])


def test_pick_unreachable_object_scores_zero(geometry: E.NetGeometry, make_scene, box) -> None:
    walls = (box(2.5, 2.5, 4.0, 2.6), box(2.5, 2.5, 2.6, 4.0))  # closed corner pocket
    sc = make_scene([(3.3, 3.3), (1.0, 1.0)], [0, 1], [(0.5, 0.5)], walls=walls)
    s = L.pick_scores(sc, 0)
    assert s[0] == 0.0 and s[1] > 0


def test_pick_bad_robot_index(geometry: E.NetGeometry, make_scene) -> None:
    sc = make_scene([(1.0, 1.0)], [0], [(0.5, 0.5)])
    with pytest.raises(ValueError, match="robot_index"):
        L.pick_label(sc, 1, geometry)


# ================================================================================ feas
def test_feas_blocked_patches_are_zero(geometry: E.NetGeometry, make_scene, box) -> None:
    wall = box(1.4, 0.0, 1.6, 3.0)
    sc = make_scene([(0.6, 1.5), (0.6, 2.5)], [0, 1], [(0.5, 0.5)], walls=(wall,))
    lab = L.feas_label(sc, 0, [], geometry)
    centers = geometry.patch_centers_world()
    in_wall = (centers[..., 0] > 1.4) & (centers[..., 0] < 1.6) & (centers[..., 1] < 3.0)
    assert in_wall.any() and np.all(lab[in_wall] == 0)
    i, j = geometry.patch_of_world(np.array([0.6, 2.5]))
    assert lab[i, j] == 0  # another object lies there
    assert lab.max() > 0.5 and np.all((lab >= 0) & (lab <= 1))


def test_feas_near_beats_far(geometry: E.NetGeometry, make_scene) -> None:
    sc = make_scene([(0.6, 1.0)], [0], [(0.5, 3.5)])
    lab = L.feas_label(sc, 0, [], geometry)
    near = geometry.patch_of_world(np.array([1.2, 1.0]))
    far = geometry.patch_of_world(np.array([3.5, 3.5]))
    assert lab[near[0], near[1]] > lab[far[0], far[1]] > 0


def test_feas_dense_area_is_halved(geometry: E.NetGeometry, make_scene) -> None:
    cluster = [(2.8, 2.8), (3.0, 2.8), (2.9, 3.0), (3.1, 3.05)]
    sc = make_scene([(0.8, 0.8), *cluster], [0, 1, 2, 0, 1], [(0.5, 3.5)])
    dense = L.feas_label(sc, 0, [], geometry)
    plain = L.feas_label(sc, 0, [], geometry, dataclasses.replace(L.LabelConfig(),
                                                                  dense_factor=1.0))
    ok = plain > 0
    ratio = dense[ok] / plain[ok]
    assert np.all(np.isclose(ratio, 0.5) | np.isclose(ratio, 1.0))
    centers = geometry.patch_centers_world()[ok]
    near = np.linalg.norm(centers[:, None] - np.array(cluster)[None], axis=-1)
    expect_dense = (near <= 0.5).sum(axis=1) >= 3
    assert expect_dense.any()
    np.testing.assert_allclose(ratio, np.where(expect_dense, 0.5, 1.0), rtol=1e-5)


def test_feas_other_picked_area_is_halved(geometry: E.NetGeometry, make_scene) -> None:
    sc = make_scene([(0.8, 0.8), (3.0, 3.0)], [0, 1], [(0.5, 3.5), (3.5, 0.5)])
    alone = L.feas_label(sc, 0, [], geometry)
    shared = L.feas_label(sc, 0, [1], geometry)
    i, j = geometry.patch_of_world(np.array([3.25, 3.0]))
    assert alone[i, j] > 0 and shared[i, j] == pytest.approx(0.5 * alone[i, j])


# ================================================================================ qual
def test_qual_peak_at_target_of_own_colour(geometry: E.NetGeometry, make_scene) -> None:
    sc = make_scene([(1.0, 1.0), (2.0, 2.0)], [0, 1], [(0.5, 3.5)],
                    targets=[(3.05, 1.05), (1.05, 3.05)], target_colors=[1, 0])
    lab = L.qual_label(sc, 0, geometry)  # red object -> red target at (1.05, 3.05)
    peak = np.unravel_index(np.argmax(lab), lab.shape)
    assert tuple(peak) == tuple(geometry.patch_of_world(np.array([1.05, 3.05])))
    assert lab.max() > 0.9 and lab.min() > 0


def test_qual_skips_targets_already_filled(geometry: E.NetGeometry, make_scene) -> None:
    # two red targets: the near one is already filled by the other red object
    sc = make_scene([(1.0, 1.0), (1.5, 1.0)], [0, 0], [(0.5, 3.5)],
                    targets=[(1.5, 1.0), (3.55, 3.55)], target_colors=[0, 0])
    assert L.qual_target(sc, 0, L.PAPER_LABELS) == 1
    assert L.qual_target(sc, 0) == 1
    lab = L.qual_label(sc, 0, geometry)
    assert tuple(np.unravel_index(np.argmax(lab), lab.shape)) == tuple(
        geometry.patch_of_world(np.array([3.55, 3.55])))


# ================================================================================ modes
def _reference_scene(make_scene, box):
    """Six objects (three colours, one already at its target), two robots, one wall."""
    return make_scene([(1.0, 1.0), (2.0, 1.2), (3.0, 3.0), (1.2, 3.2), (2.6, 2.0), (0.6, 2.2)],
                      [0, 1, 0, 2, 1, 2], [(0.4, 0.4), (3.6, 3.6)],
                      targets=[(3.0, 3.0), (3.5, 0.6), (0.6, 3.5), (2.0, 3.6), (1.4, 2.0),
                               (3.4, 1.8)],
                      target_colors=[0, 1, 0, 2, 1, 2], walls=(box(1.6, 2.4, 2.4, 2.6),))


def test_paper_mode_reproduces_the_old_labels(geometry: E.NetGeometry, make_scene, box) -> None:
    """Values computed with the code before the efficient labels existed (same scene)."""
    sc = _reference_scene(make_scene, box)
    P = L.PAPER_LABELS
    np.testing.assert_allclose(L.pick_scores(sc, 0, P), [
        0.8088578935, 0.4796879898, 0.0136945424, 0.2632583505, 0.2839709098, 0.4914695281],
        rtol=0, atol=1e-9)
    np.testing.assert_allclose(L.pick_scores(sc, 1, P), [
        0.1401629656, 0.2408627193, 0.0780760079, 0.3371821351, 0.4423360353, 0.2021939007],
        rtol=0, atol=1e-9)
    assert [L.qual_target(sc, o, P) for o in range(6)] == [2, 4, 0, 3, 4, 3]
    f0 = L.feas_label(sc, 0, [3], geometry, P)
    f4 = L.feas_label(sc, 4, [], geometry, P)
    assert (float(f0.sum()), int(np.count_nonzero(f0)), int(np.argmax(f0))) == pytest.approx(
        (365.14617919921875, 558, 28))
    assert (float(f4.sum()), int(np.count_nonzero(f4)), int(np.argmax(f4))) == pytest.approx(
        (413.722900390625, 560, 182))
    q = L.qual_label(sc, 1, geometry, P)
    assert (float(q.sum()), int(np.argmax(q))) == pytest.approx((142.71902465820312, 272))
    lab = L.pick_label(sc, 0, geometry, P)
    assert (float(lab.sum()), int(np.count_nonzero(lab))) == pytest.approx(
        (2.3409390449523926, 6))


def test_feas_label_is_the_same_in_both_modes(geometry: E.NetGeometry, make_scene, box) -> None:
    sc = _reference_scene(make_scene, box)
    np.testing.assert_array_equal(L.feas_label(sc, 0, [3], geometry, L.PAPER_LABELS),
                                  L.feas_label(sc, 0, [3], geometry))


def test_efficient_qual_target_is_the_matching_not_the_nearest(make_scene) -> None:
    # A's nearest red target is T0, but B sits right next to T0: the matching sends A to T1.
    sc = make_scene([(1.0, 1.0), (2.0, 1.0)], [0, 0], [(0.5, 3.5)],
                    targets=[(2.0, 1.3), (1.0, 3.0)], target_colors=[0, 0])
    assert L.qual_target(sc, 0, L.PAPER_LABELS) == 0
    assert L.qual_target(sc, 0) == 1 and L.qual_target(sc, 1) == 0
    plan = L.target_plan(sc)
    np.testing.assert_array_equal(plan.target, [1, 0])
    assert plan.ready.all() and not plan.placed.any()
    assert plan.carry[1] < plan.carry[0]


def test_target_plan_finds_chains_and_cycles(make_scene) -> None:
    # Cycle: objects 0 and 1 lie on each other's targets.
    cyc = make_scene([(1.0, 1.0), (3.0, 1.0)], [0, 1], [(0.4, 2.0)],
                     targets=[(3.0, 1.0), (1.0, 1.0)], target_colors=[0, 1])
    plan = L.target_plan(cyc)
    np.testing.assert_array_equal(plan.target, [0, 1])
    assert plan.blockers == ((1,), (0,))
    assert plan.cycle[0] == plan.cycle[1] >= 0
    assert not plan.ready.any() and not plan.waiting.any()
    # Chain: object 0 lies on object 1's target, its own target is free: 0 is ready, 1 waits.
    chain = make_scene([(1.0, 3.0), (3.0, 3.0)], [0, 1], [(0.4, 2.0)],
                       targets=[(2.0, 2.0), (1.0, 3.0)], target_colors=[0, 1])
    plan = L.target_plan(chain)
    assert plan.blockers == ((), (0,))
    assert (plan.cycle < 0).all()
    np.testing.assert_array_equal(plan.ready, [True, False])
    np.testing.assert_array_equal(plan.waiting, [False, True])
    cfg = L.LabelConfig(route_factor=1.0)
    for sc, factor in ((cyc, [cfg.park_factor] * 2), (chain, [1.0, cfg.wait_factor])):
        eff = L.pick_scores(sc, 0, cfg)
        paper = L.pick_scores(sc, 0, L.PAPER_LABELS)
        np.testing.assert_allclose(eff, np.asarray(factor) * paper)


def test_efficient_pick_counts_the_carry_to_the_planned_target(make_scene) -> None:
    # Object 0 is nearer the robot but its target is far; object 1 is a little farther and its
    # target is next to it: with the carry counted, object 1 costs less in total.
    sc = make_scene([(1.0, 1.0), (1.6, 1.0)], [0, 1], [(0.4, 1.0)],
                    targets=[(3.6, 3.6), (1.6, 1.5)], target_colors=[0, 1])
    paper = L.pick_scores(sc, 0, L.PAPER_LABELS)
    carry = L.pick_scores(sc, 0, L.LabelConfig(carry_weight=1.0, route_factor=1.0))
    assert paper[0] > paper[1]
    assert carry[1] > carry[0]


def test_route_plan_keeps_every_robot_busy_and_beats_greedy_rounds() -> None:
    rng = np.random.default_rng(3)
    for _ in range(5):
        m, n = 3, 10
        first = rng.uniform(0.5, 5.0, (m, n))
        carry = rng.uniform(0.2, 4.0, n)
        trans = rng.uniform(0.5, 5.0, (n, n))
        greedy = L._route_search(first, carry, trans, 1.0, 0, np.random.default_rng(0))
        best = L._route_search(first, carry, trans, 1.0, 60, np.random.default_rng(0))
        assert (best[:, 0] >= 0).all()
        assert sorted(best[best >= 0].tolist()) == list(range(n))
        assert (L._route_cost(best, first, carry, trans, 1.0)
                <= L._route_cost(greedy, first, carry, trans, 1.0))


def test_route_plan_gives_distinct_ready_objects(make_scene) -> None:
    sc = make_scene([(1.0, 1.0), (1.4, 1.0), (3.0, 3.0), (3.0, 1.0)], [0, 1, 2, 0],
                    [(0.5, 0.5), (3.5, 3.5)],
                    targets=[(2.0, 2.0), (1.0, 2.0), (3.0, 2.0), (2.0, 1.0)],
                    target_colors=[0, 1, 2, 0])
    plan = L.target_plan(sc)
    first = L.route_plan(sc, plan)
    assert (first >= 0).all() and len(set(first.tolist())) == 2
    assert plan.ready[first].all()
    # The route factor: the objects the plan does not give robot 0 now are scaled down.
    cfg = L.LabelConfig()
    eff = L.pick_scores(sc, 0, cfg)
    flat = L.pick_scores(sc, 0, L.LabelConfig(route_factor=1.0))
    other = [o for o in range(4) if o != first[0]]
    np.testing.assert_allclose(eff[other], cfg.route_factor * flat[other])
    assert eff[first[0]] == pytest.approx(flat[first[0]])


def test_label_config_validation() -> None:
    with pytest.raises(ValueError, match="pick_scale"):
        L.LabelConfig(pick_scale=0.0)
    with pytest.raises(ValueError, match="dense_factor"):
        L.LabelConfig(dense_factor=1.5)
    with pytest.raises(ValueError, match="mode"):
        L.LabelConfig(mode="fast")
    with pytest.raises(ValueError, match="route_factor"):
        L.LabelConfig(route_factor=2.0)
    with pytest.raises(ValueError, match="route_iters"):
        L.LabelConfig(route_iters=-1)


# ================================================================================ encodings
def test_geometry_round_trips(geometry: E.NetGeometry) -> None:
    g = geometry.grid_size
    ii, jj = np.meshgrid(np.arange(g), np.arange(g), indexing="ij")
    ij = np.stack([ii, jj], -1)
    np.testing.assert_array_equal(geometry.patch_of_world(geometry.patch_center_world(ij)), ij)
    xy = np.array([[0.3, 3.7], [2.0, 1.1]])
    np.testing.assert_allclose(geometry.net_to_world(geometry.world_to_net(xy)), xy)
    u0, v0, u1, v1 = geometry.patch_pixel_bounds(2, 3)
    assert (u1 - u0, v1 - v0) == (20.0, 20.0) and (u0, v0) == (60.0, 40.0)
    with pytest.raises(ValueError, match="patch_size"):
        E.NetGeometry(geometry.camera, 96, 5)


def test_pick_input_marks_robot_plus_one_and_others_minus_one(geometry: E.NetGeometry) -> None:
    img = np.full((480, 480, 3), 200, np.uint8)
    x = E.pick_input(img, img, (1.0, 1.0), [(3.0, 3.0), (np.nan, np.nan)], geometry)
    assert x.img.shape == (6, 96, 96) and x.map.shape == (1, 96, 96) and x.channels == 7
    m = x.map[0]
    u, v = geometry.world_to_net(np.array([1.0, 1.0])).astype(int)
    assert m[v, u] == 127
    u, v = geometry.world_to_net(np.array([3.0, 3.0])).astype(int)
    assert m[v, u] == -127
    r_px = 0.2 * geometry.net_pixels_per_meter
    assert abs(np.count_nonzero(m == 127) - np.pi * r_px**2) < 0.25 * np.pi * r_px**2
    assert set(np.unique(m)) == {-127, 0, 127}
    arr = x.as_array()
    assert arr.shape == (7, 96, 96) and arr[6].max() == 1.0 and arr[:6].max() <= 1.0


def test_feas_and_qual_input_layout(geometry: E.NetGeometry) -> None:
    img = np.full((480, 480, 3), 200, np.uint8)
    blocked = np.zeros((480, 480), bool)
    blocked[:, :240] = True
    f = E.feas_input(blocked, (3.0, 1.0), [(3.0, 3.0)], geometry)
    assert f.img is None and f.map.shape == (2, 96, 96) and f.channels == 2
    assert np.all(f.map[0, :, :48] == 127) and np.all(f.map[0, :, 48:] == 0)
    assert (f.map[1] == 127).any() and (f.map[1] == -127).any()
    mask = np.zeros((480, 480), bool)
    mask[100:105, 200:205] = True
    q = E.qual_input(img, img, mask, 2, geometry)
    assert q.channels == 9 and q.map[2].max() == 127 and not q.map[:2].any()
    with pytest.raises(ValueError, match="object_color"):
        E.qual_input(img, img, mask, 3, geometry)


def test_ground_truth_and_perception_inputs_agree() -> None:
    from maner_agents.perception import perceive
    from maner_env.config import EnvConfig
    from maner_env.generator import generate_scene
    from maner_env.render import SceneRenderer

    sc = generate_scene(EnvConfig(n_agents=3, n_objects=12), np.random.default_rng(3))
    cam = Camera.for_arena(sc.arena_size, 480)
    geo = E.NetGeometry.from_config(cam, preset("cpu").net)
    ren = SceneRenderer(sc, cam)
    cur, tgt = ren.current(sc), ren.target()
    gt = E.scene_view(sc, cam)
    est = perceive(cur, cam, n_robots=3)
    assert est.n_objects == sc.n_objects
    for a, b in zip(E.pick_inputs_for_view(gt, cur, tgt, geo),
                    E.pick_inputs_for_view(est, cur, tgt, geo), strict=True):
        np.testing.assert_array_equal(a.img, b.img)
        assert np.mean(a.map != b.map) < 0.002
    # match perceived objects to true ones, then compare feas / qual inputs
    d = np.linalg.norm(gt.object_positions[:, None] - est.object_positions[None], axis=-1)
    perm = np.argmin(d, axis=1)
    assert np.all(d[np.arange(len(perm)), perm] < 0.02)
    picks = [0, 4, 7]
    for (fa, qa), (fb, qb) in zip(
        E.feas_qual_inputs_for_view(gt, cur, tgt, picks, geo),
        E.feas_qual_inputs_for_view(est, cur, tgt, [int(perm[p]) for p in picks], geo),
        strict=True,
    ):
        b_diff = np.abs(fa.map[0].astype(int) - fb.map[0]) / 127
        assert b_diff.mean() < 0.01
        assert np.mean(fa.map[1] != fb.map[1]) < 0.002
        assert np.argmax(qa.map.reshape(3, -1).max(1)) == np.argmax(qb.map.reshape(3, -1).max(1))
        assert np.abs(qa.map.astype(int) - qb.map).mean() < 1.0
