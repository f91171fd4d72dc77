"""maner_env.rules (the env's rule book, formerly maner_env.tasking): σ's macro-step grid,
planning radii, connectivity, pick-place goals, the place rule and pick selection."""

from __future__ import annotations

import numpy as np
import pytest

import maner_env
from maner_env.camera import Camera
from maner_env.robot import DEFAULT_ROBOT
from maner_env.rules import (
    OBJECT_FOOTPRINT_PAD,
    PICK_TOLERANCE_PX,
    PLAN_MARGIN,
    START_SHRINK_MAX,
    PlaceRule,
    connected,
    disc_centre_cells,
    goal_min_distance,
    pick_place_dwell,
    pick_place_goals,
    pick_tolerance_px,
    place_points_ok,
    planning_blocked,
    planning_grid,
    planning_radii,
    reach_region,
    scene_planning_blocked,
    scene_planning_grid,
    select_pick_object,
    start_pinned,
    under_robot_distance,
)

SPEC = DEFAULT_ROBOT
NOMINAL = SPEC.radius + PLAN_MARGIN


def _empty(side: float, cs: float) -> np.ndarray:
    n = int(round(side / cs))
    return np.zeros((n, n), dtype=bool)


def test_footprint_is_the_cells_whose_centre_lies_within_the_padded_radius():
    cs = 0.05
    occ = _empty(3.0, cs)
    occ[0, 0] = True
    p = np.array([2.03, 0.71])
    blocked = planning_blocked(occ, cs, SPEC, p[None])
    foot = SPEC.object_radius + OBJECT_FOOTPRINT_PAD * cs
    rows, cols = np.indices(occ.shape)
    d = np.hypot((cols + 0.5) * cs - p[0], (rows + 0.5) * cs - p[1])
    np.testing.assert_array_equal(blocked, occ | (d <= foot))
    assert not occ[1:, 1:].any()  # the input is not modified
    assert planning_blocked(occ, cs, SPEC, np.zeros((0, 2))) is not occ


def test_object_touching_a_robot_is_carved_but_a_place_point_is_not():
    cs = 0.05
    occ = _empty(3.0, cs)
    start = np.array([[1.5, 1.5]])
    touching = np.array([[1.5 + NOMINAL + 0.02, 1.5]])  # inside the robot's planning disc + ro
    far = np.array([[2.6, 2.6]])
    blocked = planning_blocked(occ, cs, SPEC, np.concatenate([touching, far]), None, start)
    foot = SPEC.object_radius + OBJECT_FOOTPRINT_PAD * cs
    np.testing.assert_array_equal(blocked, disc_centre_cells(far, foot, occ.shape, cs))
    # Without robots, or as a place point, the same disc blocks.
    assert planning_blocked(occ, cs, SPEC, touching).any()
    as_place = planning_blocked(occ, cs, SPEC, far, touching, start)
    np.testing.assert_array_equal(
        as_place, disc_centre_cells(np.concatenate([touching, far]), foot, occ.shape, cs))


def test_planning_radii_shrink_to_clearance_and_half_gap():
    cs = 0.05
    occ = _empty(3.0, cs)
    starts = np.array([[0.21, 1.5], [1.5, 1.5], [1.9, 1.5], [2.5, 0.5]])
    radii = planning_radii(occ, cs, SPEC, starts)
    np.testing.assert_allclose(radii, [0.21 - 1e-6, 0.2 - 1e-6, 0.2 - 1e-6, NOMINAL])
    assert planning_radii(occ, cs, SPEC, np.zeros((0, 2))).shape == (0,)
    grid, r2 = planning_grid(occ, cs, SPEC, np.zeros((0, 2)), None, starts)
    np.testing.assert_array_equal(r2, radii)
    np.testing.assert_array_equal(grid.blocked, occ)
    assert planning_grid(occ, cs, SPEC, np.zeros((0, 2)))[1].shape == (0,)


def _wall_with_gap(gap_cells: int, cs: float = 0.02) -> np.ndarray:
    occ = _empty(3.0, cs)
    n = occ.shape[0]
    occ[:, 70:80] = True
    lo = n // 2 - gap_cells // 2
    occ[lo:lo + gap_cells, 70:80] = False
    return occ


