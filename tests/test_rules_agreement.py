"""The env, MANER and the central view's masks accept and reject exactly the same place points.

On generated scenes, candidate points are drawn uniformly, next to the floor objects, next to
the robots and next to static obstacle cells (where the rule's boundaries lie). The env's
verdict is its own macro-step code path (:meth:`RearrangeParallelEnv._claims`, steps 2-3 of
its docstring, without planning); it must equal :func:`maner_env.rules.place_points_ok`, MANER's
:class:`~maner_agents.maner.workspace.Workspace` on the true scene with margin 0 (its rule, its
candidate place points, its per-robot valid points) and the central view's place mask. The
baselines add their side in ``tests/test_baselines.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

import maner_env
from maner_agents.maner.workspace import Workspace
from maner_env.actions import MacroAction
from maner_env.central import RearrangeCentralEnv
from maner_env.rules import PlaceRule, place_points_ok

SEEDS = (0, 1, 2)


def _points(scene, rng: np.random.Generator, k: int = 150) -> np.ndarray:
    """Uniform points plus points scattered around objects, robots and obstacle cells."""
    side = scene.occupancy.shape[0] * scene.cell_size
    ro = scene.robot.object_radius
    parts = [rng.uniform(0.0, side, (k, 2))]
    for centres, spread in ((scene.object_positions, 3 * ro),
                            (scene.robot_poses[:, :2], scene.robot.radius + 3 * ro)):
        pick = centres[rng.integers(len(centres), size=k)]
        parts.append(pick + rng.uniform(-spread, spread, (k, 2)))
    rows, cols = np.nonzero(scene.occupancy)
    if len(rows):
        j = rng.integers(len(rows), size=k)
        cells = np.column_stack([cols[j] + 0.5, rows[j] + 0.5]) * scene.cell_size
        parts.append(cells + rng.uniform(-3 * ro, 3 * ro, (k, 2)))
    pts = np.concatenate(parts)
    return pts[np.all((pts > 0) & (pts < side), axis=1)]


def _env_accepts(env, points_uv: np.ndarray, obj: int, first_uv=None) -> np.ndarray:
    """The env's verdict on place points (pixels) for robot 0 carrying ``obj``; with
    ``first_uv`` robot 1 has already claimed another object placed there."""
    u = env.unwrapped
    obj_uv = u.camera.world_to_pixel(u.scene.object_positions)
    other = (obj + 1) % u.scene.n_objects
    out = np.zeros(len(points_uv), dtype=bool)
    for i, uv in enumerate(points_uv):
        parsed = {1: MacroAction(tuple(obj_uv[obj]), tuple(uv))}
        if first_uv is not None:
            parsed = {0: MacroAction(tuple(obj_uv[other]), tuple(first_uv)), **parsed}
        status = ["wait"] * u.scene.n_robots
        claims = u._claims(parsed, status)
        assert status[1] in ("wait", "place_blocked")  # the pick selected the object
        out[i] = any(c.robot == 1 for c in claims)
    return out


@pytest.mark.parametrize("seed", SEEDS)
def test_env_rules_and_maner_agree_on_place_points(seed, random_scene):
    scene = random_scene(seed, n_agents=2, n_objects=8)
    env = maner_env.parallel_env(n_agents=2, n_objects=8, image_size=240)
    env.reset(seed=seed, options={"scene": scene})
    cam = env.unwrapped.camera
    rng = np.random.default_rng(seed)
    obj = int(rng.integers(scene.n_objects))
    uv = cam.world_to_pixel(_points(scene, rng))
    pts = cam.pixel_to_world(uv)  # the points the env sees after its pixel conversion
    env_ok = _env_accepts(env, uv, obj)
    assert env_ok.any() and (~env_ok).any()  # both verdicts occur: the test can fail
    np.testing.assert_array_equal(place_points_ok(scene, pts, obj), env_ok)

    # MANER on the true scene with no safety margin: the same rule ...
    ws = Workspace(scene, margin=0.0)
    np.testing.assert_array_equal(ws.rule.ok(pts, obj), env_ok)
    # ... and every point it would offer as a place point is one the env accepts.
    for robot in range(scene.n_robots):
        valid = ws.valid_points(pts, robot, obj)
        assert not (valid & ~env_ok).any()
        cand = ws.candidates(robot, obj)
        if len(cand):
            cand_uv = cam.world_to_pixel(cand[rng.permutation(len(cand))[:60]])
            assert _env_accepts(env, cand_uv, obj).all()


@pytest.mark.parametrize("seed", SEEDS[:2])
def test_claims_of_other_robots_agree(seed, random_scene):
    scene = random_scene(seed, n_agents=2, n_objects=8)
    env = maner_env.parallel_env(n_agents=2, n_objects=8, image_size=240)
    env.reset(seed=seed, options={"scene": scene})
    cam = env.unwrapped.camera
    rng = np.random.default_rng(100 + seed)
    obj = 0
    free = cam.pixel_to_world(cam.world_to_pixel(_points(scene, rng)))
    free = free[place_points_ok(scene, free, obj) & place_points_ok(scene, free, 1)]
    first = free[0]
    near = first + rng.uniform(-3, 3, (80, 2)) * scene.robot.object_radius
    uv = cam.world_to_pixel(near)
    pts = cam.pixel_to_world(uv)
    env_ok = _env_accepts(env, uv, obj, first_uv=cam.world_to_pixel(first))
    expect = place_points_ok(scene, pts, obj, claimed=first[None])
    assert (~expect).any()
    np.testing.assert_array_equal(expect, env_ok)


@pytest.mark.parametrize("seed", SEEDS[:2])
def test_central_place_mask_is_the_env_rule(seed, random_scene):
    scene = random_scene(seed, n_agents=2, n_objects=8)
    central = RearrangeCentralEnv(n_agents=2, n_objects=8, image_size=240)
    central.reset(seed=seed, options={"scene": scene})
    mask = central.action_masks().reshape(2, 2, -1)
    place = mask[0, 1, :-1]
    env = central.unwrapped_parallel
    cam = env.camera
    uv = central._patch_uv
    xy = cam.pixel_to_world(uv)
    np.testing.assert_array_equal(place, PlaceRule(env.scene).ok(xy))
    assert place.any() and (~place).any()
    # The env's own verdict for a carried object far from a patch equals the mask there.
    obj = 0
    ro = scene.robot.object_radius
    far = np.linalg.norm(xy - env.scene.object_positions[obj], axis=1) > 4 * ro
    sample = np.flatnonzero(far)[:: max(1, far.sum() // 120)]
    np.testing.assert_array_equal(_env_accepts(env, uv[sample], obj), place[sample])
