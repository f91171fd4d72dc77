"""Tests of the top-down renderer and the image-side noise knobs."""

from __future__ import annotations

import numpy as np
import pytest

from maner_env.camera import Camera
from maner_env.palette import OBJECT_CLASS_RGB, OBSTACLE_RGB, ROBOT_BODY_RGB, ROBOT_ID_RGB
from maner_env.render import (
    ROBOT_RING_INNER_FRAC,
    ROBOT_RING_OUTER_FRAC,
    SEPARATOR_WIDTH,
    ImageNoise,
    SceneRenderer,
    apply_image_noise,
    lighting_field,
)
from maner_env.scene import Scene


@pytest.fixture
def scene_with(make_scene):
    """``scene_with(floor_gray=180)``: 5 m shuffle scene, 3 objects, 2 robots, one box
    (tests/conftest.py builder, 0.1 m cells)."""
    pos = [(1.0, 1.0), (2.5, 2.0), (4.0, 4.2)]
    return lambda floor_gray=180: make_scene(
        5.0, [(1.0, 4.0, 0.0), (4.0, 3.0, np.pi / 2)], pos, [0, 1, 2], pos[::-1], [2, 1, 0],
        [(3.0, 0.5, 4.0, 1.5)], cell_size=0.1, floor_gray=floor_gray, task="shuffle")


@pytest.fixture()
def setup(scene_with) -> tuple[Scene, Camera, SceneRenderer]:
    scene = scene_with()
    cam = Camera.for_arena(5.0, 480)
    return scene, cam, SceneRenderer(scene, cam)


def _px(cam: Camera, xy) -> tuple[int, int]:
    """(row, col) index of the pixel containing world point xy."""
    u, v = cam.world_to_pixel(np.asarray(xy, float))
    return int(v), int(u)


def test_dtype_shape_contiguous(setup):
    scene, cam, r = setup
    for img in (r.current(scene), r.target()):
        assert img.dtype == np.uint8 and img.shape == (480, 480, 3)
        assert img.flags["C_CONTIGUOUS"]
    sbs = r.side_by_side(scene)
    assert sbs.shape == (480, 960 + SEPARATOR_WIDTH, 3) and sbs.dtype == np.uint8


def test_colours_at_known_points(setup):
    scene, cam, r = setup
    cur = r.current(scene)
    assert (cur[_px(cam, (0.2, 0.2))] == scene.floor_gray).all()
    assert (cur[_px(cam, (3.5, 1.0))] == OBSTACLE_RGB).all()
    for p, rgb in zip(scene.object_positions, scene.object_rgb, strict=True):
        assert (cur[_px(cam, p)] == rgb).all()
    # Robot 0 at (1, 4): centre is body colour, ring colour between the ring radii.
    assert (cur[_px(cam, (1.0, 4.0 - 0.1))] == ROBOT_BODY_RGB).all()
    ring_r = scene.robot.radius * (ROBOT_RING_INNER_FRAC + ROBOT_RING_OUTER_FRAC) / 2
    assert (cur[_px(cam, (1.0 - ring_r, 4.0))] == ROBOT_ID_RGB[0]).all()
    assert (cur[_px(cam, (4.0, 3.0 - ring_r))] == ROBOT_ID_RGB[1]).all()
    # Heading tick: robot 0 faces +x, so a point ahead of the centre is ring-coloured.
    assert (cur[_px(cam, (1.0 + 0.06, 4.0))] == ROBOT_ID_RGB[0]).all()
    assert (cur[_px(cam, (1.0 - 0.06, 4.0))] == ROBOT_BODY_RGB).all()


def test_target_has_targets_no_robots(setup):
    scene, cam, r = setup
    tgt = r.target()
    for p, c in zip(scene.target_positions, scene.target_colors, strict=True):
        assert (tgt[_px(cam, p)] == OBJECT_CLASS_RGB[c]).all()
    assert (tgt[_px(cam, (1.0, 4.0 - 0.1))] == scene.floor_gray).all()
    for rgb in ROBOT_ID_RGB:
        assert not (tgt == np.array(rgb, np.uint8)).all(axis=2).any()


def test_target_cached_and_readonly(setup):
    scene, cam, r = setup
    a = r.target()
    scene.object_positions[0] = (2.0, 3.0)
    b = r.target()
    assert a is b and not a.flags.writeable
    with pytest.raises(ValueError):
        a[0, 0, 0] = 1


def test_current_reflects_moved_objects(setup):
    scene, cam, r = setup
    before = r.current(scene)
    old = scene.object_positions[0].copy()
    scene.object_positions[0] = (2.0, 3.0)
    after = r.current(scene)
    assert (after[_px(cam, (2.0, 3.0))] == scene.object_rgb[0]).all()
    assert (after[_px(cam, old)] == scene.floor_gray).all()
    assert not np.array_equal(before, after)
    # The static layer is not modified by drawing.
    assert (r.static_layer()[_px(cam, (2.0, 3.0))] == scene.floor_gray).all()


