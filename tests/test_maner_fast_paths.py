"""MANER's cheaper decision paths give the values of the plain computations they replace.

Each memo, window splice, lazy or chunked evaluation in :mod:`maner_agents.maner.workspace`,
:mod:`maner_agents.maner.region_proposal` and :mod:`maner_agents.maner.heatmaps` is checked
against the direct computation (the env's functions called on the whole grid or the whole point
list), on generated scenes, so the decisions they feed are the same.
"""

from __future__ import annotations

import numpy as np
import pytest

import maner_env
from maner_agents.maner import build_network, preset
from maner_agents.maner.encoding import NetGeometry, downsample_image, pick_input, qual_input
from maner_agents.maner.heatmaps import NetworkHeatmaps
from maner_agents.maner.policy import ManerOraclePolicy, ManerPolicy
from maner_agents.maner.region_proposal import _min_dist
from maner_agents.maner.workspace import StaticPlaceMemo, Workspace, goals_for, sigma_grid
from maner_env.rules import scene_planning_blocked

SMALL = {"image_size": 240, "task": "random", "n_obstacles": 6, "arena_size": 4.5}


def _scene(seed: int, n_agents: int = 3, n_objects: int = 8):
    env = maner_env.parallel_env(n_agents=n_agents, n_objects=n_objects, **SMALL)
    env.reset(seed=seed)
    return env.unwrapped.scene.copy()


def _sample_points(ws: Workspace, rng: np.random.Generator, k: int) -> np.ndarray:
    """Candidate place points plus points next to obstacles, objects and the arena border."""
    cand = ws.cand[rng.choice(len(ws.cand), size=min(k, len(ws.cand)), replace=False)]
    near_obj = ws.scene.object_positions[:3] + rng.normal(0, 0.15, (3, 2))
    side = ws.extent
    border = np.array([[0.12, 0.5 * side[1]], [side[0] - 0.12, 0.3 * side[1]]])
    pts = np.concatenate([cand, near_obj, border])
    return np.clip(pts, 0.1, side - 0.1)


def test_min_dist_equals_norm_min_bitwise():
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 5, (500, 2))
    others = rng.uniform(0, 5, (17, 2))
    ref = np.linalg.norm(pts[:, None] - others[None], axis=-1).min(axis=1)
    assert np.array_equal(_min_dist(pts, others), ref)
    one = others[3]
    assert np.array_equal(_min_dist(pts, one[None]), np.linalg.norm(pts - one, axis=1))
    assert np.all(np.isinf(_min_dist(pts, np.zeros((0, 2)))))
    assert _min_dist(np.zeros((0, 2)), others).shape == (0,)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_place_grid_equals_sigma_grid(seed):
    """σ's grid of one place point: blocked cells, radii, free masks, components and the
    keeps_route verdict equal those of the whole-grid construction."""
    scene = _scene(seed)
    ws = Workspace(scene, 0.02)
    rng = np.random.default_rng(seed)
    starts = scene.robot_poses[:, :2]
    spliced = 0
    for p in _sample_points(ws, rng, 25):
        grid, radii = ws.place_grid(p)
        ref_grid, ref_radii = sigma_grid(scene, starts, p.reshape(1, 2))
        assert np.array_equal(grid.blocked, ref_grid.blocked)
        assert np.array_equal(radii, ref_radii)
        spliced += type(grid).__name__ == "_SplicedGrid"
        for r in {*map(float, radii), float(scene.robot.radius), ws.radius}:
            assert np.array_equal(grid.free_mask(r), ref_grid.free_mask(r)), (p, r)
            assert np.array_equal(grid.inflated(r), ref_grid.inflated(r))
            assert np.array_equal(grid.components(r), ref_grid.components(r))
        for robot in range(scene.n_robots):
            for obj in (0, 1):
                ref = goals_for(scene, p.reshape(1, 2), robot, obj, p) is not None
                assert ws.keeps_route(robot, obj, p) == ref, (p, robot, obj)
    assert spliced > 10  # the window splice really ran


