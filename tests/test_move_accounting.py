"""The env's move accounting (issue 12 item 1) on hand-built scenes with known answers, and its
path through the benchmark harness (record, summary, tables, plot, old records)."""

from __future__ import annotations

import csv
import io
from typing import Any

import numpy as np
import pytest

import maner_env
from maner_agents.bench.moves import MOVE_FIELDS, move_attempts
from maner_agents.bench.results import ResultsDir
from maner_agents.bench.runner import EpisodeTask, run_episode
from maner_agents.bench.summary import group_stats, summarize
from maner_agents.bench.tables import build_tables
from maner_agents.policy import BasePolicy
from maner_agents.registry import PolicySpec, resolve
from maner_env.actions import (
    FAILED_STATUSES,
    MOVE_KINDS,
    PLACED_STATUSES,
    STATUS_WAIT,
    move_outcome,
    pick_place_action,
    wait_action,
)
from maner_env.matching import match_targets
from maner_env.parallel import ACTION_STATUSES

#: Env keywords of the hand-built scenes (no obstacles; the scene replaces the generated one).
SCENE_ENV: dict[str, Any] = {"image_size": 96, "n_obstacles": 0, "task": "random"}
#: Small generated scenes for the harness (every episode short).
BENCH_ENV: dict[str, Any] = {"task": "mixed", "n_obstacles": [0, 3], "arena_size": 5.5,
                             "image_size": 96}

ROBOT_KEYS = tuple(f"moves_{k}" for k in MOVE_KINDS)


def run_scene(scene, actions_per_step, **config):
    """Reset an env on ``scene`` and play the scripted steps (world coordinates); returns the
    env and the infos of every step. ``actions_per_step``: list of ``{agent: (pick_xy,
    place_xy) or None}``."""
    env = maner_env.parallel_env(n_agents=scene.n_robots, n_objects=scene.n_objects,
                                 arena_size=scene.arena_size, **{**SCENE_ENV, **config})
    env.reset(seed=0, options={"scene": scene})
    cam = env.unwrapped.camera
    steps = []
    for acts in actions_per_step:
        joint = {}
        for agent, act in acts.items():
            if act is None:
                joint[agent] = wait_action()
            else:
                pick, place = (cam.world_to_pixel(np.asarray(p, dtype=float)) for p in act)
                joint[agent] = pick_place_action(pick, place)
        steps.append(env.step(joint)[4])
    return env, steps


def moves(info: dict) -> tuple[int, int, int, int, int]:
    """(to_target, elsewhere, failed, off_target, retarget) of one agent's info."""
    return tuple(int(info[k]) for k in ROBOT_KEYS)


# ============================================================================ the env


def test_status_partition_and_move_outcome() -> None:
    assert set(ACTION_STATUSES) == {STATUS_WAIT, *FAILED_STATUSES, *PLACED_STATUSES}
    assert len(ACTION_STATUSES) == 1 + len(FAILED_STATUSES) + len(PLACED_STATUSES)
    assert move_outcome("wait", True, True) == ()
    for s in FAILED_STATUSES:
        assert move_outcome(s, True, True) == ("failed",)
    for s in PLACED_STATUSES:
        assert move_outcome(s, False, True) == ("to_target",)
        assert move_outcome(s, True, True) == ("to_target", "retarget")
        assert move_outcome(s, False, False) == ("elsewhere",)
        assert move_outcome(s, True, False) == ("elsewhere", "off_target")
    with pytest.raises(ValueError, match="unknown action status"):
        move_outcome("teleported", False, True)


def test_move_to_target_counts_one_to_target(make_scene) -> None:
    scene = make_scene(3.0, [(0.6, 1.5)], [(1.2, 1.5)], targets=[(2.2, 1.5)])
    env, steps = run_scene(scene, [{"robot_0": ((1.2, 1.5), (2.2, 1.5))}])
    info = steps[-1]["robot_0"]
    assert info["action_status"] == "placed" and info["success"]  # terminated: episode end
    assert moves(info) == (1, 0, 0, 0, 0)
    assert info["action_status_counts"] == {**dict.fromkeys(ACTION_STATUSES, 0), "placed": 1}
    assert info["team_moves_to_target"] == 1 and info["team_moves_elsewhere"] == 0
    assert env.unwrapped.move_counts(0)["moves_to_target"] == 1


