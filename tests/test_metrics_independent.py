"""The metrics checked against independent computations (issue 18 items 3 and 4, "also missing").

* the DT lower bound (:mod:`maner_agents.bench.lower_bound`) on hand-computed scenes, against
  the DT of episodes of every policy, and its errors counted in the summary and the tables;
* CT as the sum of the steps' ``step_duration_s`` (and DT as the sum of ``step_distance_m``),
  and on a hand-made scene whose duration follows from ``RobotSpec``;
* the env's own macro-step plans re-checked with :func:`maner_env.planning.validate_paths`.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import maner_env
from maner_agents.bench.lower_bound import OCTILE_FACTOR, dt_lower_bound
from maner_agents.bench.runner import EpisodeTask, run_episode
from maner_agents.bench.summary import group_stats, summarize
from maner_agents.bench.tables import results_table, table_ii
from maner_agents.registry import resolve
from maner_env.actions import pick_place_action
from maner_env.robot import DEFAULT_ROBOT
from maner_env.scene import Obstacle, Scene

TOL = 0.1  # EnvConfig.success_tol default
REACH = DEFAULT_ROBOT.reach
CELL = 0.05


def open_scene(robots, objects, colors, targets, target_colors, walls=(), size=5.0) -> Scene:
    """A ``size`` m arena with optional axis-aligned wall rectangles ``(x0, y0, x1, y1)``."""
    n = int(round(size / CELL))
    c = (np.arange(n) + 0.5) * CELL
    occ = np.zeros((n, n), dtype=bool)
    parts = []
    for x0, y0, x1, y1 in walls:
        occ[np.ix_((c > y0) & (c < y1), (c > x0) & (c < x1))] = True
        parts.append(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64))
    colors = np.asarray(colors, dtype=np.int64)
    rgb = np.array([[210, 40, 40], [40, 170, 60], [40, 70, 210]], dtype=np.uint8)[colors]
    return Scene(
        arena_size=size, robot_poses=np.asarray(robots, dtype=np.float64).reshape(-1, 3),
        object_positions=np.asarray(objects, dtype=np.float64).reshape(-1, 2),
        object_colors=colors, object_rgb=rgb,
        target_positions=np.asarray(targets, dtype=np.float64).reshape(-1, 2),
        target_colors=np.asarray(target_colors, dtype=np.int64),
        obstacles=(Obstacle("wall", tuple(parts)),) if parts else (), occupancy=occ,
        cell_size=CELL, floor_gray=180, task="random",
    )


# ============================================================================ DT lower bound
def test_bound_of_one_straight_carry_is_the_distance_less_both_reaches():
    # Free space: the robot picks from within reach of the object and puts it down from within
    # reach + tolerance of the target, so the shortest carry is 3 - 0.4 - 0.5 = 2.1 m.
    sc = open_scene([[0.5, 0.5, 0.0]], [[1.0, 2.5]], [0], [[4.0, 2.5]], [0])
    lb = dt_lower_bound(sc, TOL)
    assert lb.value == pytest.approx(3.0 - 2 * REACH - TOL, abs=1e-9)
    assert (lb.n_misplaced, lb.n_unreachable) == (1, 0)


def test_bound_takes_the_cheapest_same_colour_assignment_and_skips_placed_objects():
    # Two red objects at x = 1 and two red targets at x = 4: the crossing-free assignment costs
    # 2 x (3 - 0.9); the swapped one 2 x (4.24 - 0.9). The blue object already sits on its target.
    sc = open_scene([[0.5, 2.5, 0.0]], [[1.0, 1.0], [1.0, 4.0], [2.5, 2.5]], [0, 0, 2],
                    [[4.0, 4.0], [4.0, 1.0], [2.5, 2.5 + 0.05]], [0, 0, 2])
    lb = dt_lower_bound(sc, TOL)
    assert lb.value == pytest.approx(2 * (3.0 - 2 * REACH - TOL), abs=1e-9)
    assert (lb.n_misplaced, lb.n_unreachable) == (2, 0)
    # Colours are respected: making the targets blue/red swaps which object must go where.
    sc2 = open_scene([[0.5, 2.5, 0.0]], [[1.0, 1.0], [1.0, 4.0]], [0, 2],
                     [[4.0, 4.0], [4.0, 1.0]], [0, 2])
    assert dt_lower_bound(sc2, TOL).value == pytest.approx(
        2 * (math.hypot(3.0, 3.0) - 2 * REACH - TOL), abs=1e-9)


def _over_corner(p, c, r: float) -> float:
    """Length from ``p`` (below the circle) along a tangent to the circle (centre ``c``,
    radius ``r``) and round it to its top point ``c + (0, r)``."""
    dx, dy = abs(c[0] - p[0]), c[1] - p[1]
    d = math.hypot(dx, dy)
    return math.sqrt(d * d - r * r) + r * (math.atan2(dy, dx) + math.asin(r / d))


def test_bound_follows_the_detour_around_a_wall():
    # A wall x in [2.4, 2.6], y in [0, 4] separates object o = (1.5, 1) from target t = (3.5, 1).
    # A robot centre (radius 0.2) must go over the wall's end: the shortest carry runs from the
    # pick disc (reach) along a tangent to the rounded corner (centre (2.4, 4), radius 0.2),
    # over the top (0.2 m), round the other corner and down to the place disc (reach + tol).
    # The bound divides the grid distance by the octile factor and subtracts a cell diagonal,
    # so it lies in [shortest / OCTILE - 2 cell diagonals, shortest].
    sc = open_scene([[0.5, 0.5, 0.0]], [[1.5, 1.0]], [0], [[3.5, 1.0]], [0],
                    walls=[(2.4, 0.0, 2.6, 4.0)])
    r = DEFAULT_ROBOT.radius
    shortest = (_over_corner((1.5, 1.0), (2.4, 4.0), r) - REACH + 0.2
                + _over_corner((3.5, 1.0), (2.6, 4.0), r) - REACH - TOL)
    assert shortest == pytest.approx(6.089, abs=1e-3)
    lb = dt_lower_bound(sc, TOL)
    straight = 2.0 - 2 * REACH - TOL
    assert lb.value > 4 * straight  # the wall counts
    assert shortest / OCTILE_FACTOR - 2 * math.sqrt(2) * CELL <= lb.value <= shortest
    assert (lb.n_misplaced, lb.n_unreachable) == (1, 0)


def test_bound_rejects_bad_tolerance():
    sc = open_scene([[0.5, 0.5, 0.0]], [[1.0, 2.5]], [0], [[4.0, 2.5]], [0])
    for bad in (-0.1, float("nan"), "0.1"):
        with pytest.raises(ValueError, match="tolerance"):
            dt_lower_bound(sc, bad)


#: Small scenes every policy solves within max_cycles (checked below: the test needs them).
BOUND_ENV = {"task": "mixed", "n_obstacles": 2, "arena_size": 4.5, "image_size": 240,
             "max_cycles": 20}


@pytest.fixture(scope="module")
def episodes_of_every_policy():
    out = {}
    for name in ("random", "greedy", "maner", "oracle"):
        for seed in (1, 2):
            cfg = {"n_agents": 2, "n_objects": 3 + seed % 2, **BOUND_ENV}
            out[(name, seed)] = run_episode(EpisodeTask(resolve(name), cfg, seed, seed))
    return out


def test_no_policy_beats_the_lower_bound(episodes_of_every_policy):
    solved: dict[str, int] = {}
    for (name, _seed), r in episodes_of_every_policy.items():
        assert r.get("dt_lower_bound_error") is None, r.get("dt_lower_bound_error")
        assert r["dt_lower_bound"] is not None and r["dt_lower_bound"] > 0
        if r["success"]:
            solved[name] = solved.get(name, 0) + 1
            assert r["distance_m"] >= r["dt_lower_bound"], (name, r["seed"], r["distance_m"],
                                                            r["dt_lower_bound"])
    # every policy contributes solved episodes, so the check is not vacuous for any of them
    assert set(solved) == {"random", "greedy", "maner", "oracle"}, {
        k: (r["success"], r["failure_reason"]) for k, r in episodes_of_every_policy.items()}


def test_bound_errors_are_counted_in_the_summary_and_tables(monkeypatch):
    import maner_agents.bench.lower_bound as lbmod

    def broken(scene, tolerance, grid=None):
        raise RuntimeError("bound exploded")

    cfg = {"n_agents": 2, "n_objects": 3, **BOUND_ENV}
    good = run_episode(EpisodeTask(resolve("oracle"), cfg, 1, 0))
    monkeypatch.setattr(lbmod, "dt_lower_bound", broken)
    bad = run_episode(EpisodeTask(resolve("oracle"), cfg, 2, 1))
    assert good["success"] and bad["success"]  # the bound never fails the episode
    assert bad["dt_lower_bound"] is None and "bound exploded" in bad["dt_lower_bound_error"]
    assert good.get("dt_lower_bound_error") is None

    g = group_stats([good, bad], identity=("t",), n_boot=20)
    assert g["bound_errors"] == 1
    assert g["optimality_gap"]["n"] == 1 and g["dt_lower_bound"]["n"] == 1
    (group,) = summarize([good, bad], n_boot=20)["groups"]
    assert group["bound_errors"] == 1
    assert group_stats([good], n_boot=20)["bound_errors"] == 0
    for table in (results_table([good, bad], ["oracle"], None, n_boot=20),
                  table_ii([good, bad], ["oracle"], n_boot=20)):
        assert any("1 LB err" in cell for row in table.rows for cell in row), table.rows


# ============================================================================ CT and DT
def _run_with_infos(policy_name: str, env, seed: int):
    policy = resolve(policy_name).make()
    obs, infos = env.reset(seed=seed)
    policy.reset(infos, seed=seed)
    steps = []
    while env.agents:
        if getattr(policy, "requires_privileged_scene", False):
            policy.set_scene(env.unwrapped.scene.copy())
        obs, _r, _te, _tr, infos = env.step(policy.act(obs))
        steps.append(infos)
    return steps


@pytest.mark.parametrize("policy_name,seed", [("greedy", 4), ("random", 7)])
def test_ct_and_dt_are_the_sums_of_the_steps(policy_name, seed):
    env = maner_env.parallel_env(n_agents=2, n_objects=4, **{**BOUND_ENV, "max_cycles": 6})
    steps = _run_with_infos(policy_name, env, seed)
    final = steps[-1]["robot_0"]
    durations = [next(iter(s.values()))["step_duration_s"] for s in steps]
    for s, d in zip(steps, durations, strict=True):  # one duration per step, shared by robots
        assert all(i["step_duration_s"] == d for i in s.values())
    assert sum(durations) > 0
    assert final["completion_time_s"] == pytest.approx(sum(durations), rel=1e-12)
    dist = sum(i["step_distance_m"] for s in steps for i in s.values())
    assert final["distance_m"] == pytest.approx(dist, rel=1e-12)
    assert final["steps"] == len(steps)


def test_ct_of_one_robot_carrying_one_object_along_a_line():
    # Robot at x = 2.5 drives left to the object's reach (1.0 - 0.4 = 0.6 m), picks (2 s), drives
    # right to within reach of the place point (4.0 - 1.5 - 2 * 0.4 = 1.7 m), places (2 s).
    spec = DEFAULT_ROBOT
    sc = open_scene([[2.5, 2.5, 0.0]], [[1.5, 2.5]], [0], [[4.0, 2.5]], [0])
    env = maner_env.parallel_env(n_agents=1, n_objects=1, n_obstacles=0, arena_size=5.0,
                                 image_size=240)
    _, infos = env.reset(seed=0, options={"scene": sc})
    cam = env.unwrapped.camera
    act = pick_place_action(cam.world_to_pixel(np.array([1.5, 2.5])),
                            cam.world_to_pixel(np.array([4.0, 2.5])))
    _, _, term, _, infos = env.step({"robot_0": act})
    info = infos["robot_0"]
    assert info["action_status"] == "placed" and term["robot_0"]
    drive = (1.0 - spec.reach) + (2.5 - 2 * spec.reach)
    ideal = drive / spec.max_speed + spec.pick_duration + spec.place_duration
    # Goal regions are grid cells within reach, so each leg may end up to a cell short of the
    # ideal stand point (a little longer path); nothing can make it shorter.
    assert ideal - 1e-6 <= info["completion_time_s"] <= ideal + 2 * CELL / spec.max_speed
    assert info["completion_time_s"] == info["step_duration_s"]
    assert drive - 0.02 <= info["distance_m"] <= drive + 2 * CELL + 0.02


# ============================================================================ σ in the env
@pytest.mark.parametrize("n_agents,n_objects,seed", [(2, 6, 0), (3, 8, 1), (4, 10, 2)])
def test_env_macro_step_plans_pass_validate_paths(monkeypatch, n_agents, n_objects, seed):
    import maner_env.planning as planning
    from maner_env.planning import validate_paths

    real_plan = planning.plan
    calls = []

    def recording_plan(grid, starts, goals, radius, speed, *args, **kwargs):
        result = real_plan(grid, starts, goals, radius, speed, *args, **kwargs)
        calls.append((grid, np.array(starts), [list(g) for g in goals], list(radius), speed,
                      kwargs.get("dwell"), result))
        return result

    monkeypatch.setattr(planning, "plan", recording_plan)
    env = maner_env.parallel_env(n_agents=n_agents, n_objects=n_objects, task="random",
                                 image_size=240, max_cycles=4)
    _run_with_infos("oracle", env, seed)
    assert calls, "the env never called σ"
    checked = 0
    for grid, starts, goals, radius, speed, dwell, result in calls:
        failed = set(int(r) for r in (result.failed_robots or ()))
        # Failed robots stay at their start: check them as goal-less (still collision-checked).
        goals = [[] if i in failed else g for i, g in enumerate(goals)]
        dwell = [[] if i in failed else list(dwell[i]) for i in range(len(goals))]
        errors = validate_paths(grid, result.paths, radius, speed, starts, goals, dwell=dwell)
        assert errors == [], errors[:5]
        checked += sum(1 for i, g in enumerate(goals) if g)
    assert checked >= n_agents  # plans with goals were really validated