def test_place_grid_without_a_new_blocked_cell_is_the_base_grid():
    scene = _scene(0)
    ws = Workspace(scene, 0.02)
    # A place point on an obstacle-covered cell adds no blocked cell.
    rows, cols = np.nonzero(ws.base.blocked & np.asarray(scene.occupancy))
    i = len(rows) // 2
    p = np.array([(cols[i] + 0.5) * ws.cell, (rows[i] + 0.5) * ws.cell])
    blocked = scene_planning_blocked(scene, p.reshape(1, 2), (), scene.robot_poses[:, :2])
    if np.array_equal(blocked, ws.base.blocked):
        assert ws.place_grid(p)[0] is ws.base


@pytest.mark.parametrize("seed", [0, 3])
def test_candidate_chunks_concatenate_to_candidates(seed):
    scene = _scene(seed)
    ws = Workspace(scene, 0.02)
    for robot in range(scene.n_robots):
        for obj in (0, 2):
            full = ws.candidates(robot, obj)
            for size in (13, 256, 10**6):
                chunks = list(ws.candidate_chunks(robot, obj, size))
                got = np.concatenate(chunks) if chunks else np.zeros((0, 2))
                assert np.array_equal(got, full), (robot, obj, size)


def test_valid_points_memo_equals_fresh_rule():
    scene = _scene(1)
    ws = Workspace(scene, 0.02)
    pts = np.asarray(scene.target_positions, dtype=np.float64)
    for _ in range(2):  # second round: from the memos
        for robot in range(scene.n_robots):
            for obj in range(scene.n_objects):
                for check in (True, False):
                    fresh = Workspace(scene, 0.02)
                    ref = fresh.rule.ok(pts, obj, check_robots=check) & fresh._reachable(pts, robot)
                    got = ws.valid_points(pts, robot, obj, check_robots=check)
                    assert np.array_equal(got, ref)
                    got[:] = ~got  # a caller's edit must not reach the memo
    assert np.array_equal(ws.valid_points(pts[::-1], 0, 0), ws.valid_points(pts, 0, 0)[::-1])


def _cuts_access_reference(ws: Workspace, place, ignore, lifted) -> bool:
    """The whole-grid definition: key reach with and without the placed disc."""
    import math

    import scipy.ndimage as ndi

    _, (rr, cc, ring), _, _ = ws._access
    free, before = ws._lifted(lifted)
    p = np.asarray(place, dtype=np.float64)
    inner = ws._ring()[0]
    rows = (np.arange(free.shape[0]) + 0.5) * ws.cell
    cols = (np.arange(free.shape[1]) + 0.5) * ws.cell
    after_free = free & ~(np.hypot(cols[None, :] - p[0], rows[:, None] - p[1]) < inner)
    labels, _ = ndi.label(after_free, structure=np.ones((3, 3), dtype=bool))
    ids = {int(labels.flat[c]) for links in ws.robot_links for c in links} - {0}
    after = (np.any(ring & np.isin(labels[rr, cc], list(ids)), axis=1) if ids
             else np.zeros(len(rr), dtype=bool))
    lost = before & ~after
    if ignore is not None:
        lost &= ~ignore
    assert math.isfinite(inner)
    return bool(lost.any())


@pytest.mark.parametrize("seed", [0, 4])
def test_cuts_access_equals_whole_grid_definition(seed):
    scene = _scene(seed, n_objects=10)
    ws = Workspace(scene, 0.02)
    keys = np.concatenate([scene.object_positions, scene.target_positions])
    ws.set_key_points(keys)
    rng = np.random.default_rng(seed)
    n_obj = scene.n_objects
    verdicts = []
    for p in _sample_points(ws, rng, 40):
        obj = int(rng.integers(n_obj))
        ignore = np.zeros(len(keys), dtype=bool)
        ignore[obj] = True
        for ign in (None, ignore):
            got = ws.cuts_access(p, ign, lifted=obj)
            assert got == _cuts_access_reference(ws, p, ign, obj), (p, obj)
            verdicts.append(got)
    assert len(verdicts) == 2 * 45


