"""Physics execution (maner_env.physics) on hand-made scenes and hand-made timed paths."""

from __future__ import annotations

import numpy as np
import pytest

from maner_env.physics import PhysicsParams, PhysicsWorld, PickPlace
from maner_env.scene import Scene

L = 5.0
CS = 0.05


@pytest.fixture
def make_scene(make_scene):
    """``make_scene(robots, objects=(), obstacles=())``: an L-metre scene (tests/conftest.py)
    whose targets are the objects' own positions."""
    return lambda robots, objects=(), obstacles=(): make_scene(
        L, np.asarray(robots, dtype=float).reshape(-1, 3), objects, obstacles=obstacles,
        cell_size=CS, floor_gray=200)


def straight(p0, p1, speed=0.2, t0=0.0) -> np.ndarray:
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    t1 = t0 + np.linalg.norm(p1 - p0) / speed
    return np.array([[t0, *p0], [t1, *p1]])


def test_tracks_timed_path_and_integrates_distance(make_scene):
    scene = make_scene([[1.0, 1.0, 0.0], [4.0, 4.0, 0.0]])
    path = np.array([[0.0, 1.0, 1.0], [10.0, 3.0, 1.0], [12.0, 3.0, 1.0], [20.0, 3.0, 2.6]])
    world = PhysicsWorld(scene, np.random.default_rng(0))
    rec: list[np.ndarray] = []
    rep = world.execute([path, None], on_frame=lambda t: rec.append(scene.robot_poses[:, :2]))
    assert rep.steps == 200 and rep.duration == pytest.approx(20.0)
    np.testing.assert_allclose(scene.robot_poses[0, :2], [3.0, 2.6], atol=0.01)
    np.testing.assert_allclose(scene.robot_poses[1, :2], [4.0, 4.0], atol=1e-9)
    # Heading follows the last leg (+y).
    assert scene.robot_poses[0, 2] == pytest.approx(np.pi / 2, abs=1e-3)
    # DT equals an independent integration of the positions recorded at every physics step.
    traj = np.stack(rec)  # (steps + 1, M, 2)
    assert traj.shape == (201, 2, 2)
    independent = np.linalg.norm(np.diff(traj, axis=0), axis=-1).sum(axis=0)
    np.testing.assert_allclose(rep.distance, independent, rtol=1e-12, atol=1e-12)
    assert rep.distance[0] == pytest.approx(3.6, abs=0.02)
    assert rep.distance[1] == 0.0
    assert rep.collisions == {"robot_robot": 0, "robot_object": 0, "robot_obstacle": 0}


def test_speed_is_clipped_to_hardware_limit(make_scene):
    scene = make_scene([[1.0, 1.0, 0.0]])
    params = PhysicsParams()
    world = PhysicsWorld(scene, np.random.default_rng(0), params=params)
    rec: list[np.ndarray] = []
    # Reference teleports 3 m away at t = 0: the robot must not exceed 1.18 * 0.22 m/s.
    path = np.array([[0.0, 4.0, 1.0], [5.0, 4.0, 1.0]])
    world.execute([path], on_frame=lambda t: rec.append(scene.robot_poses[0, :2].copy()))
    step = np.linalg.norm(np.diff(np.stack(rec), axis=0), axis=-1)
    vmax = params.speed_headroom * scene.robot.max_speed
    assert step.max() <= vmax * params.dt * (1 + 1e-6)
    assert step.max() >= 0.99 * vmax * params.dt


def test_pick_and_place_moves_object(make_scene):
    scene = make_scene([[1.0, 1.0, 0.0]], objects=[[1.35, 1.0], [3.0, 3.0]])
    spec = scene.robot
    # Robot is 0.35 m from object 0 (within reach 0.4): pick during a dwell, drive, place.
    path = np.array([[0.0, 1.0, 1.0], [2.0, 1.0, 1.0], [12.0, 3.0, 1.0], [14.0, 3.0, 1.0]])
    task = PickPlace(robot=0, obj=0, pick_time=spec.pick_duration,
                     place_xy=(3.3, 1.0), place_time=14.0)
    world = PhysicsWorld(scene, np.random.default_rng(0))
    seen: list[np.ndarray] = []
    rep = world.execute([path], [task], on_frame=lambda t: seen.append(scene.object_positions[0]))
    assert rep.status == {0: "placed"}
    np.testing.assert_allclose(scene.object_positions[0], [3.3, 1.0], atol=1e-9)
    np.testing.assert_allclose(scene.object_positions[1], [3.0, 3.0], atol=1e-9)
    # While carried the object rides at the robot's centre.
    mid = seen[80]  # t = 8 s
    assert abs(mid[1] - 1.0) < 0.02 and 2.0 < mid[0] < 2.8
    assert rep.collisions["robot_object"] == 0