def test_parking_move_counts_elsewhere(make_scene) -> None:
    scene = make_scene(3.0, [(0.6, 1.5)], [(1.2, 1.5)], targets=[(2.2, 1.5)])
    _, steps = run_scene(scene, [{"robot_0": ((1.2, 1.5), (2.2, 0.8))}], max_cycles=1)
    info = steps[-1]["robot_0"]
    assert info["action_status"] == "placed" and not info["success"]
    assert moves(info) == (0, 1, 0, 0, 0)  # picked and put down, but on no target


@pytest.mark.parametrize("what,status", [("pick on the empty floor", "no_object"),
                                         ("place under the robot", "place_blocked")])
def test_failed_attempt_counts_failed(make_scene, what, status) -> None:
    scene = make_scene(3.0, [(0.6, 1.5)], [(1.2, 1.5)], targets=[(2.2, 1.5)])
    act = ((2.0, 2.4), (2.2, 1.5)) if status == "no_object" else ((1.2, 1.5), (0.6, 1.5))
    env, steps = run_scene(scene, [{"robot_0": act}], max_cycles=1)
    info = steps[-1]["robot_0"]
    assert info["action_status"] == status, what
    assert moves(info) == (0, 0, 1, 0, 0)
    assert info["action_status_counts"][status] == 1
    np.testing.assert_allclose(env.unwrapped.scene.object_positions, [(1.2, 1.5)])


def two_same_coloured(make_scene, **kw):
    """Object A on target T1, object B off; a second target T2 of the same colour."""
    return make_scene(3.0, [(0.6, 0.6)], [(1.2, 1.5), (1.2, 2.3)],
                      targets=[(1.2, 1.5), (2.5, 2.5)], **kw)


def test_moving_a_placed_object_off_its_target_counts_elsewhere_and_off_target(
        make_scene) -> None:
    scene = two_same_coloured(make_scene)
    env, steps = run_scene(scene, [{"robot_0": ((1.2, 1.5), (2.2, 0.8))}], max_cycles=1)
    info = steps[-1]["robot_0"]
    assert info["action_status"] == "placed" and info["placed"] == 0  # it was 1 at reset
    assert moves(info) == (0, 1, 0, 1, 0)


def test_moving_a_placed_object_to_another_target_counts_to_target_and_retarget(
        make_scene) -> None:
    scene = two_same_coloured(make_scene)
    _, steps = run_scene(scene, [{"robot_0": ((1.2, 1.5), (2.5, 2.5))}], max_cycles=1)
    info = steps[-1]["robot_0"]
    assert info["action_status"] == "placed" and info["placed"] == 1
    assert moves(info) == (1, 0, 0, 0, 1)  # on a target, but no progress


def test_to_target_is_the_env_matching_not_mere_proximity(make_scene) -> None:
    # success_tol 0.3: B put 0.25 m from T1 is within tolerance of a target of its colour, but
    # T1 is A's (the one-to-one matching), so B satisfies nothing: a move elsewhere.
    scene = two_same_coloured(make_scene)
    env, steps = run_scene(scene, [{"robot_0": ((1.2, 2.3), (1.45, 1.5))}], max_cycles=1,
                           success_tol=0.3)
    info = steps[-1]["robot_0"]
    s = env.unwrapped.scene
    assert info["action_status"] == "placed"
    assert np.linalg.norm(s.object_positions[1] - s.target_positions[0]) <= 0.3
    assert match_targets(s, tolerance=0.3).object_target[1] == -1
    assert moves(info) == (0, 1, 0, 0, 0)


