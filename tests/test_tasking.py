"""maner_env.tasking: σ's macro-step grid, planning radii, connectivity and pick-place goals."""

from __future__ import annotations

import numpy as np
import pytest

import maner_env
from maner_env.robot import DEFAULT_ROBOT
from maner_env.tasking import (
    OBJECT_FOOTPRINT_PAD,
    PLAN_MARGIN,
    connected,
    disc_centre_cells,
    pick_place_goals,
    planning_blocked,
    planning_grid,
    planning_radii,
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