def test_margin_fallback_only_when_the_margin_walls_a_goal_off():
    cs = 0.02
    start, pick, place = np.array([0.7, 1.5]), np.array([1.0, 1.5]), np.array([2.3, 1.5])
    # A 0.42 m gap: free for the bare radius (0.2), not with the margin (0.22).
    grid, radii = planning_grid(_wall_with_gap(21), cs, SPEC, np.zeros((0, 2)), None, start[None])
    assert radii[0] == pytest.approx(NOMINAL)
    goals = pick_place_goals(grid, SPEC, start, pick, place, radii[0])
    assert goals.radius == SPEC.radius and goals.feasible
    assert connected(grid, goals.radius, start, goals.regions)
    assert not connected(grid, NOMINAL, start, goals.regions[1:])
    assert goals.dwell == (SPEC.pick_duration, SPEC.place_duration)
    # A wide gap keeps the margin.
    wide, radii = planning_grid(_wall_with_gap(40), cs, SPEC, np.zeros((0, 2)), None, start[None])
    goals = pick_place_goals(wide, SPEC, start, pick, place, radii[0])
    assert goals.radius == pytest.approx(NOMINAL)
    # No gap: nothing helps, the regions exist but are not connected.
    closed, _ = planning_grid(_wall_with_gap(0), cs, SPEC, np.zeros((0, 2)))
    goals = pick_place_goals(closed, SPEC, start, pick, place, NOMINAL)
    assert goals.radius == SPEC.radius and goals.feasible
    assert not connected(closed, goals.radius, start, goals.regions)
    assert connected(closed, goals.radius, start, goals.regions[:1])
    assert not connected(closed, goals.radius, start, (np.zeros(closed.shape, bool),))


def test_goal_regions_are_annuli_by_default():
    cs = 0.05
    grid, _ = planning_grid(_empty(3.0, cs), cs, SPEC, np.zeros((0, 2)))
    pick, place = np.array([1.0, 1.0]), np.array([2.0, 2.0])
    goals = pick_place_goals(grid, SPEC, np.array([1.5, 1.5]), pick, place, NOMINAL)
    rows, cols = np.indices(grid.shape)
    for p, region in zip((pick, place), goals.regions, strict=True):
        d = np.hypot((cols + 0.5) * cs - p[0], (rows + 0.5) * cs - p[1])
        assert region.any()
        assert d[region].min() >= SPEC.radius + SPEC.object_radius
        assert d[region].max() <= SPEC.reach
    discs = pick_place_goals(grid, SPEC, np.array([1.5, 1.5]), pick, place, NOMINAL,
                             min_distance=0.0)
    assert all((a & ~b).sum() == 0 and b.sum() > a.sum()
               for a, b in zip(goals.regions, discs.regions, strict=True))


def test_env_plans_on_the_shared_grid():
    env = maner_env.parallel_env(image_size=96, n_agents=3, n_objects=8)
    env.reset(seed=5)
    u = env.unwrapped
    scene = u.scene
    starts = scene.robot_poses[:, :2].copy()
    places = scene.target_positions[:2]
    ref, ref_radii = u._planning_grid(starts, places, drop={1})
    keep = np.delete(scene.object_positions, 1, axis=0)
    grid, radii = planning_grid(scene.occupancy, scene.cell_size, scene.robot, keep, places,
                                starts)
    np.testing.assert_array_equal(grid.blocked, ref.blocked)
    np.testing.assert_array_equal(radii, ref_radii)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"cell_size": 0.0}, "cell_size"),
    ({"object_discs": np.zeros((2, 3))}, "object_discs"),
    ({"place_points": np.array([[np.nan, 1.0]])}, "place_points"),
    ({"occupancy": np.zeros(5, dtype=bool)}, "occupancy"),
])
def test_bad_arguments_raise(kwargs, match):
    args = {"occupancy": _empty(1.0, 0.05), "cell_size": 0.05, "robot_spec": SPEC,
            "object_discs": np.zeros((0, 2)), "place_points": None, "starts": None}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        planning_blocked(**args)


# ------------------------------------------------------------------------- scene forms
def test_scene_planning_grid_drops_objects_and_blocks_place_points(random_scene):
    scene = random_scene(4)
    starts = scene.robot_poses[:, :2]
    places = scene.target_positions[:2]
    grid, radii = scene_planning_grid(scene, places, drop=[1])
    keep = np.delete(scene.object_positions, 1, axis=0)
    ref, ref_radii = planning_grid(scene.occupancy, scene.cell_size, scene.robot, keep, places,
                                   starts)
    np.testing.assert_array_equal(grid.blocked, ref.blocked)
    np.testing.assert_array_equal(radii, ref_radii)
    # Dropping an object frees its footprint (unless a robot already carves it); nothing else.
    full = scene_planning_blocked(scene)
    lifted = scene_planning_blocked(scene, drop=[1])
    assert not (lifted & ~full).any()
    foot = disc_centre_cells(scene.object_positions[1:2],
                             scene.robot.object_radius + OBJECT_FOOTPRINT_PAD * scene.cell_size,
                             full.shape, scene.cell_size)
    assert not ((full & ~lifted) & ~foot).any()


