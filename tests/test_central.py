"""Centralized Gymnasium view: checkers, action conversion, masks, rewards."""

from __future__ import annotations

import warnings
from contextlib import contextmanager

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

from maner_env import CENTRAL_ENV_ID
from maner_env.central import RearrangeCentralEnv
from maner_env.matching import match_targets

TINY = {"image_size": 96, "n_agents": 2, "n_objects": 3, "n_obstacles": 2, "max_cycles": 8}


def make(**kw) -> RearrangeCentralEnv:
    return RearrangeCentralEnv(**{"patches": 12, "obs_size": 48, **TINY, **kw})


#: Checker warnings known to be harmless here: the pose/pixel Boxes are unbounded by design
#: (odometry drifts without bound; ``robot_uv`` of a robot off the image), and the per-robot
#: ``(M, 3)`` poses / ``(M, 2)`` pixel positions are 2-D on purpose (SB3's MultiInputPolicy
#: flattens them; MANER's extractor reads them per robot).
HARMLESS_WARNINGS = (
    r".*A Box observation space (maximum|minimum) value is -?infinity",
    r"Your observation (poses|robot_uv) has an unconventional shape",
)


@contextmanager
def only_harmless_warnings():
    """Every warning other than :data:`HARMLESS_WARNINGS` raises (so a checker's complaint
    fails the test instead of being silenced)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for pattern in HARMLESS_WARNINGS:
            warnings.filterwarnings("ignore", message=pattern, category=UserWarning)
        yield


def test_gymnasium_check_env(monkeypatch):
    # Made through gymnasium.make (so the env has a spec) with a render mode: the checker then
    # runs its render checks, including re-making the env in every other render mode, instead
    # of warning "Not able to test alternative render modes" (which would raise here).
    calls = []
    real_render = RearrangeCentralEnv.render

    def counting_render(self):
        calls.append(self.render_mode)
        return real_render(self)

    monkeypatch.setattr(RearrangeCentralEnv, "render", counting_render)
    env = gymnasium.make(CENTRAL_ENV_ID, patches=12, obs_size=48, render_mode="rgb_array",
                         **TINY)
    assert env.unwrapped.spec is not None
    with only_harmless_warnings():
        gym_check_env(env.unwrapped, skip_render_check=False)
    assert calls and set(calls) == {"rgb_array"}  # the render check ran
    frame = env.unwrapped.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3


def test_sb3_check_env():
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with only_harmless_warnings():
        sb3_check_env(make(), warn=True)


def test_spaces_and_observation():
    env = make()
    assert env.action_space.nvec.tolist() == [145] * 4
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert obs["current"].shape == (48, 48, 3) and obs["poses"].shape == (2, 3)
    np.testing.assert_allclose(obs["poses"], env.scene.robot_poses, atol=1e-5)
    assert "camera" in info


def test_masks_and_patch_actions_place_an_object():
    env = make(task="random")
    env.reset(seed=1)
    scene = env.scene
    mask = env.action_masks()
    n = env.n_patches + 1
    assert mask.dtype == bool and mask.shape == (2 * 2 * n,)
    pick, place = mask[:n], mask[n:2 * n]
    assert pick[-1] and place[-1]
    obj_patch = env._patch_of(env._object_uv())
    assert set(np.flatnonzero(pick[:-1])) == set(obj_patch.tolist())
    # Places: never where the object disc would overlap a floor object or an obstacle.
    centres = env.env.camera.pixel_to_world(env._patch_uv)
    ro = scene.robot.object_radius
    d = np.linalg.norm(centres[:, None] - scene.object_positions[None], axis=-1).min(axis=1)
    assert not np.any(place[:-1][d < 2 * ro])
    assert np.any(place[:-1])
    cells = np.floor(centres / scene.cell_size).astype(int)
    on_obstacle = scene.occupancy[np.clip(cells[:, 1], 0, scene.occupancy.shape[0] - 1),
                                  np.clip(cells[:, 0], 0, scene.occupancy.shape[1] - 1)]
    assert not np.any(place[:-1][on_obstacle])
    assert np.array_equal(mask[:2 * n], mask[2 * n:])
    # Move object 0 to the free patch nearest to a target of its colour.
    tcol = np.flatnonzero(scene.target_colors == scene.object_colors[0])[0]
    target_uv = env.env.camera.world_to_pixel(scene.target_positions[tcol])
    free = np.flatnonzero(place[:-1])
    best = free[np.argmin(np.linalg.norm(env._patch_uv[free] - target_uv, axis=1))]
    before = match_targets(scene, tolerance=env.config.success_tol).placed
    action = np.array([obj_patch[0], best, env.n_patches, env.n_patches])
    obs, reward, terminated, truncated, info = env.step(action)
    assert isinstance(reward, float)
    assert info["action_status"] == ("placed", "wait")
    np.testing.assert_allclose(env.env.camera.world_to_pixel(scene.object_positions[0]),
                               env._patch_uv[best], atol=1e-6)
    after = match_targets(scene, tolerance=env.config.success_tol).placed
    assert reward < after - before  # distance penalty applies
    assert reward == pytest.approx(after - before - 0.01 * env.env.episode_metrics()
                                   ["distance_m"])


def test_bad_actions_and_arguments_raise():
    env = make()
    env.reset(seed=0)
    for bad in (np.zeros(3, np.int64), np.array([0, 0, 0, 999]), np.array([0.5, 0, 0, 0]),
                np.array([-1, 0, 0, 0])):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)
    assert env.env.episode_metrics()["steps"] == 0
    env.step(np.full(4, env.n_patches))
    assert env.env.episode_metrics()["steps"] == 1
    with pytest.raises(ValueError, match="patches"):
        make(patches=1)
    with pytest.raises(ValueError, match="obs_size"):
        make(obs_size=4)
    with pytest.raises(ValueError, match="n_agents"):
        make(n_agents=0)


def test_truncation_and_episode_info():
    env = make(max_cycles=2)
    env.reset(seed=0)
    wait = np.full(4, env.n_patches)
    _, _, term, trunc, info = env.step(wait)
    assert not term and not trunc and "placed" not in info
    _, _, term, trunc, info = env.step(wait)
    assert trunc and not term and info["steps"] == 2 and "success" in info