def test_per_robot_counts_and_team_totals(make_scene) -> None:
    scene = make_scene(3.0, [(0.6, 0.6), (0.6, 2.4)], [(1.2, 0.6), (1.5, 2.0)], colors=[0, 1],
                       targets=[(2.2, 0.6), (2.4, 2.4)])
    _, steps = run_scene(scene, [
        {"robot_0": ((1.2, 0.6), (2.2, 0.6)), "robot_1": ((2.0, 1.5), (2.4, 2.4))},
        {"robot_0": None, "robot_1": None},
    ], max_cycles=2)
    assert "moves_to_target" not in steps[0]["robot_0"]  # only at episode end
    end = steps[-1]
    assert moves(end["robot_0"]) == (1, 0, 0, 0, 0)
    assert moves(end["robot_1"]) == (0, 0, 1, 0, 0)
    zeros = dict.fromkeys(ACTION_STATUSES, 0)
    assert end["robot_0"]["action_status_counts"] == {**zeros, "placed": 1, "wait": 1}
    assert end["robot_1"]["action_status_counts"] == {**zeros, "no_object": 1, "wait": 1}
    for info in end.values():  # the team totals, the same in every agent's info
        assert tuple(info[f"team_{k}"] for k in ROBOT_KEYS) == (1, 0, 1, 0, 0)
        assert info["team_action_status_counts"] == {**zeros, "placed": 1, "no_object": 1,
                                                     "wait": 2}


@pytest.mark.parametrize("seed", [1, 2])
def test_counts_partition_the_attempts_on_random_play(seed) -> None:
    """Random pick-places (privileged test driver), counted independently step by step."""
    env = maner_env.parallel_env(n_agents=2, n_objects=4, image_size=96, max_cycles=6,
                                 n_obstacles=[0, 3], task="random")
    env.reset(seed=seed)
    base = env.unwrapped
    scene, cam, tol = base.scene, base.camera, base.config.success_tol
    rng = np.random.default_rng(seed)
    expect = {a: dict.fromkeys(MOVE_KINDS, 0) for a in env.possible_agents}
    statuses = {a: [] for a in env.possible_agents}
    infos = {}
    while env.agents:
        before = match_targets(scene, tolerance=tol).object_target
        picks, joint = {}, {}
        for a in env.agents:
            if rng.random() < 0.2:
                joint[a] = wait_action()
                continue
            j = int(rng.integers(scene.n_objects))
            same = np.flatnonzero(scene.target_colors == scene.object_colors[j])
            place = (scene.target_positions[rng.choice(same)] if rng.random() < 0.6
                     else rng.uniform(0.3, scene.arena_size - 0.3, 2))
            picks[a] = j
            joint[a] = pick_place_action(cam.world_to_pixel(scene.object_positions[j]),
                                         cam.world_to_pixel(place))
        infos = env.step(joint)[4]
        after = match_targets(scene, tolerance=tol).object_target
        for a, info in infos.items():
            s = info["action_status"]
            statuses[a].append(s)
            if s in FAILED_STATUSES:
                expect[a]["failed"] += 1
            elif s in PLACED_STATUSES:
                j = picks[a]
                if after[j] >= 0:
                    expect[a]["to_target"] += 1
                    expect[a]["retarget"] += int(before[j] >= 0)
                else:
                    expect[a]["elsewhere"] += 1
                    expect[a]["off_target"] += int(before[j] >= 0)
    n_steps = base.episode_metrics()["steps"]
    team = dict.fromkeys(ROBOT_KEYS, 0)
    for a, info in infos.items():
        assert moves(info) == tuple(expect[a][k] for k in MOVE_KINDS), (a, statuses[a])
        attempts = sum(s != STATUS_WAIT for s in statuses[a])
        assert info["moves_to_target"] + info["moves_elsewhere"] + info["moves_failed"] \
            == attempts == n_steps - info["action_status_counts"]["wait"]
        assert info["moves_off_target"] <= info["moves_elsewhere"]
        assert info["moves_retarget"] <= info["moves_to_target"]
        assert sum(info["action_status_counts"].values()) == n_steps
        for k in ROBOT_KEYS:
            team[k] += info[k]
    first = next(iter(infos.values()))
    assert {k: first[f"team_{k}"] for k in ROBOT_KEYS} == team
    assert sum(first["team_action_status_counts"].values()) == n_steps * 2
    assert sum(expect[a]["to_target"] + expect[a]["elsewhere"] for a in expect) > 0