def test_static_candidates_memo_equals_rule_cells():
    scene = _scene(2)
    ws = Workspace(scene, 0.02)
    rows, cols = np.nonzero(ws.rule.static_cells)
    assert np.array_equal(ws.cand_rc[0], rows) and np.array_equal(ws.cand_rc[1], cols)
    assert np.array_equal(ws.cand, np.column_stack([(cols + 0.5) * ws.cell,
                                                    (rows + 0.5) * ws.cell]))
    # Another margin is another static rule, in one memo too.
    memo = StaticPlaceMemo(size=2)
    first = Workspace(scene, 0.02, static_memo=memo)
    other = Workspace(scene, 0.1, static_memo=memo)
    assert len(other.cand) < len(first.cand) and np.array_equal(first.cand, ws.cand)
    assert np.array_equal(memo.get(other.rule, other.occ)[1], other.cand)
    assert memo.get(first.rule, first.occ)[1] is first.cand  # kept, not rebuilt
    # Without a memo a Workspace keeps its own (nothing shared between them).
    assert Workspace(scene, 0.02)._static_pts is not ws._static_pts
    # Bounded: a third static map drops the oldest.
    Workspace(scene, 0.05, static_memo=memo)
    assert memo.get(first.rule, first.occ)[1] is not first.cand


def test_region_proposal_does_not_depend_on_the_chunking(monkeypatch):
    """The lazy candidates (existence checked chunk by chunk, the list built only when used)
    give the decisions of the full list (one chunk of everything)."""
    def run(size):
        original = Workspace.candidate_chunks
        monkeypatch.setattr(Workspace, "candidate_chunks",
                            lambda self, robot, obj, _s=256: original(self, robot, obj, size))
        out = []
        for seed in (0, 1):
            env = maner_env.parallel_env(n_agents=3, n_objects=8, **SMALL)
            obs, infos = env.reset(seed=seed)
            pol = ManerOraclePolicy()
            pol.reset(infos, seed=seed)
            for _ in range(3):
                pol.set_scene(env.unwrapped.scene.copy())
                actions = pol.act(obs)
                d = pol.last_decision
                out.append([(rd.status, rd.object_index, rd.chosen, rd.place_xy.tobytes(),
                             rd.place_cost.tobytes()) for rd in d.robots])
                obs, *_ = env.step(actions)
                if not env.agents:
                    break
        monkeypatch.undo()
        return out

    assert run(3) == run(10**6)


def test_network_heatmaps_share_the_image_channels():
    """Φ_pick / Φ_qual inputs from the decision's shared image channels equal inputs built from
    the raw images; a new target image is downsampled again."""
    cfg = preset("cpu").net
    nets = {n: build_network(n, cfg, seed=i).eval() for i, n in enumerate(("pick", "feas", "qual"))}
    env = maner_env.parallel_env(n_agents=2, n_objects=4, **SMALL)
    obs, infos = env.reset(seed=0)
    pol = ManerPolicy(nets)
    pol.reset(infos, seed=0)
    pol.act(obs)
    d = pol.last_decision
    src = pol._source
    assert isinstance(src, NetworkHeatmaps)
    first = obs[sorted(obs)[0]]
    cur, tgt = np.asarray(first["current"]), np.asarray(first["target"])
    geom = NetGeometry.from_config(pol._camera, cfg)
    pos = d.robots[0].position, d.robots[1].position
    plain = pick_input(cur, tgt, pos[0], np.array([pos[1]]), geom)
    assert np.array_equal(np.concatenate([downsample_image(cur, cfg.image_size),
                                          downsample_image(tgt, cfg.image_size)]), plain.img)
    est = d.estimate
    q_plain = qual_input(cur, tgt, est.object_mask(0), int(est.object_colors[0]), geom)
    assert np.array_equal(src._images, plain.img)
    assert np.array_equal(
        qual_input(cur, tgt, est.object_mask(0), int(est.object_colors[0]), geom,
                   images=src._images).map, q_plain.map)
    # Another target: the cached Z_T is not reused.
    ctx = pol._perceive(obs, sorted(obs), {a: i for i, a in enumerate(sorted(obs))}, 2)[0]
    ctx.target = np.ascontiguousarray(tgt[::-1])
    assert np.array_equal(src.images(ctx)[3:], downsample_image(ctx.target, cfg.image_size))
    with pytest.raises(ValueError, match="images must be"):
        pick_input(cur, tgt, pos[0], None, geom, images=np.zeros((3, 4, 4), np.uint8))


