"""MANER reaches goals at the bare robot radius where σ does (``bare_fallback``).

σ plans a pick-place at the bare robot radius when the planning margin walls a goal off
(:func:`maner_env.rules.pick_place_goals`). The hand-made scene: a target in the pocket between
a triangle and a T (two obstacles of a generated scene, seed 886710755), whose way in a placed
object narrows so that only the bare radius passes; one robot, the object to carry south of it.
"""

from __future__ import annotations

import numpy as np
import pytest

import maner_env
from maner_agents.maner.policy import make_policy
from maner_agents.maner.policy_config import ManerPolicyConfig
from maner_agents.maner.workspace import Workspace
from maner_env.rules import connected, pick_place_goals, scene_planning_grid
from maner_env.scene import Obstacle

TARGET = (2.28, 4.02)
TRIANGLE = Obstacle("triangle", (np.array([[3.134, 3.732], [2.753, 4.188], [2.602, 3.798]]),))
T_SHAPE = Obstacle("T", (
    np.array([[1.31, 3.832], [1.765, 4.39], [1.613, 4.514], [1.158, 3.956]]),
    np.array([[1.945, 3.653], [2.069, 3.805], [1.599, 4.188], [1.475, 4.036]]),
))
ENV_KW = {"image_size": 200, "n_agents": 1, "n_objects": 2, "n_obstacles": 0,
          "arena_size": 4.5, "max_cycles": 4}


@pytest.fixture
def pocket_scene(make_scene):
    # Object 1 (placed, on its own target) narrows the way into the pocket.
    return make_scene(4.5, [(2.3, 2.0)], [(2.0, 1.0), (2.273, 3.335)], colors=[0, 1],
                      targets=[TARGET, (2.273, 3.335)], target_colors=[0, 1],
                      obstacles=[TRIANGLE, T_SHAPE])


def test_sigma_reaches_the_pocket_target_only_at_the_bare_radius(pocket_scene):
    grid, radii = scene_planning_grid(pocket_scene, starts=pocket_scene.robot_poses[:, :2])
    start = pocket_scene.robot_poses[0, :2]
    goals = pick_place_goals(grid, pocket_scene.robot, start, pocket_scene.object_positions[0],
                             np.array(TARGET), float(radii[0]))
    assert radii[0] > pocket_scene.robot.radius  # the margin is asked for ...
    assert goals.radius == pocket_scene.robot.radius  # ... and σ falls back to the bare radius
    assert connected(grid, goals.radius, start, goals.regions)


def test_workspace_follows_sigmas_margin_fallback(pocket_scene):
    target = np.array([TARGET])
    ws = Workspace(pocket_scene, 0.02)
    old = Workspace(pocket_scene, 0.02, bare_fallback=False)
    assert ws.valid_points(target, 0, 0).tolist() == [True]
    assert old.valid_points(target, 0, 0).tolist() == [False]
    cost = ws.place_cost(0, 0, target)[0]
    assert np.isfinite(cost) and cost > np.linalg.norm(np.subtract(TARGET, (2.0, 1.0))) - 0.8
    assert np.isinf(old.place_cost(0, 0, target)[0])
    # Points the planning radius reaches keep their cost and verdict.
    near = np.array([[2.0, 1.6], [2.6, 1.2]])
    np.testing.assert_array_equal(ws.place_cost(0, 0, near), old.place_cost(0, 0, near))
    np.testing.assert_array_equal(ws.valid_points(near, 0, 0), old.valid_points(near, 0, 0))
    np.testing.assert_array_equal(ws.pick_cost, old.pick_cost)
    # Candidate place points: a superset.
    cand, cand_old = ws.candidates(0, 0), old.candidates(0, 0)
    assert len(cand) > len(cand_old)
    assert {tuple(p) for p in cand_old.round(6)} <= {tuple(p) for p in cand.round(6)}


@pytest.mark.parametrize(("bare_fallback", "placed"), [(True, 2), (False, 1)])
def test_maner_oracle_fills_the_pocket_target_with_the_fallback(pocket_scene, bare_fallback,
                                                                placed):
    env = maner_env.parallel_env(**ENV_KW)
    obs, infos = env.reset(seed=0, options={"scene": pocket_scene})
    policy = make_policy(variant="oracle", bare_fallback=bare_fallback)
    policy.reset(infos, seed=0)
    info, steps = {}, 0
    while env.agents:
        policy.set_scene(env.unwrapped.scene.copy())
        obs, _, _, _, info = env.step(policy.act(obs))
        steps += 1
    assert info["robot_0"]["placed"] == placed
    if bare_fallback:  # one pick-place, straight to the target
        assert info["robot_0"]["moves_to_target"] == 1 and steps == 1
    else:  # the target is refused: the object is only ever parked, all 4 steps
        assert info["robot_0"]["moves_to_target"] == 0 and steps == ENV_KW["max_cycles"]


def test_bare_fallback_must_be_a_bool():
    with pytest.raises(ValueError, match="bare_fallback must be a bool"):
        ManerPolicyConfig(bare_fallback="yes")