# ============================================================================ the harness


class NoObjectPolicy(BasePolicy):
    """Picks at the arena's corner pixel, where no object lies: every attempt fails."""

    def act(self, observations: dict) -> dict:
        return {a: [0.5, 0.5, 40.0, 40.0] for a in observations}


class WaitThenRaisePolicy(BasePolicy):
    """Waits once, then raises (the episode ends before the env's episode-end infos)."""

    def act(self, observations: dict) -> dict:
        if getattr(self, "_called", False):
            raise RuntimeError("boom")
        self._called = True
        return {a: None for a in observations}


def spec(cls: type) -> PolicySpec:
    return PolicySpec(cls.__name__.lower(), f"{__name__}:{cls.__name__}")


def check_record(r: dict) -> None:
    n = r["steps"] * r["n_agents"]
    statuses = r["action_status_counts"]
    assert set(statuses) == set(ACTION_STATUSES) and sum(statuses.values()) == n
    assert move_attempts(r) == n - statuses["wait"]
    assert r["moves_failed"] == sum(statuses[s] for s in FAILED_STATUSES)
    assert r["moves_to_target"] + r["moves_elsewhere"] == sum(statuses[s]
                                                              for s in PLACED_STATUSES)
    assert len(r["moves_by_robot"]) == r["n_agents"]
    for k in ROBOT_KEYS:
        assert sum(m[k] for m in r["moves_by_robot"]) == r[k]


def test_record_carries_the_counts_of_a_solved_episode() -> None:
    config = {"n_agents": 2, "n_objects": 3, **BENCH_ENV}
    r = run_episode(EpisodeTask(resolve("oracle"), config, 5, 0, lower_bound=False))
    assert r["success"] and set(MOVE_FIELDS) <= set(r)
    check_record(r)
    assert r["moves_to_target"] >= r["placed"] - r["placed_initial"] > 0


def test_record_of_failing_attempts_and_of_an_early_end() -> None:
    config = {"n_agents": 2, "n_objects": 3, **BENCH_ENV, "max_cycles": 2}
    r = run_episode(EpisodeTask(spec(NoObjectPolicy), config, 11, 0, lower_bound=False))
    assert r["failure_reason"] == "max_cycles" and r["steps"] == 2
    check_record(r)
    assert r["action_status_counts"]["no_object"] == 4 and r["moves_failed"] == 4
    assert r["moves_by_robot"] == [{"moves_to_target": 0, "moves_elsewhere": 0,
                                    "moves_failed": 2, "moves_off_target": 0,
                                    "moves_retarget": 0}] * 2
    # A policy error after one step: no episode-end infos, the counts come from the env.
    r = run_episode(EpisodeTask(spec(WaitThenRaisePolicy), config, 11, 0, lower_bound=False))
    assert r["failure_reason"].startswith("policy_error") and r["steps"] == 1
    check_record(r)
    assert r["action_status_counts"]["wait"] == 2 and move_attempts(r) == 0


def moves_rec(policy: str, seed: int, to: int | None, elsewhere: int = 0, failed: int = 0,
              off: int = 0, again: int = 0) -> dict:
    r = {"policy": policy, "n_agents": 2, "n_objects": 4, "task": "mixed", "seed": seed,
         "episode_index": seed, "config_key": "a2o4", "placed": 4, "n_targets": 4,
         "success": True, "distance_m": 10.0, "completion_time_s": 50.0,
         "inference_time_s": 1.0, "inference_wall_s": 1.0, "steps": 5, "failure_reason": None}
    if to is not None:  # None: an old-format record, written before the move accounting
        r.update(moves_to_target=to, moves_elsewhere=elsewhere, moves_failed=failed,
                 moves_off_target=off, moves_retarget=again,
                 action_status_counts={"wait": 1, "placed": to + elsewhere,
                                       "plan_failed": failed})
    return r