def _window_reference(ws: Workspace, pts: np.ndarray):
    """The (P, S * S) window of each point on full offset grids (the plain computation)."""
    import math

    inner, outer = ws._ring()
    span = int(math.ceil(outer / ws.cell)) + 1
    off = np.arange(-span, span + 1)
    dr, dc = (a.ravel() for a in np.meshgrid(off, off, indexing="ij"))
    h, w = ws.occ.shape
    rr = np.floor(pts[:, 1] / ws.cell).astype(np.int64)[:, None] + dr[None]
    cc = np.floor(pts[:, 0] / ws.cell).astype(np.int64)[:, None] + dc[None]
    inside = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
    d = np.hypot((cc + 0.5) * ws.cell - pts[:, :1], (rr + 0.5) * ws.cell - pts[:, 1:])
    ring = inside & (d >= inner) & (d <= outer)
    return np.clip(rr, 0, h - 1), np.clip(cc, 0, w - 1), ring


@pytest.mark.parametrize("seed", [0, 3])
def test_window_equals_full_offset_grid(seed):
    """The separable window (rows and columns per axis, broadcast) gives the cells and the
    reach annulus of the full offset grid, bitwise, also at and beyond the grid border."""
    ws = Workspace(_scene(seed), 0.02)
    rng = np.random.default_rng(seed)
    side = ws.extent
    pts = np.concatenate([_sample_points(ws, rng, 60), rng.uniform(-0.3, 0.3, (5, 2)),
                          side - rng.uniform(-0.3, 0.3, (5, 2)), np.zeros((0, 2))])
    for sub in (pts, pts[:1], pts[:0]):
        got = ws._window(sub)
        ref = _window_reference(ws, sub)
        for a, b in zip(got, ref, strict=True):
            assert a.shape == b.shape and a.dtype == b.dtype
            assert np.array_equal(a, b)
    # The readers of the unflattened window: reach and place cost at each point.
    rr, cc, ring = _window_reference(ws, pts)
    for robot in range(ws.scene.n_robots):
        if ws.robot_comps[robot]:
            ref = np.any(ring & ws._comp_mask(robot)[rr, cc], axis=1)
            assert np.array_equal(ws._reachable(pts, robot), ref)
        for obj in (0, 2):
            ws.place_cost(robot, obj, pts[:1])  # builds the distance map
            dmap = ws._from_object[(obj, round(float(ws.robot_radius[robot]), 9))]
            ref = np.where(ring, dmap[rr, cc], np.inf).min(axis=1)
            assert np.array_equal(ws.place_cost(robot, obj, pts), ref)


def test_opens_access_with_every_key_point_reachable_is_zero():
    """With every key point reachable, no lift can open one: the early exit returns the value
    of the full computation (0) without lifting anything."""
    scene = _scene(0, n_objects=10)
    ws = Workspace(scene, 0.02)
    ws.set_key_points(np.concatenate([scene.object_positions, scene.target_positions]))
    reach = ws.key_reach
    full = [int((ws._lifted(o)[1] & ~reach).sum()) for o in range(scene.n_objects)]
    fresh = Workspace(scene, 0.02)
    fresh.set_key_points(np.concatenate([scene.object_positions, scene.target_positions]))
    got = [fresh.opens_access(o) for o in range(scene.n_objects)]
    assert got == full
    if reach.all():
        assert not fresh._lifted_cache  # nothing was lifted


