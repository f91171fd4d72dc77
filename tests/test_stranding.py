"""Stranded goals (:mod:`maner_env.stranding`) and the baselines' stranding guard.

The hand-made scene: a wall across a 3 m arena with a 1 m door; two blue targets inside the
door (one placed object leaves a way through, two close it), a red object on the east side
whose target is on the west side, one robot on each side.
"""

from __future__ import annotations

import numpy as np
import pytest

import maner_env
from maner_agents.registry import make
from maner_env.stranding import Stranded, safe_moves, stranded_goals

TOL = 0.1
T_LOW, T_HIGH = (1.5, 1.3), (1.5, 1.7)
ENV_KW = {"image_size": 200, "n_agents": 2, "n_objects": 3, "n_obstacles": 0,
          "arena_size": 3.0, "max_cycles": 8}


@pytest.fixture
def door_scene(make_scene):
    return make_scene(
        3.0, [(0.5, 1.5), (2.5, 1.5)],
        [(0.9, 2.5), (2.1, 2.5), (2.7, 0.3)], colors=[1, 1, 0],
        targets=[T_LOW, T_HIGH, (0.5, 0.5)], target_colors=[1, 1, 0],
        obstacles=[(1.45, 0.0, 1.55, 1.0), (1.45, 2.0, 1.55, 3.0)],
    )


def test_a_door_closed_by_two_placements_strands_the_goals_behind_it(door_scene):
    assert stranded_goals(door_scene, TOL) == Stranded((), ())
    one = stranded_goals(door_scene, TOL, {0: (0, T_LOW)})
    assert one == Stranded((), ())  # one object in the door leaves a way through
    both = stranded_goals(door_scene, TOL, {0: (0, T_LOW), 1: (1, T_HIGH)})
    # The red object (east) can no longer reach its target (west), and vice versa.
    assert both == Stranded((2,), (2,))
    assert both.adds_to(one) and not one.adds_to(both) and len(both) == 2


def test_safe_moves_keeps_the_moves_that_strand_nothing_jointly(door_scene):
    plan = {0: (0, T_LOW), 1: (1, T_HIGH)}
    keep = safe_moves(door_scene, TOL, plan)
    assert list(keep) == [0]
    np.testing.assert_allclose(keep[0][1], T_LOW)
    # Carrying the red object across first is safe together with one blue placement.
    ok = {0: (0, T_LOW), 1: (2, (0.5, 0.5))}
    assert set(safe_moves(door_scene, TOL, ok)) == {0, 1}
    # Misplaced objects never strand: parking both blue objects in the door is safe.
    assert set(safe_moves(door_scene, TOL, {0: (0, (1.5, 1.1)), 1: (1, (1.5, 1.9))})) == {0, 1}
    assert safe_moves(door_scene, TOL, {}) == {}


@pytest.mark.parametrize(("moves", "match"), [
    ([(0, T_LOW)], "mapping"),
    ({5: (0, T_LOW)}, "robot 5 out of range"),
    ({0: (7, T_LOW)}, "object 7 out of range"),
    ({0: (0, (np.nan, 1.0))}, "not finite"),
    ({0: "x"}, r"must be \(object index"),
])
def test_bad_moves_are_refused_with_a_message(door_scene, moves, match):
    with pytest.raises(ValueError, match=match):
        stranded_goals(door_scene, TOL, moves)
    with pytest.raises(ValueError, match="tolerance"):
        stranded_goals(door_scene, -1.0)


def _strands_per_step(scene, policy):
    """Run ``policy`` on ``scene``; stranded goals (true scene) after each step, final info."""
    env = maner_env.parallel_env(**ENV_KW)
    obs, infos = env.reset(seed=0, options={"scene": scene})
    policy.reset(infos, seed=0)
    out, info = [], {}
    while env.agents:
        if policy.requires_privileged_scene:
            policy.set_scene(env.unwrapped.scene.copy())
        obs, _, _, _, info = env.step(policy.act(obs))
        out.append(len(stranded_goals(env.unwrapped.scene, TOL)))
    return out, info["robot_0"]


@pytest.mark.parametrize("name", ["greedy", "maner-oracle"])
def test_the_guard_never_closes_the_door(door_scene, name):
    before, info_old = _strands_per_step(door_scene, make(name, avoid_stranding=False))
    after, info_new = _strands_per_step(door_scene, make(name, avoid_stranding=True))
    # Without the guard both robots fill the door in step 1 (each placement alone is fine)
    # and the policy must clear placed objects again; with it, no step strands a goal.
    assert before[0] > 0
    assert after == [0] * len(after)
    assert info_new["success"] and info_old["success"]
    assert info_new["distance_m"] < info_old["distance_m"]
    assert info_new["steps"] < info_old["steps"]


def test_the_guard_defaults():
    assert make("greedy").config.avoid_stranding is True
    assert make("random").config.avoid_stranding is True
    assert make("maner-oracle").config.avoid_stranding is False  # measured: no gain for MANER
    assert make("maner-oracle", avoid_stranding=True).config.avoid_stranding is True
    with pytest.raises(ValueError, match="avoid_stranding"):
        make("greedy", avoid_stranding=1)
    with pytest.raises(ValueError, match="avoid_stranding"):
        make("maner-oracle", avoid_stranding="yes")


def test_a_step_the_guard_would_stall_is_made_without_it(door_scene):
    from baselines.greedy_classical import GreedyClassical

    class EveryMoveStrands(GreedyClassical):
        """Greedy on a scene where (it is told) every move strands a goal."""

        def safe_tasks(self, state, tasks):
            return tasks if self._guard_off else {}

    env = maner_env.parallel_env(**ENV_KW)
    obs, infos = env.reset(seed=0, options={"scene": door_scene})
    policy = EveryMoveStrands()
    policy.reset(infos, seed=0)
    actions = policy.act(obs)
    assert any(a["mode"] == 1 for a in actions.values())
    assert policy.failure_reason is None and policy._guard_off is False


def test_a_maner_decision_the_guard_would_stall_is_made_without_it(door_scene, monkeypatch):
    import maner_agents.maner.sigma_choice as sigma_choice

    calls = []

    def nothing_is_safe(scene, tolerance, moves, now=None):
        calls.append(len(moves))
        return {}

    monkeypatch.setattr(sigma_choice, "safe_moves", nothing_is_safe)
    env = maner_env.parallel_env(**ENV_KW)
    obs, infos = env.reset(seed=0, options={"scene": door_scene})
    policy = make("maner-oracle", avoid_stranding=True)
    policy.reset(infos, seed=0)
    policy.set_scene(env.unwrapped.scene.copy())
    actions = policy.act(obs)
    assert calls  # the guard was asked, refused every move ...
    assert any(a["mode"] == 1 for a in actions.values())  # ... and the robots act anyway
    assert policy.last_decision.stranding_drops == 0 and policy._guard_off is False