def test_hidden_mask(setup):
    scene, cam, r = setup
    img = r.current(scene, hidden=np.array([True, False, False]))
    assert (img[_px(cam, scene.object_positions[0])] == scene.floor_gray).all()
    assert (img[_px(cam, scene.object_positions[1])] == scene.object_rgb[1]).all()
    with pytest.raises(ValueError, match="hidden"):
        r.current(scene, hidden=np.array([True]))


@pytest.mark.parametrize("gray", [128, 255])
def test_coverage_centroid_subpixel(gray, scene_with):
    scene = scene_with(gray)
    scene.object_positions[1] = (2.5123, 2.0371)
    cam = Camera.for_arena(5.0, 480)
    img = SceneRenderer(scene, cam).current(scene).astype(float)
    u0, v0 = cam.world_to_pixel(scene.object_positions[1])
    r0, c0 = int(v0), int(u0)
    patch = img[r0 - 10:r0 + 11, c0 - 10:c0 + 11]
    chroma = patch.max(axis=2) - patch.min(axis=2)
    full = np.ptp(scene.object_rgb[1].astype(float))
    w = chroma / full
    ys, xs = np.mgrid[r0 - 10:r0 + 11, c0 - 10:c0 + 11]
    est = np.array([(w * (xs + 0.5)).sum(), (w * (ys + 0.5)).sum()]) / w.sum()
    assert np.hypot(*(est - (u0, v0))) < 0.1
    r_px = scene.robot.object_radius * cam.pixels_per_meter
    assert w.sum() == pytest.approx(np.pi * r_px**2, rel=0.05)


def test_constructor_errors(scene_with):
    scene = scene_with()
    cam = Camera.for_arena(5.0, 100)
    with pytest.raises(ValueError, match="supersample"):
        SceneRenderer(scene, cam, supersample=0)
    with pytest.raises(ValueError, match="camera"):
        SceneRenderer(scene, "cam")  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- noise
def test_noise_zero_knobs_identical(setup):
    scene, cam, r = setup
    img = r.current(scene)
    out = apply_image_noise(img, ImageNoise(), np.random.default_rng(0))
    assert np.array_equal(out, img) and out is not img
    assert np.array_equal(apply_image_noise(img), img)


@pytest.mark.parametrize("knobs", [dict(noise_std=8.0), dict(blur=1.5), dict(lighting=0.4),
                                   dict(noise_std=5.0, blur=1.0, lighting=0.3)])
def test_noise_seeded(setup, knobs):
    scene, cam, r = setup
    img = r.current(scene)
    a = apply_image_noise(img, rng=np.random.default_rng(7), **knobs)
    b = apply_image_noise(img, rng=np.random.default_rng(7), **knobs)
    assert np.array_equal(a, b) and a.dtype == np.uint8 and a.shape == img.shape
    assert not np.array_equal(a, img)
    if "blur" not in knobs:
        c = apply_image_noise(img, rng=np.random.default_rng(8), **knobs)
        assert not np.array_equal(a, c)


def test_noise_statistics(setup):
    scene, cam, r = setup
    img = np.full((200, 200, 3), 128, np.uint8)
    out = apply_image_noise(img, rng=np.random.default_rng(0), noise_std=10.0)
    assert np.std(out.astype(float) - 128) == pytest.approx(10.0, rel=0.05)
    blurred = apply_image_noise(r.current(scene), blur=2.0)
    assert blurred.astype(float).std() < r.current(scene).astype(float).std()


def test_config_like_knobs(setup):
    scene, cam, r = setup

    class Cfg:
        image_noise = 4.0
        blur = 0.0
        lighting = 0.0

    img = r.current(scene)
    a = apply_image_noise(img, Cfg(), np.random.default_rng(3))
    b = apply_image_noise(img, rng=np.random.default_rng(3), noise_std=4.0)
    assert np.array_equal(a, b)


def test_lighting_field_range():
    f = lighting_field((64, 64), 0.4, np.random.default_rng(0))
    assert f.shape == (64, 64) and f.dtype == np.float32
    assert f.min() > 0 and f.max() < 1.45 and np.ptp(f) > 0.05
    assert np.array_equal(lighting_field((8, 8), 0.0, np.random.default_rng(0)), np.ones((8, 8)))


def test_noise_errors(setup):
    scene, cam, r = setup
    img = r.current(scene)
    with pytest.raises(ValueError, match="image"):
        apply_image_noise(img.astype(np.float32))
    with pytest.raises(ValueError, match="image"):
        apply_image_noise(img[:, :, 0])
    with pytest.raises(ValueError, match="rng"):
        apply_image_noise(img, noise_std=3.0)
    with pytest.raises(ValueError, match="lighting"):
        ImageNoise(lighting=2.0)
    with pytest.raises(ValueError, match="noise_std"):
        ImageNoise(noise_std=-1.0)
    with pytest.raises(ValueError, match="field"):
        apply_image_noise(img, field=np.ones((3, 3)))