def test_summary_tables_and_plot_carry_the_counts(tmp_path) -> None:
    records = [moves_rec("a", 1, 3, 1, 0, again=2), moves_rec("a", 2, 1, 1, 2, off=1),
               moves_rec("a", 3, None), moves_rec("b", 1, 4), moves_rec("b", 2, 4)]
    g = group_stats([r for r in records if r["policy"] == "a"], identity="t")
    assert g["n_episodes"] == 3 and g["n_with_moves"] == 2  # the old record is left out
    assert g["moves_to_target"]["mean"] == pytest.approx(2.0)
    assert g["moves_elsewhere"]["mean"] == pytest.approx(1.0)
    assert g["moves_failed"]["mean"] == pytest.approx(1.0)
    assert g["moves_off_target"]["mean"] == pytest.approx(0.5)
    assert g["move_attempts"]["mean"] == pytest.approx(4.0)
    assert g["share_to_target"]["ratio"] == pytest.approx(50.0)  # 4 of 8 attempts
    assert g["share_failed"]["ratio"] == pytest.approx(25.0)
    assert g["moves_retarget"]["mean"] == pytest.approx(1.0)
    assert g["share_newly_placed"]["ratio"] == pytest.approx(25.0)  # (4 - 2) of 8
    assert g["action_statuses"] == {"wait": 1.0, "placed": 3.0, "plan_failed": 1.0}
    summary = summarize(records, policies=["a", "b"])
    (gb,) = [x for x in summary["groups"] if x["policy"] == "b"]
    assert gb["share_to_target"]["ratio"] == pytest.approx(100.0)
    assert "share_to_target" in summary["definitions"]
    tables = build_tables(records, ["a", "b"], summary, which=("I",), n_boot=200)
    assert [t.key for t in tables][:2] == ["results", "moves"]
    moves_t = tables[1]
    row_a = moves_t.rows[0]
    assert row_a[0] == "a" and row_a[3] == "2"  # episodes with counts
    assert row_a[moves_t.header.index("% to target")].startswith("50.0")
    assert row_a[moves_t.header.index("Failed by status / episode")] == "plan_failed 1.0"
    rows = list(csv.DictReader(io.StringIO(moves_t.csv())))
    share = [r for r in rows if r["policy"] == "b" and r["metric"] == "share_to_target"]
    assert float(share[0]["value"]) == pytest.approx(100.0)
    from maner_agents.bench.plots import write_plots

    names = {p.name for p in write_plots(tmp_path, records, ["a", "b"], n_boot=200)}
    assert "moves.png" in names
    assert (tmp_path / "moves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_old_format_records_still_load_and_report(tmp_path) -> None:
    rd = ResultsDir(tmp_path)
    for s in (1, 2):
        rd.append(moves_rec("old", s, None))
    records = rd.load_records()
    assert all("moves_to_target" not in r for r in records)
    summary = summarize(records)
    (g,) = summary["groups"]
    assert g["n_with_moves"] == 0 and g["moves_to_target"]["mean"] is None
    assert g["share_to_target"]["ratio"] is None and g["action_statuses"] == {}
    tables = build_tables(records, ["old"], summary, which=("I",), n_boot=200)
    assert "moves" not in [t.key for t in tables]  # nothing to show: no table
    from maner_agents.bench.html import render_html
    from maner_agents.bench.plots import write_plots

    names = {p.name for p in write_plots(tmp_path, records, n_boot=200)}
    assert "moves.png" not in names and "sr_vs_objects.png" in names
    page = render_html(tmp_path, records, ["old"], summary, which=("I",), gifs=False,
                       n_boot=200)
    assert "env move accounting" not in page