def test_pick_missed_when_out_of_reach(make_scene):
    scene = make_scene([[1.0, 1.0, 0.0]], objects=[[2.0, 1.0]])
    task = PickPlace(0, 0, pick_time=1.0, place_xy=(1.0, 2.0), place_time=2.0)
    world = PhysicsWorld(scene, np.random.default_rng(0))
    rep = world.execute([None], [task])
    assert rep.status == {0: "pick_missed"}
    np.testing.assert_allclose(scene.object_positions[0], [2.0, 1.0])


def test_place_on_obstacle_goes_to_nearby_free_spot(make_scene, box):
    obstacle = box(1.5, 0.5, 2.5, 1.5)
    scene = make_scene([[1.0, 1.0, 0.0]], objects=[[1.0, 1.35]], obstacles=[obstacle])
    task = PickPlace(0, 0, pick_time=1.0, place_xy=(1.55, 1.0), place_time=2.0)
    world = PhysicsWorld(scene, np.random.default_rng(0))
    rep = world.execute([None], [task])
    assert rep.status == {0: "placed_nearby"}
    xy = scene.object_positions[0]
    assert np.linalg.norm(xy - [1.0, 1.0]) <= scene.robot.reach + 1e-9
    assert xy[0] <= 1.5 - scene.robot.object_radius + 1e-9  # outside the box
    assert world.spot_is_free(xy, ignore_object=0)


def test_obstacle_stops_robot_and_collision_is_counted(make_scene, box):
    obstacle = box(2.0, 0.0, 2.5, 2.0)
    scene = make_scene([[1.0, 1.0, 0.0]], obstacles=[obstacle])
    world = PhysicsWorld(scene, np.random.default_rng(0))
    rep = world.execute([straight([1.0, 1.0], [3.0, 1.0])])
    assert rep.collisions["robot_obstacle"] >= 1
    assert rep.robot_collisions[0] >= 1
    # The body never penetrates the obstacle beyond pymunk's slop.
    assert scene.robot_poses[0, 0] <= 2.0 - scene.robot.radius + 0.01


def test_walls_keep_robot_inside(make_scene):
    scene = make_scene([[0.5, 2.5, 0.0]])
    world = PhysicsWorld(scene, np.random.default_rng(0))
    rep = world.execute([straight([0.5, 2.5], [-1.0, 2.5])])
    assert scene.robot_poses[0, 0] >= scene.robot.radius - 0.01
    assert rep.collisions["robot_obstacle"] >= 1


def test_robot_robot_collision_counted(make_scene):
    scene = make_scene([[1.0, 2.5, 0.0], [4.0, 2.5, np.pi]])
    world = PhysicsWorld(scene, np.random.default_rng(0))
    rep = world.execute([straight([1.0, 2.5], [4.0, 2.5]), straight([4.0, 2.5], [1.0, 2.5])])
    assert rep.collisions["robot_robot"] >= 1
    assert np.all(rep.robot_collisions >= 1)
    gap = np.linalg.norm(scene.robot_poses[0, :2] - scene.robot_poses[1, :2])
    assert gap >= 2 * scene.robot.radius - 0.02


def test_pushed_object_slides_and_stops(make_scene):
    scene = make_scene([[1.0, 2.5, 0.0]], objects=[[2.0, 2.5]])
    world = PhysicsWorld(scene, np.random.default_rng(0))
    rep = world.execute([straight([1.0, 2.5], [2.5, 2.5])], duration=10.0)
    assert rep.collisions["robot_object"] >= 1
    obj = scene.object_positions[0]
    # Pushed ahead of the robot, then left at rest (floor friction; velocities zeroed).
    assert obj[0] > 2.5 + scene.robot.radius
    assert all(b.velocity.length == 0.0 for b in world.object_bodies)


def _run(scene: Scene, seed: int, noise: float):
    s = scene.copy()
    world = PhysicsWorld(s, np.random.default_rng(seed), execution_noise=noise)
    path = np.array([[0.0, 1.0, 1.0], [10.0, 3.0, 1.0], [20.0, 3.0, 3.0]])
    rep = world.execute([path, straight([4.0, 4.0], [4.0, 2.0])],
                        [PickPlace(0, 0, 1.0, (3.3, 3.0), 20.0)])
    return s, rep