def test_reach_region_dwell_and_pinned_follow_the_spec():
    cs = 0.05
    grid, _ = planning_grid(_empty(3.0, cs), cs, SPEC, np.zeros((0, 2)))
    p = np.array([1.5, 1.5])
    region = reach_region(grid, SPEC, p, NOMINAL)
    rows, cols = np.indices(grid.shape)
    d = np.hypot((cols + 0.5) * cs - p[0], (rows + 0.5) * cs - p[1])
    np.testing.assert_array_equal(region, (d >= goal_min_distance(SPEC)) & (d <= SPEC.reach))
    assert goal_min_distance(SPEC) == pytest.approx(SPEC.radius + SPEC.object_radius)
    assert pick_place_dwell(SPEC) == (SPEC.pick_duration, SPEC.place_duration)
    assert start_pinned(SPEC, SPEC.radius - START_SHRINK_MAX - 1e-6)
    assert not start_pinned(SPEC, SPEC.radius - START_SHRINK_MAX)


# ------------------------------------------------------------------------- place rule
def test_place_rule_checks_each_clearance(make_scene):
    ro, cs = SPEC.object_radius, 0.05
    scene = make_scene(3.0, [(0.6, 0.6)], [(2.0, 2.0), (2.5, 0.5)],
                       obstacles=[(1.0, 2.0, 1.5, 2.5)], cell_size=cs)
    rule = PlaceRule(scene)
    u = under_robot_distance(SPEC)
    assert u == pytest.approx(SPEC.radius + ro + PLAN_MARGIN)
    pts = np.array([
        [1.5, 1.0],                 # open floor: valid
        [ro - 1e-3, 1.5],           # disc leaves the arena
        [1.25, 2.25],               # inside the box
        [1.5 + ro - 0.01, 2.25],    # disc overlaps the box's edge cells
        [2.0 + 2 * ro - 1e-3, 2.0],  # overlaps object 0
        [2.0 + 2 * ro, 2.0],        # exactly 2 ro from object 0: valid
        [0.6 + u - 1e-3, 0.6],      # under the robot
        [0.6 + u, 0.6],             # exactly the under-robot distance: valid
    ])
    np.testing.assert_array_equal(rule.ok(pts), [1, 0, 0, 0, 0, 1, 0, 1])
    # The carried object does not count; claims and robots can be left out.
    assert rule.ok(pts[4:5], obj=0)[0]
    assert not rule.ok(pts[:1], claimed=pts[:1] + [2 * ro - 1e-3, 0])[0]
    assert rule.ok(pts[6:7], check_robots=False)[0]
    np.testing.assert_array_equal(place_points_ok(scene, pts), rule.ok(pts))


def test_the_margin_is_added_to_every_clearance(make_scene):
    ro, m = SPEC.object_radius, 0.03
    scene = make_scene(3.0, [(0.6, 0.6)], [(2.0, 2.0)])
    strict, loose = PlaceRule(scene, m), PlaceRule(scene)
    assert under_robot_distance(SPEC, m) == pytest.approx(under_robot_distance(SPEC) + m)
    just_ok = np.array([[2.0 + 2 * ro + 0.01, 2.0],                       # object gap
                        [0.6 + under_robot_distance(SPEC) + 0.01, 0.6],   # robot gap
                        [ro + 0.01, 1.5]])                                # border gap
    assert loose.ok(just_ok).all()
    assert not strict.ok(just_ok).any()
    assert strict.ok(just_ok + [[m, 0], [m, 0], [m, 0]]).all()
    with pytest.raises(ValueError, match="margin"):
        PlaceRule(scene, -0.01)
    with pytest.raises(ValueError, match="points"):
        place_points_ok(scene, np.zeros((2, 3)))


def test_pick_selection_is_the_nearest_object_within_tolerance():
    cam = Camera.for_arena(4.0, 480)
    tol = pick_tolerance_px(SPEC, cam)
    assert tol == pytest.approx(SPEC.object_radius * cam.pixels_per_meter + PICK_TOLERANCE_PX)
    uv = np.array([[100.0, 100.0], [130.0, 100.0]])
    assert select_pick_object(uv, (106.0, 100.0), tol) == 0
    assert select_pick_object(uv, (124.0, 100.0), tol) == 1
    assert select_pick_object(uv, (100.0, 100.0 + tol + 0.1), tol) == -1
    assert select_pick_object(np.zeros((0, 2)), (1.0, 1.0), tol) == -1


