"""Certified scenes (``certified=True``): the witness, its replay, the witness policy, dead ends.

The fast tests use small images and few robots/objects; ``test_witness_replays_and_respects_
the_bounds_on_a_ci_sample`` certifies 24 small scenes, replays each witness in the env and
checks both DT bounds. The >= 200-seed check across 2-5 robots and 8-24 objects (the issue's
acceptance test) is ``test_witness_replays_on_many_seeds``; it costs minutes of CPU (every
certified reset steps the env's physics for every tried macro-step), so it runs only with
``MANER_LONG_TESTS=1``; ``benchmarks/scenes.py`` runs the same check and prints its figures.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

import maner_env
from maner_agents.oracle import WaitPolicy
from maner_env.certify import Witness, dead_end_objects
from maner_env.config import EnvConfig

SMALL = {"image_size": 64, "n_obstacles": (3, 6)}


@pytest.fixture(autouse=True)
def _fresh_certify_cache(monkeypatch):
    """Every test certifies afresh: no on-disk cache, an empty in-process one."""
    import maner_env.certify as certify

    monkeypatch.delenv(certify.CACHE_ENV, raising=False)
    certify._memory.clear()
    yield
    certify._memory.clear()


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
    import maner_env.certify as certify

    a = maner_env.parallel_env(n_agents=2, n_objects=8, certified=True, **SMALL)
    b = maner_env.parallel_env(n_agents=2, n_objects=8, certified=True, **SMALL)
    a.reset(seed=11)
    certify._memory.clear()  # b searches again (no cache)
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


def _check_witnesses(sizes: list[tuple[int, int, range]], **kw) -> int:
    """Certify, replay the witness in the env and check the DT bounds; returns the count."""
    from maner_agents.bench.lower_bound import dt_tour_bound

    done = 0
    for m, n, seeds in sizes:
        env = maner_env.parallel_env(n_agents=m, n_objects=n, certified=True, image_size=64,
                                     **kw)
        tol = env.unwrapped.config.success_tol
        for seed in seeds:
            env.reset(seed=seed)
            scene = env.unwrapped.scene
            witness = scene.witness
            bound = dt_tour_bound(scene, tol)
            info = _replay(env, witness)
            assert info["success"], (m, n, seed)
            assert info["distance_m"] == witness.distance_m, (m, n, seed)
            # No witness beats either bound (the carry bound is the tour bound's first part).
            assert info["distance_m"] >= bound.value >= bound.carry > 0, (m, n, seed)
            done += 1
    return done


def test_witness_replays_and_respects_the_bounds_on_a_ci_sample() -> None:
    # 24 scenes of small sizes (CI): a search or replay regression fails here.
    sizes = [(2, 8, range(0, 8)), (3, 8, range(8, 14)), (2, 12, range(14, 19)),
             (3, 12, range(19, 24))]
    assert _check_witnesses(sizes, n_obstacles=(3, 6)) == 24


def test_search_trajectory_is_the_replay() -> None:
    """The witness is the committed search trajectory; undone steps restore the env's deep
    copy (random streams included), so a fresh replay reproduces it bit for bit (why the
    extra replay is off by default)."""
    from maner_env.certify import replay_witness, search_witness

    env = maner_env.parallel_env(n_agents=3, n_objects=12, image_size=64)
    restored = 0
    for seed in (2, 3):
        env.reset(seed=seed)
        u = env.unwrapped
        scene = u.scene.copy()
        res = search_witness(u, scene, np.random.default_rng(seed))
        assert res.solved, seed
        restored += res.restored
        w = Witness(tuple(res.steps), 64, 3, res.distance_m,
                    res.completion_time_s)
        metrics = replay_witness(u, scene, w)
        assert metrics["success"]
        assert metrics["distance_m"] == res.distance_m
        assert metrics["completion_time_s"] == res.completion_time_s
    assert restored == 2  # the check covers undone steps


@pytest.mark.skipif(os.environ.get("MANER_LONG_TESTS") != "1",
                    reason="minutes of CPU: set MANER_LONG_TESTS=1 (benchmarks/scenes.py "
                           "prints the same check)")
def test_witness_replays_on_many_seeds() -> None:
    # The acceptance check: >= 200 scenes across 2-5 robots and 8-24 objects.
    sizes = [(m, n, range(13)) for m in (2, 3, 4, 5) for n in (8, 12, 16, 24)]
    assert _check_witnesses(sizes) >= 200


def _certified_env(**kw):
    return maner_env.parallel_env(n_agents=2, n_objects=8, certified=True, **SMALL, **kw)


def test_certified_scenes_are_cached_in_process(monkeypatch) -> None:
    import maner_env.certify as certify

    a, b = _certified_env(), _certified_env()
    obs_a, _ = a.reset(seed=21)
    real = certify.search_witness
    monkeypatch.setattr(certify, "search_witness",
                        lambda *args, **kw: pytest.fail("searched a cached scene again"))
    obs_b, _ = b.reset(seed=21)
    ua, ub = a.unwrapped, b.unwrapped
    assert ua.scene.witness.to_dict() == ub.scene.witness.to_dict()
    np.testing.assert_array_equal(ua.scene.object_positions, ub.scene.object_positions)
    # The env continues exactly as without the cache: same streams, same images.
    for k in ua._rngs:
        assert ua._rngs[k].bit_generator.state == ub._rngs[k].bit_generator.state
    np.testing.assert_array_equal(obs_a["robot_0"]["current"], obs_b["robot_0"]["current"])
    # Another config or seed is another entry.
    monkeypatch.setattr(certify, "search_witness", real)
    c = maner_env.parallel_env(n_agents=2, n_objects=8, certified=True, image_size=64,
                               n_obstacles=(3, 5))
    c.reset(seed=21)
    assert c.unwrapped.scene.witness is not None


def test_certified_scenes_are_cached_on_disk_and_checked(monkeypatch, tmp_path) -> None:
    import json

    import maner_env.certify as certify

    monkeypatch.setenv(certify.CACHE_ENV, str(tmp_path))
    env = _certified_env()
    env.reset(seed=22)
    first = env.unwrapped.scene.witness.to_dict()
    files = list(tmp_path.glob("*.json"))
    assert len(files) == 1 and oct(files[0].stat().st_mode & 0o777) == "0o644"
    certify._memory.clear()
    searched: list[int] = []
    real = certify.search_witness

    def counting(*args, **kw):
        searched.append(1)
        return real(*args, **kw)

    monkeypatch.setattr(certify, "search_witness", counting)
    env.reset(seed=22)  # from disk: the scene is regenerated, the witness read and checked
    assert searched == [] and env.unwrapped.scene.witness.to_dict() == first
    info = _replay(env, env.unwrapped.scene.witness)
    assert info["success"]

    def tamper(edit) -> None:
        doc = json.loads(files[0].read_text())
        edit(doc)
        files[0].write_text(json.dumps(doc))
        certify._memory.clear()
        searched.clear()
        env.reset(seed=22)
        assert searched, "a bad cache file must be ignored (scene certified afresh)"
        assert env.unwrapped.scene.witness.to_dict() == first

    # A changed witness without a matching checksum; a consistent file for another scene;
    # an out-of-range action; garbage.
    tamper(lambda d: d["entry"]["witness"]["steps"][0][0].update(robot=1))

    def other_scene(d) -> None:
        d["entry"]["scene_sha256"] = "0" * 64
        body = json.dumps(d["entry"], sort_keys=True)
        d["sha256"] = __import__("hashlib").sha256(body.encode()).hexdigest()

    tamper(other_scene)

    def bad_action(d) -> None:
        d["entry"]["witness"]["steps"][0][0]["pick_uv"] = [1e6, 0.0]
        body = json.dumps(d["entry"], sort_keys=True)
        d["sha256"] = __import__("hashlib").sha256(body.encode()).hexdigest()

    tamper(bad_action)
    files[0].write_text("not json")
    certify._memory.clear()
    env.reset(seed=22)
    assert env.unwrapped.scene.witness.to_dict() == first


def test_witness_from_dict_round_trip_and_errors() -> None:
    env = _certified_env()
    env.reset(seed=23)
    w = env.unwrapped.scene.witness
    cfg = env.unwrapped.config
    args = (cfg.n_agents, cfg.n_objects, cfg.image_size, cfg.max_cycles)
    assert Witness.from_dict(w.to_dict(), *args) == w
    bad = w.to_dict()
    bad["steps"][0][0]["obj"] = cfg.n_objects
    with pytest.raises(ValueError, match="obj"):
        Witness.from_dict(bad, *args)
    with pytest.raises(ValueError, match="image_size"):
        Witness.from_dict({**w.to_dict(), "image_size": 128}, *args)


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
    assert rec["stranded_objects"] == []  # nothing placed: nothing walled off by placed objects
    assert rec["witness_dt_m"] > 0 and rec["witness_steps"] >= 1
    group = summarize([rec])["groups"][0]
    assert group["n_certified"] == 1 and group["failure_causes"] == {"livelock": 1}
    plain = run_episode(EpisodeTask(resolve("wait"), {**cfg, "certified": False}, seed=7))
    assert "failure_cause" not in plain and plain["certified"] is False


class _StalledWait(WaitPolicy):
    """Waits every step and says so, as the classical baselines do when nothing is plannable."""

    failure_reason = "stalled: every robot waited for the last 3 step(s)"


def test_a_stalled_policy_is_its_own_failure_cause_not_a_livelock() -> None:
    from maner_agents.bench.runner import EpisodeTask, run_episode
    from maner_agents.bench.summary import summarize
    from maner_agents.registry import resolve

    spec = resolve("tests.test_certified:_StalledWait")
    cfg = {"n_agents": 2, "n_objects": 2, "certified": True, "image_size": 64,
           "n_obstacles": [3, 6], "max_cycles": 3}
    rec = run_episode(EpisodeTask(spec, cfg, seed=7))
    assert rec["repeated_states"] == 2 and rec["failure_reason"].startswith("stalled")
    assert rec["failure_cause"] == "stalled"
    assert summarize([rec])["groups"][0]["failure_causes"] == {"stalled": 1}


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
    for policy in ("witness", "oracle", "greedy", "random"):
        for seed in (1, 4):
            rec = run_episode(EpisodeTask(resolve(policy), cfg, seed=seed))
            assert rec["dt_lower_bound_tour"] >= rec["dt_lower_bound"] > 0
            if rec["success"]:
                solved += 1
                assert rec["distance_m"] >= rec["dt_lower_bound_tour"], (policy, seed)
    assert solved >= 6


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