def test_deterministic_and_noise_is_seeded(make_scene):
    scene = make_scene([[1.0, 1.0, 0.0], [4.0, 4.0, 0.0]], objects=[[1.3, 1.0], [2.0, 2.0]])
    a, ra = _run(scene, 3, 0.0)
    b, rb = _run(scene, 4, 0.0)
    np.testing.assert_array_equal(a.robot_poses, b.robot_poses)
    np.testing.assert_array_equal(ra.distance, rb.distance)
    c, rc = _run(scene, 3, 0.02)
    d, rd = _run(scene, 3, 0.02)
    e, _ = _run(scene, 5, 0.02)
    np.testing.assert_array_equal(c.robot_poses, d.robot_poses)
    np.testing.assert_array_equal(c.object_positions, d.object_positions)
    np.testing.assert_array_equal(rc.distance, rd.distance)
    assert not np.array_equal(c.robot_poses, e.robot_poses)
    assert not np.array_equal(c.object_positions, a.object_positions)


def test_execution_noise_tracking_error_is_calibrated(make_scene):
    sigma = 0.03
    scene = make_scene([[0.5, 0.5, 0.0]])
    world = PhysicsWorld(scene, np.random.default_rng(0), execution_noise=sigma)
    speed = scene.robot.max_speed
    path = straight([0.5, 0.5], [4.5, 4.5], speed=speed)
    errors: list[np.ndarray] = []

    def frame(t: float) -> None:
        ref = np.array([np.interp(t, path[:, 0], path[:, k]) for k in (1, 2)])
        errors.append(scene.robot_poses[0, :2] - ref)

    world.execute([path], duration=float(path[-1, 0]), on_frame=frame)
    err = np.stack(errors)[40:-5]  # drop the transient
    assert 0.4 * sigma < err.std(axis=0).mean() < 2.0 * sigma


@pytest.mark.parametrize(
    "kwargs",
    [{"dt": 0.0}, {"dt": 1.0}, {"position_gain": 20.0}, {"speed_headroom": 0.5},
     {"robot_mass": 0.0}, {"iterations": 0}, {"reach_tolerance": -1.0}],
)
def test_bad_params_raise(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        PhysicsParams(**kwargs)


def test_bad_execute_arguments_raise(make_scene):
    scene = make_scene([[1.0, 1.0, 0.0]], objects=[[2.0, 2.0]])
    world = PhysicsWorld(scene, np.random.default_rng(0))
    with pytest.raises(ValueError, match="one entry per robot"):
        world.execute([None, None])
    with pytest.raises(ValueError, match="paths\\[0\\]"):
        world.execute([np.zeros((3, 2))])
    with pytest.raises(ValueError, match="non-decreasing"):
        world.execute([np.array([[1.0, 1.0, 1.0], [0.0, 1.0, 1.0]])])
    with pytest.raises(ValueError, match="task object"):
        world.execute([None], [PickPlace(0, 5, 1.0, (1.0, 1.0), 2.0)])
    with pytest.raises(ValueError, match="execution_noise"):
        PhysicsWorld(scene, np.random.default_rng(0), execution_noise=-1.0)
    # Still usable afterwards.
    rep = world.execute([straight([1.0, 1.0], [1.5, 1.0])])
    assert rep.distance[0] == pytest.approx(0.5, abs=0.01)


def test_collision_debounce_merges_quick_recontacts(make_scene, box):
    obstacle = box(2.0, 0.0, 2.5, 5.0)
    scene = make_scene([[1.0, 2.5, 0.0]], obstacles=[obstacle])
    x_touch = 2.0 - scene.robot.radius + 0.05  # reference inside the box: keeps pressing
    x_back = x_touch - 0.1
    # Press, back off briefly (< 1 s), press again: one collision.
    quick = np.array([[0.0, 1.0, 2.5], [4.0, x_touch, 2.5], [6.0, x_touch, 2.5],
                      [6.4, x_back, 2.5], [6.8, x_touch, 2.5], [9.0, x_touch, 2.5]])
    world = PhysicsWorld(scene, np.random.default_rng(0))
    assert world.execute([quick]).collisions["robot_obstacle"] == 1
    scene = make_scene([[1.0, 2.5, 0.0]], obstacles=[obstacle])
    world = PhysicsWorld(scene, np.random.default_rng(0),
                         params=PhysicsParams(collision_debounce=0.0))
    assert world.execute([quick]).collisions["robot_obstacle"] == 2  # really separated
    # Same, but standing clear for 3 s before pressing again: two collisions.
    scene = make_scene([[1.0, 2.5, 0.0]], obstacles=[obstacle])
    slow = np.array([[0.0, 1.0, 2.5], [4.0, x_touch, 2.5], [6.0, x_touch, 2.5],
                     [6.6, x_back, 2.5], [9.6, x_back, 2.5], [10.2, x_touch, 2.5],
                     [12.0, x_touch, 2.5]])
    world = PhysicsWorld(scene, np.random.default_rng(0))
    assert world.execute([slow]).collisions["robot_obstacle"] == 2
