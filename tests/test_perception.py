"""Tests of the classical perception against rendered ground truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from maner_agents.perception import PerceptionConfig, SceneEstimate, perceive, perceive_target
from maner_env.camera import Camera
from maner_env.config import EnvConfig
from maner_env.generator import generate_scene
from maner_env.palette import OBJECT_CLASS_RGB
from maner_env.render import SceneRenderer, apply_image_noise
from maner_env.scene import Obstacle, Scene

R_OBJ = 0.05


def _match(est: SceneEstimate, pos: np.ndarray, cols: np.ndarray, cam: Camera) -> np.ndarray:
    """Pixel errors of a one-to-one same-colour matching; asserts counts and colours agree."""
    assert est.n_objects == len(pos), (est.n_objects, len(pos))
    errs = []
    for c in range(3):
        t = cam.world_to_pixel(pos[cols == c])
        e = est.object_pixels[est.object_colors == c]
        assert len(t) == len(e), f"colour {c}: {len(e)} found, {len(t)} true"
        if len(t):
            d = np.linalg.norm(t[:, None] - e[None], axis=2)
            ri, ci = linear_sum_assignment(d)
            errs.extend(d[ri, ci])
    return np.asarray(errs)


def _match_world(est: SceneEstimate, pos: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """World-position errors (m) of a one-to-one same-colour matching of the estimate's
    ``object_positions`` to the true ``pos``; asserts the counts per colour agree."""
    errs = []
    for c in range(3):
        t, e = pos[cols == c], est.object_positions[est.object_colors == c]
        assert len(t) == len(e), f"colour {c}: {len(e)} found, {len(t)} true"
        if len(t):
            d = np.linalg.norm(t[:, None] - e[None], axis=2)
            ri, ci = linear_sum_assignment(d)
            errs.extend(d[ri, ci])
    return np.asarray(errs)


def _robot_errors(est: SceneEstimate, poses: np.ndarray, cam: Camera) -> tuple[float, float]:
    assert est.robot_found[: len(poses)].all()
    pix = cam.world_to_pixel(poses[:, :2])
    dpos = np.linalg.norm(est.robot_pixels[: len(poses)] - pix, axis=1).max()
    dh = np.abs(np.angle(np.exp(1j * (est.robot_headings[: len(poses)] - poses[:, 2])))).max()
    return float(dpos), float(dh)


def _hand_scene(floor_gray: int = 180) -> Scene:
    """Touching clusters, an object against an obstacle and objects against robots."""
    d = 2 * R_OBJ + 1e-4  # touching
    pos = [
        (1.0, 1.0), (1.0 + d, 1.0),  # same-colour pair (red)
        (2.0, 1.0), (2.0 + d, 1.0), (2.0 + d / 2, 1.0 + d * np.sqrt(3) / 2),  # triangle (green)
        (1.0, 2.0), (1.0 + d, 2.0), (1.0 + 2 * d, 2.0), (1.0 + 3 * d, 2.0),  # row of 4 (blue)
        (3.0, 2.0), (3.0 + d, 2.0),  # red touching green
        (3.5 - R_OBJ - 1e-4, 3.5),  # against the obstacle's left edge (x = 3.5)
        (1.5 + 0.25 + 1e-4, 3.5),  # against robot 0 (at 1.5, 3.5), right side
        (1.5, 3.5 - 0.25 - 1e-4),  # against robot 0, above
        (2.6 - 0.25 - 1e-4, 4.2),  # against robot 1 (at 2.6, 4.2), left side
    ]
    cols = [0, 0, 1, 1, 1, 2, 2, 2, 2, 0, 1, 2, 1, 0, 2]
    pos = np.asarray(pos, dtype=np.float64)
    cols = np.asarray(cols, dtype=np.int64)
    rng = np.random.default_rng(5)
    rgb = np.clip(np.asarray(OBJECT_CLASS_RGB)[cols] + rng.normal(0, 12, (len(cols), 3)), 0, 255)
    box = Obstacle("box", (np.array([[3.5, 3.0], [4.3, 3.0], [4.3, 4.0], [3.5, 4.0]]),))
    tri = Obstacle("triangle", (np.array([[0.5, 4.0], [1.0, 4.0], [0.7, 4.6]]),))
    return Scene(
        arena_size=5.0,
        robot_poses=np.array([[1.5, 3.5, 0.3], [2.6, 4.2, -2.0], [4.0, 1.0, 2.5]]),
        object_positions=pos,
        object_colors=cols,
        object_rgb=rgb.astype(np.uint8),
        target_positions=pos + np.array([0.0, 0.2]) * 0,
        target_colors=cols.copy(),
        obstacles=(box, tri),
        occupancy=np.zeros((50, 50), bool),
        cell_size=0.1,
        floor_gray=floor_gray,
        task="random",
    )


@pytest.fixture(scope="module")
def generated() -> list[tuple[Scene, Camera, SceneRenderer]]:
    rng = np.random.default_rng(2024)
    out = []
    for n_agents, n_objects, task in [(2, 8, "shuffle"), (3, 16, "sort"), (4, 24, "random"),
                                      (4, 24, "sort"), (2, 20, "mixed"), (3, 12, "mixed")]:
        cfg = EnvConfig(n_agents=n_agents, n_objects=n_objects, task=task)
        sc = generate_scene(cfg, rng)
        cam = Camera.for_arena(sc.arena_size, cfg.image_size)
        out.append((sc, cam, SceneRenderer(sc, cam)))
    return out


def test_generated_scenes_match_truth(generated):
    for sc, cam, ren in generated:
        est = perceive(ren.current(sc), cam, n_robots=sc.n_robots, robot=sc.robot)
        errs = _match(est, sc.object_positions, sc.object_colors, cam)
        assert np.median(errs) < 0.2 and errs.max() < 0.5
        # World positions agree with the truth too (within a tenth of an object radius), after
        # a one-to-one same-colour matching to scene.object_positions ...
        world_err = _match_world(est, sc.object_positions, sc.object_colors)
        assert world_err.max() < 0.1 * R_OBJ
        # ... and are the pixel centroids mapped through the camera.
        np.testing.assert_allclose(est.object_positions, cam.pixel_to_world(est.object_pixels),
                                   atol=1e-9)
        dpos, dh = _robot_errors(est, sc.robot_poses, cam)
        assert dpos < 0.5 and dh < np.radians(5)
        assert np.allclose(est.robot_positions, sc.robot_poses[:, :2], atol=0.01)


def test_generated_targets_match_truth(generated):
    for sc, cam, ren in generated:
        est = perceive_target(ren.target(), cam, robot=sc.robot)
        errs = _match(est, sc.target_positions, sc.target_colors, cam)
        assert errs.max() < 0.5
        assert est.n_robots == 0


@pytest.mark.parametrize("gray", [128, 255])
def test_touching_objects_obstacles_robots(gray):
    sc = _hand_scene(gray)
    cam = Camera.for_arena(sc.arena_size, 480)
    est = perceive(SceneRenderer(sc, cam).current(sc), cam, n_robots=3)
    errs = _match(est, sc.object_positions, sc.object_colors, cam)
    assert np.median(errs) < 0.3 and errs.max() < 1.0
    dpos, dh = _robot_errors(est, sc.robot_poses, cam)
    assert dpos < 0.5 and dh < np.radians(5)
    assert est.floor_gray == pytest.approx(gray, abs=1)


def _pack(n: int, hexagonal: bool, cols: np.ndarray, rng: np.random.Generator) -> Scene:
    """An n x n pack of touching objects (square or hexagonal) near the arena corner."""
    d = 2 * R_OBJ + 1e-4
    pos = np.array([(0.5 + i * d + (j % 2) * d / 2 * hexagonal,
                     0.5 + j * d * (np.sqrt(3) / 2 if hexagonal else 1.0))
                    for i in range(n) for j in range(n)])
    s = _hand_scene().copy()
    s.object_positions = pos
    s.object_colors = cols
    s.object_rgb = np.clip(np.asarray(OBJECT_CLASS_RGB)[cols] + rng.normal(0, 12, (len(cols), 3)),
                           0, 255).astype(np.uint8)
    return s


@pytest.mark.parametrize("n,hexagonal,mixed", [(3, True, False), (4, False, False),
                                               (4, True, True), (5, False, True)])
def test_dense_packs(n, hexagonal, mixed):
    rng = np.random.default_rng(n + 10 * hexagonal)
    cols = rng.integers(0, 3, n * n) if mixed else np.full(n * n, 2)
    sc = _pack(n, hexagonal, cols, rng)
    cam = Camera.for_arena(sc.arena_size, 480)
    est = perceive(SceneRenderer(sc, cam).current(sc), cam, n_robots=3)
    errs = _match(est, sc.object_positions, sc.object_colors, cam)
    assert errs.max() < 0.6


def test_blurred_pack_without_single_objects():
    # No isolated object to calibrate against: the blur is measured on the robot rings.
    rng = np.random.default_rng(3)
    sc = _pack(3, False, np.zeros(9, np.int64), rng)
    cam = Camera.for_arena(sc.arena_size, 480)
    img = apply_image_noise(SceneRenderer(sc, cam).current(sc), blur=2.0)
    est = perceive(img, cam, n_robots=3)
    errs = _match(est, sc.object_positions, sc.object_colors, cam)
    assert errs.max() < 1.5


def test_rotated_offset_camera_round_trip():
    sc = _hand_scene()
    cam = Camera(480, 84.0, offset=(60.0, 20.0), theta=0.15)
    est = perceive(SceneRenderer(sc, cam).current(sc), cam, n_robots=3)
    _match(est, sc.object_positions, sc.object_colors, cam)
    # pixel -> world -> pixel round trip of the estimates
    back = cam.world_to_pixel(est.object_positions)
    assert np.allclose(back, est.object_pixels, atol=1e-9)
    # world estimates against the truth (object radius 0.05 m ~ 4.2 px here)
    d = np.linalg.norm(est.object_positions[:, None] - sc.object_positions[None], axis=2)
    assert d.min(axis=1).max() < 0.01
    dpos, dh = _robot_errors(est, sc.robot_poses, cam)
    assert dpos < 0.5 and dh < np.radians(5)


def test_occupancy_and_masks():
    sc = _hand_scene()
    cam = Camera.for_arena(sc.arena_size, 480)
    est = perceive(SceneRenderer(sc, cam).current(sc), cam, n_robots=3)
    truth = np.zeros((480, 480), np.uint8)
    for ob in sc.obstacles:
        for part in ob.parts:
            uv = cam.world_to_pixel(part) - 0.5
            cv2.fillPoly(truth, [np.rint(uv * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
    truth = truth.astype(bool)
    iou = (truth & est.obstacle_mask).sum() / (truth | est.obstacle_mask).sum()
    assert iou > 0.97
    assert est.blocked.dtype == bool and est.blocked.shape == (480, 480)
    assert (est.blocked & ~est.obstacle_mask).sum() > 0
    for u, v in est.object_pixels:
        assert est.blocked[int(v), int(u)]
    for u, v in est.robot_pixels:
        assert est.robot_mask[int(v), int(u)] and not est.blocked[int(v), int(u)]
    assert not est.blocked[5, 5] and not est.obstacle_mask[5, 5]
    # Label image: one label per object, each object's mask holds its centroid.
    assert est.object_labels.max() == est.n_objects
    for i, (u, v) in enumerate(est.object_pixels):
        m = est.object_mask(i)
        assert m[int(v), int(u)] and 40 < m.sum() < 140
    with pytest.raises(ValueError, match="i must be"):
        est.object_mask(est.n_objects)


def test_robot_indices_and_missing():
    sc = _hand_scene()
    cam = Camera.for_arena(sc.arena_size, 480)
    img = SceneRenderer(sc, cam).current(sc)
    est = perceive(img, cam, n_robots=4)
    assert est.robot_found.tolist() == [True, True, True, False]
    assert np.isnan(est.robot_positions[3]).all() and np.isnan(est.robot_headings[3])
    auto = perceive(img, cam)
    assert auto.n_robots == 3 and auto.robot_found.all()
    two = sc.copy()
    two.robot_poses = sc.robot_poses[[0, 2]]  # robot 2 is drawn with ring colour 1 then
    est2 = perceive(SceneRenderer(two, cam).current(two), cam, n_robots=2)
    assert est2.robot_found.all()
    assert np.allclose(est2.robot_positions, two.robot_poses[:, :2], atol=0.01)


def test_hidden_carried_object_not_detected():
    sc = _hand_scene()
    cam = Camera.for_arena(sc.arena_size, 480)
    hidden = np.zeros(sc.n_objects, bool)
    hidden[[0, 12]] = True
    est = perceive(SceneRenderer(sc, cam).current(sc, hidden=hidden), cam, n_robots=3)
    _match(est, sc.object_positions[~hidden], sc.object_colors[~hidden], cam)


@pytest.mark.parametrize("knobs", [dict(noise_std=10.0), dict(blur=1.5), dict(lighting=0.4),
                                   dict(noise_std=5.0, blur=1.0, lighting=0.2)])
def test_robust_to_image_noise(generated, knobs):
    rng = np.random.default_rng(11)
    for sc, cam, ren in generated[:3]:
        img = apply_image_noise(ren.current(sc), rng=rng, **knobs)
        est = perceive(img, cam, n_robots=sc.n_robots, robot=sc.robot)
        errs = _match(est, sc.object_positions, sc.object_colors, cam)
        assert np.median(errs) < 0.5 and errs.max() < 1.5
        dpos, _ = _robot_errors(est, sc.robot_poses, cam)
        assert dpos < 1.0
        if "noise_std" in knobs:
            assert est.noise_std == pytest.approx(knobs["noise_std"], rel=0.25)


def test_empty_floor():
    sc = _hand_scene()
    sc.object_positions = np.zeros((0, 2))
    sc.object_colors = np.zeros(0, np.int64)
    sc.object_rgb = np.zeros((0, 3), np.uint8)
    sc.robot_poses = np.zeros((0, 3))
    sc.obstacles = ()
    sc.target_positions = np.zeros((0, 2))
    sc.target_colors = np.zeros(0, np.int64)
    cam = Camera.for_arena(sc.arena_size, 128)
    est = perceive(SceneRenderer(sc, cam).current(sc), cam, n_robots=0)
    assert est.n_objects == 0 and est.object_positions.shape == (0, 2)
    assert not est.blocked.any() and est.n_robots == 0


def test_bad_inputs():
    cam = Camera.for_arena(5.0, 64)
    good = np.full((64, 64, 3), 200, np.uint8)
    perceive(good, cam)
    with pytest.raises(ValueError, match="image"):
        perceive(good.astype(np.float32), cam)
    with pytest.raises(ValueError, match="image"):
        perceive(good[:, :, 0], cam)
    with pytest.raises(ValueError, match="image"):
        perceive(np.zeros((64, 64, 4), np.uint8), cam)
    with pytest.raises(ValueError, match="image_size"):
        perceive(np.zeros((80, 80, 3), np.uint8), cam)
    with pytest.raises(ValueError, match="image"):
        perceive([[1, 2, 3]], cam)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="camera"):
        perceive(good, "camera")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="n_robots"):
        perceive(good, cam, n_robots=9)
    with pytest.raises(ValueError, match="n_robots"):
        perceive(good, cam, n_robots=-1)
    with pytest.raises(ValueError, match="image"):
        perceive_target(good.astype(np.int64), cam)
    with pytest.raises(ValueError, match="min_object_mass"):
        PerceptionConfig(min_object_mass=-1.0)
    with pytest.raises(ValueError, match="kmeans_iters"):
        PerceptionConfig(kmeans_iters=0)