def test_static_verdicts_memo_across_decisions_equals_rule():
    """The static part of the place rule is kept per static map across Workspaces (decisions)
    that share a StaticPlaceMemo (the policy's):
    with objects and robots moved, valid_points still equals the env's rule on the new scene."""
    scene = _scene(2, n_objects=10)
    pts = np.concatenate([np.asarray(scene.target_positions, dtype=np.float64),
                          [[0.05, 0.05], [0.5 * scene.cell_size, 1.0]]])
    memo = StaticPlaceMemo()
    first = Workspace(scene, 0.02, static_memo=memo)
    ref0 = [first.rule.ok(pts, o) for o in range(scene.n_objects)]
    assert all(np.array_equal(first.valid_points(pts, 0, o), ref0[o] & first._reachable(pts, 0))
               for o in range(scene.n_objects))
    moved = scene.copy()
    rng = np.random.default_rng(3)
    shift = rng.normal(0, 0.2, moved.object_positions.shape)
    moved.object_positions = moved.object_positions + shift
    later = Workspace(moved, 0.02, static_memo=memo)
    assert later._static_pts is first._static_pts and len(later._static_pts)
    for robot in range(moved.n_robots):
        for o in range(moved.n_objects):
            for check in (True, False):
                ref = later.rule.ok(pts, o, check_robots=check) & later._reachable(pts, robot)
                assert np.array_equal(later.valid_points(pts, robot, o, check_robots=check), ref)
    got = later._static_ok(pts)
    got[:] = ~got  # a caller's edit must not reach the memo
    assert np.array_equal(later._static_ok(pts), later.rule.static(pts))


def test_unmatched_targets_of_one_colour_equal_the_full_matching():
    """Suitable targets from the matching of the object's colour alone equal those of the
    matching of every object and target (the matching is solved per colour)."""
    from types import SimpleNamespace

    from maner_agents.maner.object_selection import ObjectSelection
    from maner_env.matching import match_targets

    rng = np.random.default_rng(5)
    sel = ObjectSelection()
    sel._tol = 0.1
    for seed in range(6):
        scene = _scene(seed, n_objects=12)
        obj_p = scene.object_positions.copy()
        tgt_p, tgt_c = scene.target_positions, scene.target_colors
        # Some objects on (or near) targets, a few within tolerance of two targets.
        on = rng.choice(len(obj_p), size=6, replace=False)
        obj_p[on] = tgt_p[rng.integers(len(tgt_p), size=6)] + rng.normal(0, 0.05, (6, 2))
        est = SimpleNamespace(object_positions=obj_p, object_colors=scene.object_colors,
                              n_objects=len(obj_p))
        ctx = SimpleNamespace(estimate=est, target_estimate=SimpleNamespace(
            object_positions=tgt_p, object_colors=tgt_c))
        for o in range(len(obj_p)):
            same = np.flatnonzero(tgt_c == scene.object_colors[o])
            keep = np.ones(len(obj_p), dtype=bool)
            keep[o] = False
            full = match_targets(obj_p[keep], scene.object_colors[keep], tgt_p, tgt_c,
                                 tolerance=0.1)
            ref = same[full.target_object[same] < 0]
            assert np.array_equal(sel._unmatched_targets(ctx, o), ref), (seed, o)


def test_annulus_equals_hypot_at_the_bounds():
    """The squared-distance annulus test with its hypot band equals ``np.hypot`` compared with
    both bounds, on offsets at, one ulp around and near the bounds and on cell-centre grids."""
    from maner_agents.maner.workspace import _annulus

    rng = np.random.default_rng(11)
    for inner, outer in ((0.2707, 0.45), (0.25, 0.25), (0.3, 0.2), (0.05, 0.1)):
        axis = []
        for b in (inner, outer):
            for v in (b, b * 0.6, b * 0.8, b / np.sqrt(2.0)):
                axis += [v, -v, np.nextafter(v, 0.0), np.nextafter(v, 1.0)]
        axis += list(np.arange(-10, 11) * 0.05 + 0.025) + list(rng.uniform(-0.5, 0.5, 40))
        axis += [0.0, np.nan, np.inf]
        a = np.array(axis)
        dx = np.stack([a, rng.permutation(a), np.roll(a, 3)])
        dy = np.stack([a, np.roll(a, 7), rng.permutation(a)])
        d = np.hypot(dx[:, None, :], dy[:, :, None])
        with np.errstate(invalid="ignore"):
            got = _annulus(dx, dy, inner, outer)
        assert np.array_equal(got, (d >= inner) & (d <= outer)), (inner, outer)
