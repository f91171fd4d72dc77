"""Certified scenes (``certified=True``): the witness, its replay, the witness policy, dead ends.

The fast tests use small images and few robots/objects. The >= 200-seed check across 2-5 robots
and 8-24 objects (the issue's acceptance test) is ``test_witness_replays_on_many_seeds``; it
costs minutes on this machine (every certified reset steps the env's physics for every tried
macro-step), so it runs only with ``MANER_LONG_TESTS=1``; ``benchmarks/scenes.py`` runs the same
check and prints its figures.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

import maner_env
from maner_env.certify import Witness, dead_end_objects
from maner_env.config import EnvConfig

SMALL = {"image_size": 64, "n_obstacles": (3, 6)}


def _replay(env, witness: Witness) -> dict:
    info: dict = {}
    k = 0
    while env.agents:
        actions = witness.actions(k, env.possible_agents) if k < len(witness) else {}
        _, _, _, _, infos = env.step(actions)
        info = next(iter(infos.values()))
        k += 1
    return info


def test_certified_defaults_to_false_and_keeps_todays_scenes() -> None:
    assert EnvConfig().certified is False
    a = maner_env.parallel_env(n_agents=2, n_objects=6, **SMALL)
    b = maner_env.parallel_env(n_agents=2, n_objects=6, certified=False, **SMALL)
    for seed in (0, 5):
        a.reset(seed=seed)
        b.reset(seed=seed)
        sa, sb = a.unwrapped.scene, b.unwrapped.scene
        assert sa.witness is None and sb.witness is None
        for name in ("robot_poses", "object_positions", "target_positions", "object_colors"):
            np.testing.assert_array_equal(getattr(sa, name), getattr(sb, name))


@pytest.mark.parametrize(("m", "n", "seeds"), [(2, 8, (0, 1, 2)), (3, 8, (3,)), (4, 8, (4,))])
def test_witness_solves_certified_episode_in_the_env(m: int, n: int, seeds: tuple) -> None:
    env = maner_env.parallel_env(n_agents=m, n_objects=n, certified=True, **SMALL)
    for seed in seeds:
        env.reset(seed=seed)
        scene = env.unwrapped.scene
        witness = scene.witness
        assert isinstance(witness, Witness)
        assert 1 <= len(witness) <= env.unwrapped.config.max_cycles
        assert witness.n_agents == m and witness.image_size == SMALL["image_size"]
        assert witness.scenes_drawn >= 1 and witness.trials >= len(witness)
        assert scene.copy().witness is witness  # privileged copies keep it
        assert dead_end_objects(scene, env.unwrapped.config.success_tol) == []
        info = _replay(env, witness)
        assert info["success"] and info["placed"] == info["n_targets"] == n
        # The replay in the real env is the replay checked at generation.
        assert info["distance_m"] == pytest.approx(witness.distance_m, abs=1e-9)
        assert info["steps"] == len(witness)


def test_certified_reset_is_deterministic() -> None:
    a = maner_env.parallel_env(n_agents=2, n_objects=8, certified=True, **SMALL)
    b = maner_env.parallel_env(n_agents=2, n_objects=8, certified=True, **SMALL)
    a.reset(seed=11)
    b.reset(seed=11)
    wa, wb = a.unwrapped.scene.witness, b.unwrapped.scene.witness
    assert wa.to_dict() == wb.to_dict()
    np.testing.assert_array_equal(a.unwrapped.scene.object_positions,
                                  b.unwrapped.scene.object_positions)


def test_witness_actions_format_and_errors() -> None:
    env = maner_env.parallel_env(n_agents=2, n_objects=8, certified=True, **SMALL)
    env.reset(seed=2)
    w = env.unwrapped.scene.witness
    acts = w.actions(0, env.possible_agents)
    assert set(acts) == set(env.possible_agents)
    moving = {env.possible_agents[mv.robot] for mv in w.steps[0]}
    assert moving and all(acts[a]["mode"] == 1 for a in moving)
    with pytest.raises(ValueError, match="witness step index"):
        w.actions(len(w))
    with pytest.raises(ValueError, match="agents must name"):
        w.actions(0, ["robot_0"])


def test_witness_policy_in_the_harness() -> None:
    from maner_agents.bench.runner import EpisodeTask, run_episode
    from maner_agents.registry import resolve

    spec = resolve("witness")
    cfg = {"n_agents": 2, "n_objects": 8, "certified": True, "image_size": 64,
           "n_obstacles": [3, 6]}
    rec = run_episode(EpisodeTask(spec, cfg, seed=7))
    assert rec["success"] and rec["failure_reason"] is None
    assert rec["distance_m"] >= rec["dt_lower_bound"] > 0
    plain = run_episode(EpisodeTask(spec, {**cfg, "certified": False}, seed=7))
    assert not plain["success"]
    assert "certified=True" in plain["failure_reason"]


def test_dead_end_objects_finds_a_walled_in_object() -> None:
    env = maner_env.parallel_env(n_agents=2, n_objects=17, n_obstacles=0, image_size=64,
                                 task="random")
    env.reset(seed=3)
    scene = env.unwrapped.scene.copy()
    tol = env.unwrapped.config.success_tol
    clear = scene.static_grid().clearance()
    r, c = np.unravel_index(int(np.argmax(clear)), clear.shape)
    centre = np.array([(c + 0.5) * scene.cell_size, (r + 0.5) * scene.cell_size])
    ring = centre + 0.32 * np.stack([np.cos(np.arange(16) * np.pi / 8),
                                     np.sin(np.arange(16) * np.pi / 8)], axis=1)
    pos = scene.object_positions.copy()
    pos[0] = centre
    pos[1:] = ring
    scene.object_positions = pos
    # Keep the robots out of the ring (their footprint test would drop ring objects).
    assert np.min(np.linalg.norm(scene.robot_poses[:, None, :2] - centre, axis=-1)) > 0.8
    far = np.linalg.norm(scene.target_positions - centre, axis=1) > 0.5
    assert far.all()
    assert 0 in dead_end_objects(scene, tol)


@pytest.mark.skipif(os.environ.get("MANER_LONG_TESTS") != "1",
                    reason="minutes of CPU: set MANER_LONG_TESTS=1 (benchmarks/scenes.py "
                           "prints the same check)")
def test_witness_replays_on_many_seeds() -> None:
    done = 0
    for m in (2, 3, 4, 5):
        for n in (8, 12, 16, 24):
            env = maner_env.parallel_env(n_agents=m, n_objects=n, certified=True,
                                         image_size=64)
            for seed in range(13):
                env.reset(seed=seed)
                info = _replay(env, env.unwrapped.scene.witness)
                assert info["success"], (m, n, seed)
                done += 1
    assert done >= 200


def test_failure_cause_of_an_unsolved_certified_episode_is_counted() -> None:
    from maner_agents.bench.runner import EpisodeTask, run_episode
    from maner_agents.bench.summary import summarize
    from maner_agents.registry import resolve

    cfg = {"n_agents": 2, "n_objects": 2, "certified": True, "image_size": 64,
           "n_obstacles": [3, 6], "max_cycles": 3}
    rec = run_episode(EpisodeTask(resolve("wait"), cfg, seed=7))
    assert rec["certified"] and not rec["success"]
    assert rec["repeated_states"] == 2  # three steps, nothing moves
    assert rec["failure_cause"] == "livelock"
    assert rec["witness_dt_m"] > 0 and rec["witness_steps"] >= 1
    group = summarize([rec])["groups"][0]
    assert group["n_certified"] == 1 and group["failure_causes"] == {"livelock": 1}
    plain = run_episode(EpisodeTask(resolve("wait"), {**cfg, "certified": False}, seed=7))
    assert "failure_cause" not in plain and plain["certified"] is False


def test_certification_that_cannot_fit_max_cycles_says_so() -> None:
    env = maner_env.parallel_env(n_agents=2, n_objects=8, certified=True, max_cycles=1,
                                 **SMALL)
    with pytest.raises(RuntimeError, match="max_cycles=1"):
        env.reset(seed=0)


def test_tour_bound_holds_for_solved_episodes_and_exceeds_the_carry_bound() -> None:
    from maner_agents.bench.runner import EpisodeTask, run_episode
    from maner_agents.registry import resolve

    cfg = {"n_agents": 2, "n_objects": 6, "certified": True, "image_size": 64,
           "n_obstacles": [3, 6]}
    solved = 0
    for policy in ("witness", "oracle"):
        for seed in (1, 4):
            rec = run_episode(EpisodeTask(resolve(policy), cfg, seed=seed))
            assert rec["dt_lower_bound_tour"] >= rec["dt_lower_bound"] > 0
            if rec["success"]:
                solved += 1
                assert rec["distance_m"] >= rec["dt_lower_bound_tour"], (policy, seed)
    assert solved >= 2


def test_tour_bound_of_one_robot_one_object_is_the_straight_tour() -> None:
    from maner_agents.bench.lower_bound import OCTILE_FACTOR, dt_lower_bound, dt_tour_bound

    env = maner_env.parallel_env(n_agents=1, n_objects=1, n_obstacles=0, image_size=64,
                                 task="random")
    env.reset(seed=0)
    scene = env.unwrapped.scene.copy()
    scene.robot_poses = np.array([[0.5, 0.5, 0.0]])
    scene.object_positions = np.array([[2.5, 0.5]])
    scene.target_positions = np.array([[2.5, 3.5]])
    spec, tol = scene.robot, 0.1
    bound = dt_tour_bound(scene, tol)
    assert bound.carry == pytest.approx(dt_lower_bound(scene, tol).value)
    assert bound.n_picks == 1
    # Empty leg: start -> within reach of the object; carry: pick region -> place region.
    empty = 2.0 - spec.reach
    carry = 3.0 - 2 * spec.reach - tol
    slack = np.sqrt(2) * scene.cell_size
    assert empty / OCTILE_FACTOR - slack - 1e-9 <= bound.empty <= empty + 1e-9
    assert carry / OCTILE_FACTOR - slack - 1e-9 <= bound.carry <= carry + 1e-9
    assert bound.value == pytest.approx(bound.carry + bound.empty)