def test_tasking_is_a_re_export_of_rules():
    import maner_env.rules as rules
    import maner_env.tasking as tasking

    assert tasking.__all__ == rules.__all__
    assert all(getattr(tasking, n) is getattr(rules, n) for n in rules.__all__)


@pytest.mark.parametrize("margin", [0.0, 0.02, 0.033])
def test_static_cells_equal_the_static_rule_at_cell_centres(random_scene, margin):
    scene = random_scene(7, n_obstacles=12)
    rule = PlaceRule(scene, margin)
    rows, cols = np.indices(scene.occupancy.shape)
    centres = np.column_stack([(cols.ravel() + 0.5), (rows.ravel() + 0.5)]) * scene.cell_size
    expect = rule.static(centres).reshape(scene.occupancy.shape)
    np.testing.assert_array_equal(rule.static_cells, expect)
    assert expect.any() and (~expect).any()


# ---------------------------------------------------------------------------- a step's query
_GAP_WALLS = [(1.45, 0.0, 1.55, 1.2), (1.45, 1.8, 1.55, 3.0)]  # a wall at x = 1.5, gap y 1.2-1.8


def test_step_goals_drops_an_object_that_walls_off_its_own_place(make_scene):
    from maner_env.actions import pick_place_action
    from maner_env.rules import step_goals

    # The object sits in the only gap: the place point beyond it is walled off by the
    # object itself until it is picked, so the env leaves it out of σ's grid.
    scene = make_scene(3.0, robots=[(0.7, 1.5)], objects=[(1.5, 1.5)],
                       targets=[(2.3, 1.5)], obstacles=_GAP_WALLS)
    place = np.array([2.3, 1.5])
    grid, radii = scene_planning_grid(scene, place[None])
    goals = pick_place_goals(grid, SPEC, scene.robot_poses[0, :2], scene.object_positions[0],
                             place, radii[0])
    assert not connected(grid, goals.radius, scene.robot_poses[0, :2], goals.regions)
    q = step_goals(scene, scene.robot_poses[:, :2], [(0, 0, place)])
    assert q.failed == {} and q.dropped == frozenset({0})
    assert connected(q.grid, q.radii[0], scene.robot_poses[0, :2], tuple(q.goals[0]))
    assert q.dwell[0] == [SPEC.pick_duration, SPEC.place_duration]
    # The env executes that query: the object crosses the gap.
    env = maner_env.parallel_env(n_agents=1, n_objects=1, image_size=240)
    env.reset(seed=0, options={"scene": scene})
    cam = env.unwrapped.camera
    act = pick_place_action(cam.world_to_pixel(scene.object_positions[0]),
                            cam.world_to_pixel(place))
    agent = env.agents[0]
    _, _, _, _, infos = env.step({agent: act})
    assert infos[agent]["action_status"] == "placed"


def test_step_goals_fails_a_robot_the_waiting_ones_wall_off(make_scene):
    from maner_env.rules import step_goals

    # Robot 1 waits in the gap; robot 0's object and place point are beyond it.
    scene = make_scene(3.0, robots=[(0.7, 1.5), (1.5, 1.5)], objects=[(2.3, 0.9)],
                       targets=[(2.3, 2.1)], obstacles=_GAP_WALLS)
    q = step_goals(scene, scene.robot_poses[:, :2], [(0, 0, np.array([2.3, 2.1]))])
    assert q.failed == {0: "a robot that waits this step walls off the goals"}
    assert q.goals == [[], []] and q.dropped == frozenset()
    # With both robots claimed nobody waits, so nothing is failed before the search.
    q2 = step_goals(scene, scene.robot_poses[:, :2],
                    [(0, 0, np.array([2.3, 2.1])), (1, 0, np.array([2.3, 2.4]))])
    assert 0 not in q2.failed


def test_robot_reason_keeps_only_the_robots_own_part():
    from maner_env.rules import robot_reason

    joint = ("no path for robot 0: goal 0 is unreachable from its start (walled off); "
             "robots [2] stay at their start: expansion budget of 40000 exhausted after 2 "
             "ordering(s) (robot 2 unplanned)")
    assert robot_reason(joint, 0) == ("no path for robot 0: goal 0 is unreachable from its "
                                      "start (walled off)")
    assert "budget" not in robot_reason(joint, 0)  # robot 2's budget is not robot 0's
    assert "budget" in robot_reason(joint, 2)
    assert robot_reason("planner failed", 1) == "planner failed"
