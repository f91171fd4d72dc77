"""maner_agents.world: the one perceived world model (rasterisation rule, Scene-like estimate)."""

from __future__ import annotations

import numpy as np
import pytest

import maner_env
from maner_agents.perception import perceive, perceive_target
from maner_agents.world import perceived_scene, static_occupancy
from maner_env.camera import Camera
from maner_env.robot import DEFAULT_ROBOT


def test_a_cell_is_blocked_iff_the_mask_covers_its_centre():
    cam = Camera.for_arena(4.0, 400)  # 100 px per metre: a 0.05 m cell is 5 x 5 px
    mask = np.zeros((400, 400), dtype=bool)
    mask[100:200, 50:60] = True  # x in [0.50, 0.60), y in [1.00, 2.00)
    occ = static_occupancy(mask, cam, 0.05)
    assert occ.shape == (80, 80)
    rows, cols = np.nonzero(occ)
    # Cell centres x = (c + .5) * 0.05 inside [0.5, 0.6): c = 10, 11; y: r = 20..39.
    assert set(cols.tolist()) == {10, 11} and set(rows.tolist()) == set(range(20, 40))
    assert not static_occupancy(np.zeros((400, 400)), cam, 0.05).any()


def test_cells_outside_the_image_are_blocked():
    cam = Camera(400, 100.0, (-20.0, 0.0), 0.0)  # the image starts 0.2 m right of the origin
    occ = static_occupancy(np.zeros((400, 400), dtype=bool), cam, 0.05)
    assert occ[:, :4].all()  # centres x < 0.2 m lie left of the image
    assert not occ[:, 5:].any()


@pytest.mark.parametrize(("args", "match"), [
    ((np.zeros((4, 4)), 0.0), "cell_size"),
    ((np.zeros(16), 0.05), "obstacle_mask"),
    ((np.zeros((4, 4)), "x"), "cell_size"),
])
def test_bad_inputs_raise(args, match):
    with pytest.raises(ValueError, match=match):
        static_occupancy(args[0], Camera.for_arena(4.0, 400), args[1])


def test_perceived_scene_of_a_clean_image_is_close_to_the_truth():
    env = maner_env.parallel_env(n_agents=3, n_objects=8, image_size=480)
    obs, infos = env.reset(seed=3)
    truth = env.unwrapped.scene
    cam, spec = infos["robot_0"]["camera"], infos["robot_0"]["robot"]
    est = perceive(obs["robot_0"]["current"], cam, n_robots=3, robot=spec)
    tgt = perceive_target(obs["robot_0"]["target"], cam, robot=spec)
    scene = perceived_scene(est, tgt, cam, spec, truth.cell_size)
    assert scene.occupancy.shape == truth.occupancy.shape
    assert np.mean(scene.occupancy != truth.occupancy) < 0.01
    d = np.linalg.norm(scene.object_positions[:, None] - truth.object_positions[None], axis=-1)
    assert d.min(axis=1).max() < 0.02
    assert scene.n_robots == 3 and len(scene.target_positions) == truth.n_objects
    # The static map comes from Z_T by default; a ready grid replaces it, checked for shape.
    ready = np.zeros_like(truth.occupancy)
    given = perceived_scene(est, tgt, cam, spec, truth.cell_size, occupancy=ready)
    assert not given.occupancy.any()
    with pytest.raises(ValueError, match="occupancy"):
        perceived_scene(est, tgt, cam, spec, truth.cell_size, occupancy=np.zeros((3, 3)))
    # Without a target estimate: no targets, static map from the current image.
    alone = perceived_scene(est, None, cam, DEFAULT_ROBOT, truth.cell_size,
                            robot_positions=np.full((3, 2), np.nan))
    assert alone.target_positions.shape == (0, 2) and np.isnan(alone.robot_poses[:, :2]).all()


def test_perceived_occupancy_is_not_biased_towards_blocked(monkeypatch):
    """The calibrated threshold: on generated scenes the perceived static grid has about as
    many wrongly blocked cells as wrongly free ones (at 1/2 it had over five times as many
    wrongly blocked: gaps the env drives through looked closed), and fewer errors in all."""
    import maner_agents.world as world

    wrong = {0.5: [0, 0], world.OCCUPANCY_THRESHOLD: [0, 0]}
    for seed in range(3):
        env = maner_env.parallel_env(n_agents=2, n_objects=6, image_size=240)
        obs, _ = env.reset(seed=seed)
        cam, truth = env.unwrapped.camera, env.unwrapped.scene.occupancy
        mask = perceive_target(np.asarray(obs[env.agents[0]]["target"]), cam).obstacle_mask
        for threshold, counts in wrong.items():
            monkeypatch.setattr(world, "OCCUPANCY_THRESHOLD", threshold)
            occ = static_occupancy(mask, cam, env.unwrapped.scene.cell_size)
            assert occ.shape == truth.shape
            counts[0] += int((occ & ~truth).sum())
            counts[1] += int((~occ & truth).sum())
    blocked, free = wrong[max(wrong)]
    assert blocked <= 1.5 * free and free <= 1.5 * blocked
    assert wrong[0.5][0] > 3 * wrong[0.5][1]  # the bias the threshold removes
    assert blocked + free < sum(wrong[0.5])
