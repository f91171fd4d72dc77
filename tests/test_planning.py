"""AA-SIPP(m) planner: validity on random tasks, failures, budgets, goals, determinism."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from maner_env.planning import GridMap, plan, prepare, validate_paths
from maner_env.planning.constraints import make_segment, move_window, stand_window

# ---------------------------------------------------------------------------- helpers


def _random_task(seed: int, n: int, k: int, density: float, radius: float, cs: float):
    """A random map and ``k`` robots with 1-2 goals (points or regions) in one component."""
    rng = np.random.default_rng(seed)
    blocked = rng.random((n, n)) < density
    g = GridMap(blocked, cs)
    comps = g.components(radius)
    if comps.max() == 0:
        return None
    big = np.bincount(comps.ravel())[1:].argmax() + 1
    cells = np.argwhere(comps == big)
    if len(cells) < 4 * k:
        return None
    pick = cells[rng.choice(len(cells), 3 * k, replace=False)]
    pts = g.cell_to_point(pick)
    starts = pts[:k]
    d = np.hypot(*(starts[:, None] - starts[None]).transpose(2, 0, 1)) + np.eye(k) * 1e9
    if d.min() < 2 * radius:
        return None
    ends = pts[2 * k :]
    d = np.hypot(*(ends[:, None] - ends[None]).transpose(2, 0, 1)) + np.eye(k) * 1e9
    if d.min() < 2 * radius + cs:
        return None
    goals = []
    for i in range(k):
        first = tuple(pts[k + i]) if rng.random() < 0.5 else g.reach_region(pts[k + i], 2 * cs,
                                                                            radius)
        goals.append([first, tuple(pts[2 * k + i])] if rng.random() < 0.5 else
                     [tuple(pts[2 * k + i])])
    return g, [tuple(s) for s in starts], goals


def _brute_min_distance(u, vel, tau, seg, d):
    t0, t1 = seg[0], seg[1]
    lo, hi = max(d, t0), min(d + tau, t1)
    if lo > hi:
        return math.inf
    v = np.array([seg[4], seg[5]])
    p = np.array([seg[2], seg[3]])
    w = vel - v
    a = u - d * vel - p + t0 * v
    ww = w @ w
    t = lo if ww == 0 else float(np.clip(-(a @ w) / ww, lo, hi))
    return float(np.linalg.norm(a + t * w))


# ---------------------------------------------------------------------------- contact windows


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_move_window_matches_brute_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    t0 = rng.uniform(0, 3)
    static = rng.random() < 0.2
    t1 = math.inf if static else t0 + rng.uniform(0.01, 3)
    p0 = rng.uniform(0, 2, 2)
    p1 = p0 if (static or rng.random() < 0.2) else rng.uniform(0, 2, 2)
    seg = make_segment(t0, t1, *p0, *p1, 0.3)
    u = rng.uniform(0, 2, 2)
    tau = rng.uniform(0.05, 2)
    vel = (rng.uniform(0, 2, 2) - u) / tau
    big_r = rng.uniform(0.1, 0.6)
    win = move_window(u[0], u[1], vel[0], vel[1], tau, big_r * big_r, seg)
    for d in np.linspace(-1, 7, 161):
        collide = _brute_min_distance(u, vel, tau, seg, d) < big_r - 1e-9
        inside = win is not None and win[0] < d < win[1]
        near_edge = win is not None and min(abs(d - win[0]), abs(d - win[1])) < 1e-6
        assert collide == inside or near_edge, (d, win)


def test_stand_window() -> None:
    seg = make_segment(1.0, 3.0, 0.0, 0.0, 2.0, 0.0, 0.1)  # passes (1, 0) at t=2
    lo, hi = stand_window(1.0, 0.0, 0.25, seg)  # R = 0.5 -> |x - 1| < 0.5 -> t in (1.5, 2.5)
    assert lo == pytest.approx(1.5) and hi == pytest.approx(2.5)
    assert stand_window(1.0, 1.0, 0.25, seg) is None


# ---------------------------------------------------------------------------- validity


def _lanes_task(seed: int, k: int, lane: int, length: int, density: float, radius: float,
                cs: float):
    """``k`` robots, each in its own walled lane (solvable by construction).

    Lanes are ``lane`` cells high and ``length`` long, with random blocks inside, separated by
    one-cell walls, so two robot centres in different lanes are always more than ``2 r + cs``
    apart: the robots never meet, and a complete single-robot search (SIPP on a static map)
    must find every robot's path. Starts and goals (1-2 per robot, points or regions) lie in
    the largest component of their lane. Returns ``None`` for a degenerate draw (a lane whose
    blocks leave too little room), which the tests discard with ``hypothesis.assume``.
    """
    rng = np.random.default_rng(seed)
    h = k * (lane + 1) + 1
    blocked = np.ones((h, length), dtype=bool)
    for i in range(k):
        r0 = 1 + i * (lane + 1)
        blocked[r0:r0 + lane, :] = rng.random((lane, length)) < density
    g = GridMap(blocked, cs)
    comps = g.components(radius)
    starts, goals = [], []
    for i in range(k):
        r0 = 1 + i * (lane + 1)
        lab = comps[r0:r0 + lane]
        if lab.max() == 0:
            return None
        big = np.bincount(lab.ravel())[1:].argmax() + 1
        cells = np.argwhere(comps == big)
        if len(cells) < 3:
            return None
        pick = cells[rng.choice(len(cells), 3, replace=False)]
        pts = g.cell_to_point(pick)
        starts.append(tuple(pts[0]))
        first = tuple(pts[1]) if rng.random() < 0.5 else (g.reach_region(pts[1], 2 * cs, radius)
                                                          & (comps == big))
        goals.append([first, tuple(pts[2])] if rng.random() < 0.5 else [tuple(pts[2])])
    return g, starts, goals


def _check_plan(g, res, radius, speed, starts, goals, dwell) -> None:
    assert validate_paths(g, res.paths, radius, speed, starts, goals, dwell=dwell) == []
    assert len(res.goal_times) == len(starts) and all(
        len(t) == len(gl) for t, gl in zip(res.goal_times, goals, strict=True))
    assert res.cost == pytest.approx(sum(t[-1] for t in res.goal_times))
    assert res.makespan == pytest.approx(max(t[-1] for t in res.goal_times))


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.integers(0, 2**31 - 1),
    st.integers(2, 4),
    st.integers(3, 5),
    st.sampled_from([0.0, 0.1, 0.2]),
    st.booleans(),
    st.sampled_from([1.0, 2.0, 8.0]),
)
def test_solvable_plans_succeed_and_pass_validator(
    seed: int, k: int, lane: int, density: float, any_angle: bool, weight: float
) -> None:
    # Every instance is solvable by construction (separate lanes): success is required, and
    # the plan must pass the independent validator.
    radius, cs = 0.2, 0.25
    task = _lanes_task(seed, k, lane, 14, density, radius, cs)
    assume(task is not None)
    g, starts, goals = task
    speed = [0.5 + 0.25 * i for i in range(k)]
    res = plan(g, starts, goals, radius, speed, time_limit=None, max_expansions=100_000,
               dwell=0.5, any_angle=any_angle, heuristic_weight=weight, seed=seed)
    assert res.success, res.reason
    _check_plan(g, res, radius, speed, starts, goals, 0.5)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.integers(0, 2**31 - 1),
    st.integers(2, 4),
    st.sampled_from([0.0, 0.05, 0.12]),
    st.booleans(),
    st.sampled_from([1.0, 2.0]),
)
def test_random_plans_pass_validator(
    seed: int, k: int, density: float, any_angle: bool, weight: float
) -> None:
    # Robots share one map here (they interact); prioritized planning is incomplete, so a
    # failure is allowed only with a reason, and every success must pass the validator.
    task = _random_task(seed, 16, k, density, radius=0.2, cs=0.25)
    assume(task is not None)
    g, starts, goals = task
    speed = [0.5 + 0.25 * i for i in range(k)]
    res = plan(g, starts, goals, 0.2, speed, time_limit=None, max_expansions=20000,
               dwell=0.5, any_angle=any_angle, heuristic_weight=weight, seed=seed)
    if not res.success:
        assert res.reason and res.paths == []
        return
    _check_plan(g, res, 0.2, speed, starts, goals, 0.5)


def test_random_interacting_tasks_mostly_succeed() -> None:
    # The interacting tasks above are solved nearly always: a planner that fails them (or
    # returns failures with a reason) would pass that test alone, not this one.
    solved = tried = 0
    for seed in range(40):
        task = _random_task(seed, 16, 3, 0.05, radius=0.2, cs=0.25)
        if task is None:
            continue
        g, starts, goals = task
        tried += 1
        res = plan(g, starts, goals, 0.2, 0.5, time_limit=None, max_expansions=20000,
                   dwell=0.5, seed=seed)
        if res.success:
            solved += 1
            _check_plan(g, res, 0.2, 0.5, starts, goals, 0.5)
    assert tried >= 20 and solved >= 0.9 * tried, (solved, tried)


def _same_plan(a, b) -> bool:
    return (a.success == b.success and a.reason == b.reason and a.goal_times == b.goal_times
            and a.cost == b.cost and a.expansions == b.expansions and a.order == b.order
            and len(a.paths) == len(b.paths)
            and all(np.array_equal(p, q) for p, q in zip(a.paths, b.paths, strict=True)))


@pytest.mark.parametrize("budget", [20000, 150])
def test_compiled_and_python_paths_give_the_same_plans(
    monkeypatch: pytest.MonkeyPatch, budget: int
) -> None:
    # The numba kernels (default) and the pure-Python path (MANER_NUMBA=0) must return the
    # same plans bit for bit: paths, goal times, costs, expansions (budget 150: the same
    # exhausted-budget failures), on interacting tasks with off-centre starts.
    compared = 0
    for seed in range(16):
        task = _random_task(seed, 16, 3, 0.08, radius=0.2, cs=0.25)
        if task is None:
            continue
        g, starts, goals = task
        rng = np.random.default_rng(seed)
        starts = [(x + dx, y + dy) if g.segment_clear((x + dx, y + dy), (x + dx, y + dy), 0.2)
                  else (x, y) for (x, y), (dx, dy) in zip(starts, rng.uniform(-0.09, 0.09, (3, 2)),
                                                          strict=True)]
        kw = dict(time_limit=None, max_expansions=budget, dwell=0.5, any_angle=seed % 3 != 0,
                  heuristic_weight=(1.0, 2.0, 8.0)[seed % 3], seed=seed, partial=seed % 2 == 0)
        out = []
        for flag in ("0", "1"):
            monkeypatch.setenv("MANER_NUMBA", flag)
            out.append(plan(GridMap(g.blocked, g.cell_size), starts, goals, 0.2, 0.6, **kw))
        assert _same_plan(out[0], out[1]), (seed, out[0].reason, out[1].reason)
        compared += 1
    assert compared >= 10


def test_numba_switch_and_lazy_import() -> None:
    # MANER_NUMBA=0 / NUMBA_DISABLE_JIT=1 select the Python path; importing the package does
    # not import numba (it is loaded on the first planning call).
    code = ("import sys, os; import maner_env, maner_env.planning as p; "
            "from maner_env.planning._jit import jit_enabled; "
            "assert 'numba' not in sys.modules, 'numba imported eagerly'; "
            "print(jit_enabled()); os.environ['MANER_NUMBA'] = '0'; print(jit_enabled()); "
            "os.environ['MANER_NUMBA'] = '1'; os.environ['NUMBA_DISABLE_JIT'] = '1'; "
            "print(jit_enabled())")
    env = {k: v for k, v in os.environ.items() if k not in ("MANER_NUMBA", "NUMBA_DISABLE_JIT")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         check=True).stdout.split()
    assert out == ["True", "False", "False"]


def test_validator_catches_violations() -> None:
    b = np.zeros((10, 10), dtype=bool)
    b[5, 5] = True
    g = GridMap(b, 1.0)
    good = np.array([[0.0, 1.5, 1.5], [2.0, 3.5, 1.5]])
    assert validate_paths(g, [good], 0.4, 1.0, [(1.5, 1.5)], [[(3.5, 1.5)]]) == []
    too_fast = np.array([[0.0, 1.5, 1.5], [1.0, 3.5, 1.5]])
    assert any("speed" in e for e in validate_paths(g, [too_fast], 0.4, 1.0, [(1.5, 1.5)],
                                                   [[(3.5, 1.5)]]))
    through = np.array([[0.0, 4.5, 5.5], [2.0, 6.5, 5.5]])
    assert any("obstacle" in e for e in validate_paths(g, [through], 0.4, 1.0, [(4.5, 5.5)],
                                                      [[(6.5, 5.5)]]))
    a = np.array([[0.0, 1.5, 8.5], [4.0, 5.5, 8.5]])
    c = np.array([[0.0, 5.5, 8.5], [4.0, 1.5, 8.5]])
    errs = validate_paths(g, [a, c], 0.4, 1.0, [(1.5, 8.5), (5.5, 8.5)],
                          [[(5.5, 8.5)], [(1.5, 8.5)]])
    assert any("robots 0 and 1" in e for e in errs)
    assert any("goal" in e for e in validate_paths(g, [good], 0.4, 1.0, [(1.5, 1.5)],
                                                  [[(7.5, 1.5)]]))
    no_dwell = np.array([[0.0, 1.5, 1.5], [2.0, 3.5, 1.5], [4.0, 5.5, 1.5]])
    assert any("goal 0" in e for e in validate_paths(
        g, [no_dwell], 0.4, 1.0, [(1.5, 1.5)], [[(3.5, 1.5), (5.5, 1.5)]], dwell=1.0))
    backwards = np.array([[0.0, 1.5, 1.5], [0.0, 1.5, 1.5]])
    assert any("increasing" in e for e in validate_paths(g, [backwards], 0.4, 1.0,
                                                        [(1.5, 1.5)], [[(1.5, 1.5)]]))


def test_swap_in_corridor_with_bay() -> None:
    # Two robots swap ends of a corridor; a side bay near one end lets that robot wait (the
    # other must then have priority: re-ordering on failure finds it).
    b = np.ones((3, 9), dtype=bool)
    b[1, :] = False
    b[0, 2] = False
    g = GridMap(b, 1.0)
    starts = [(0.5, 1.5), (8.5, 1.5)]
    goals = [[(8.5, 1.5)], [(0.5, 1.5)]]
    res = plan(g, starts, goals, 0.45, 1.0, time_limit=None, max_expansions=50000)
    assert res.success, res.reason
    assert validate_paths(g, res.paths, 0.45, 1.0, starts, goals) == []
    # robot 0 must have waited in the bay cell (row 0, col 2)
    assert np.any(np.hypot(res.paths[0][:, 1] - 2.5, res.paths[0][:, 2] - 0.5) < 1e-9)


def test_region_goals_and_dwell() -> None:
    g = GridMap(np.zeros((20, 20), dtype=bool), 0.25)
    region = g.reach_region((4.0, 4.0), reach=0.6, radius=0.2)
    pts_region = np.array([[0.6, 4.4], [0.9, 4.4]])
    starts = [(0.5, 0.5), (4.5, 0.5)]
    goals = [[region, (0.625, 0.625)], [pts_region]]
    res = plan(g, starts, goals, 0.2, 1.0, dwell=[[1.5, 0.5], 2.0], time_limit=None)
    assert res.success, res.reason
    assert validate_paths(g, res.paths, 0.2, 1.0, starts, goals, dwell=[[1.5, 0.5], 2.0]) == []
    p0 = res.paths[0]
    t_arrive = res.goal_times[0][0]
    row = int(np.argmin(np.abs(p0[:, 0] - t_arrive)))
    x, y = p0[row, 1:]
    assert region[int(y // 0.25), int(x // 0.25)]
    # still for the whole dwell
    xs = np.interp(np.linspace(t_arrive, t_arrive + 1.5, 20), p0[:, 0], p0[:, 1])
    assert np.ptp(xs) < 1e-9
    assert res.goal_times[0][1] >= t_arrive + 1.5
    assert res.finish_times[0] == pytest.approx(res.goal_times[0][1] + 0.5)
    end = res.paths[1][-1, 1:]
    assert (int(end[1] // 0.25), int(end[0] // 0.25)) in {(17, 2), (17, 3)}


@pytest.mark.parametrize("form", ["list", "tuple", "object-array", "arrays"])
def test_ragged_dwell_robot_without_goals_beside_two_goals(form: str) -> None:
    # Robot 0 has no goals (dwell []), robot 1 has two (dwell [2, 2]): a ragged table that
    # numpy 2 refuses to stack. Every way the env can hand it over must plan the same.
    g = GridMap(np.zeros((10, 10), dtype=bool), 0.5)
    starts = [(0.75, 0.75), (3.75, 3.75)]
    goals = [[], [(4.25, 0.75), (0.75, 4.25)]]
    ragged: object
    if form == "list":
        ragged = [[], [2, 2]]
    elif form == "tuple":
        ragged = ((), (2.0, 2.0))
    elif form == "object-array":
        ragged = np.empty(2, dtype=object)
        ragged[0] = []
        ragged[1] = [2.0, 2.0]
    else:
        ragged = [np.zeros(0), np.array([2.0, 2.0])]
    res = plan(g, starts, goals, 0.2, 1.0, dwell=ragged, time_limit=None, max_expansions=20000)
    assert res.success, res.reason
    assert validate_paths(g, res.paths, 0.2, 1.0, starts, goals, dwell=ragged) == []
    assert res.goal_times[0] == ()
    assert res.goal_times[1][1] >= res.goal_times[1][0] + 2.0
    assert res.finish_times[1] == pytest.approx(res.goal_times[1][1] + 2.0)
    assert len(res.paths[0]) == 1  # the goal-less robot stays at its start


def test_bad_dwell_entries_raise_naming_the_robot() -> None:
    g = GridMap(np.zeros((10, 10), dtype=bool), 0.5)
    starts = [(0.75, 0.75), (3.75, 3.75)]
    goals = [[], [(4.25, 0.75), (0.75, 4.25)]]
    for bad, match in (
        ([[], [2.0]], r"dwell\[1\]"),
        ([[1.0], [2.0, 2.0]], r"dwell\[0\]"),
        ([[], [2.0, [1.0, 2.0]]], r"dwell\[1\]"),
        ([[], ["x", 2.0]], r"dwell\[1\]"),
        ([[]], "dwell"),
    ):
        with pytest.raises(ValueError, match=match):
            plan(g, starts, goals, 0.2, 1.0, dwell=bad, time_limit=None)


def test_robot_without_goals_is_an_obstacle() -> None:
    b = np.ones((3, 9), dtype=bool)
    b[1, :] = False
    b[0, 2] = False
    g = GridMap(b, 1.0)
    starts = [(4.5, 1.5), (0.5, 1.5)]
    res = plan(g, starts, [[], [(8.5, 1.5)]], 0.45, 1.0, time_limit=None)
    assert not res.success  # the parked robot blocks the only corridor
    starts = [(2.5, 0.5), (0.5, 1.5)]
    res = plan(g, starts, [[], [(8.5, 1.5)]], 0.45, 1.0, time_limit=None)
    assert res.success and res.paths[0].shape == (1, 3)
    assert validate_paths(g, res.paths, 0.45, 1.0, starts, [[], [(8.5, 1.5)]]) == []


# ---------------------------------------------------------------------------- failures


def test_walled_off_goal_fails_fast() -> None:
    b = np.zeros((40, 40), dtype=bool)
    b[:, 20] = True
    g = GridMap(b, 0.1)
    t = time.perf_counter()
    res = plan(g, [(0.5, 0.5), (1.0, 3.0)], [[(3.5, 3.5)], [(1.0, 1.0)]], 0.04, 1.0)
    assert time.perf_counter() - t < 0.5
    assert not res.success and res.expansions == 0
    assert res.failed_robots == (0,) and "robot 0" in res.reason and "walled off" in res.reason


def test_overlapping_final_goals_fail_fast() -> None:
    g = GridMap(np.zeros((20, 20), dtype=bool), 0.25)
    res = plan(g, [(0.5, 0.5), (4.5, 4.5)], [[(2.5, 2.5)], [(2.6, 2.5)]], 0.2)
    assert not res.success and res.expansions == 0 and "overlaps" in res.reason
    res = plan(g, [(0.5, 0.5), (2.6, 2.5)], [[(2.5, 2.5)], []], 0.2)
    assert res.failed_robots == (0,) and "robot 1" in res.reason


def test_partial_plans_the_others() -> None:
    b = np.zeros((40, 40), dtype=bool)
    b[:, 20] = True
    g = GridMap(b, 0.1)
    starts = [(0.5, 0.5), (1.0, 3.0), (3.0, 3.0)]
    goals = [[(3.5, 3.5)], [(1.0, 1.0)], [(3.0, 0.5)]]
    res = plan(g, starts, goals, 0.04, 1.0, partial=True, time_limit=None)
    assert not res.success and res.failed_robots == (0,)
    assert res.paths[0].tolist() == [[0.0, 0.5, 0.5]]
    assert len(res.goal_times[1]) == 1 and len(res.goal_times[2]) == 1
    assert validate_paths(g, res.paths, 0.04, 1.0, starts, [[], goals[1], goals[2]]) == []


def test_overlapping_starts_and_bad_input_raise() -> None:
    g = GridMap(np.zeros((10, 10), dtype=bool), 1.0)
    ok_goal = [[(8.5, 8.5)], [(1.5, 8.5)]]
    with pytest.raises(ValueError, match="starts"):
        plan(g, [(1.5, 1.5), (2.0, 1.5)], ok_goal, 0.4)
    cases = [
        (dict(radius=0.0), "radius"),
        (dict(radius=-1.0), "radius"),
        (dict(speed=0.0), "speed"),
        (dict(speed=[1.0, math.nan]), "speed"),
        (dict(starts=[(1.5, 1.5), (math.nan, 5.5)]), "starts"),
        (dict(starts=[(1.5, 1.5), (11.0, 5.5)]), "starts"),
        (dict(goals=[[(8.5, 8.5)], [(20.0, 1.0)]]), r"goals\[1\]\[0\]"),
        (dict(goals=[[np.zeros((10, 10), dtype=bool)], [(1.5, 8.5)]]), r"goals\[0\]\[0\]"),
        (dict(goals=[[(8.5, 8.5)]]), "goals"),
        (dict(dwell=-1.0), "dwell"),
        (dict(heuristic_weight=0.5), "heuristic_weight"),
        (dict(ordering="tallest"), "ordering"),
        (dict(max_expansions=0), "max_expansions"),
        (dict(time_limit=-1.0), "time_limit"),
    ]
    for kw, match in cases:
        args = dict(grid=g, starts=[(1.5, 1.5), (5.5, 5.5)], goals=ok_goal, radius=0.4)
        args.update(kw)
        with pytest.raises(ValueError, match=match):
            plan(**args)
    b = np.zeros((10, 10), dtype=bool)
    b[5, 5] = True
    gb = GridMap(b, 1.0)
    with pytest.raises(ValueError, match=r"starts\[1\]"):
        plan(gb, [(1.5, 1.5), (5.5, 4.7)], ok_goal, 0.4)
    with pytest.raises(ValueError, match=r"goals\[0\]\[0\]"):
        plan(gb, [(1.5, 1.5), (7.5, 7.5)], [[(5.5, 5.5)], [(1.5, 8.5)]], 0.4)
    with pytest.raises(ValueError, match="grid"):
        plan(b, [(1.5, 1.5)], [[(2.5, 2.5)]], 0.4)


# ---------------------------------------------------------------------------- budgets


def _hard_task(k: int = 24, n: int = 48):
    rng = np.random.default_rng(3)
    g = GridMap(rng.random((n, n)) < 0.1, 1.0)
    free = np.argwhere(g.components(0.5) == np.bincount(g.components(0.5).ravel())[1:].argmax()
                       + 1)
    idx = rng.choice(len(free), 2 * k, replace=False)
    pts = g.cell_to_point(free[idx])
    return g, [tuple(p) for p in pts[:k]], [[tuple(p)] for p in pts[k:]]


def test_time_limit_is_honoured() -> None:
    # Big enough that even an idle fast core cannot solve it within the limits below (the
    # compiled search solves 48 agents on 64 x 64 in about 0.15-0.35 s; this one takes ~1-3 s).
    g, starts, goals = _hard_task(128, 96)
    prepare(g, 0.5)
    for limit in (0.2, 0.4):
        t = time.perf_counter()
        res = plan(g, starts, goals, 0.5, 1.0, time_limit=limit, heuristic_weight=1.0)
        took = time.perf_counter() - t
        assert not res.success and "time limit" in res.reason
        # 10 % plus 20 ms of scheduling slack (the test machine may be shared)
        assert took <= 1.1 * limit + 0.02, took


def test_expansion_budget_is_honoured_and_deterministic() -> None:
    g, starts, goals = _hard_task()
    a = plan(g, starts, goals, 0.5, 1.0, time_limit=None, max_expansions=300,
             heuristic_weight=1.0)
    assert not a.success and a.expansions == 300 and "expansion budget" in a.reason
    small = [starts[:6], goals[:6]]
    r1 = plan(g, *small, 0.5, 1.0, time_limit=None, max_expansions=100000, ordering="random",
              seed=5)
    r2 = plan(g, *small, 0.5, 1.0, time_limit=None, max_expansions=100000, ordering="random",
              seed=5)
    assert r1.success and r1.expansions == r2.expansions and r1.order == r2.order
    for p, q in zip(r1.paths, r2.paths, strict=True):
        np.testing.assert_array_equal(p, q)


# ---------------------------------------------------------------------------- MAPF grids


def _mapf(g: GridMap, k: int, seed: int):
    rng = np.random.default_rng(seed)
    comps = g.components(0.5)
    free = np.argwhere(comps == np.bincount(comps.ravel())[1:].argmax() + 1)
    idx = rng.choice(len(free), 2 * k, replace=False)
    pts = g.cell_to_point(free[idx])
    return [tuple(p) for p in pts[:k]], [[tuple(p)] for p in pts[k:]]


def _maze(n: int = 32) -> np.ndarray:
    b = np.zeros((n, n), dtype=bool)
    for k in range(4, n, 6):
        b[k, :] = True
        b[:, k] = True
    for k in range(4, n, 6):
        for j in range(1, n, 6):
            b[k, j : j + 2] = False  # doors in horizontal walls
            b[j : j + 2, k] = False  # doors in vertical walls
    return b


@pytest.mark.parametrize("kind", ["empty", "maze"])
def test_mapf_grids_16_robots(kind: str) -> None:
    blocked = np.zeros((32, 32), dtype=bool) if kind == "empty" else _maze()
    g = GridMap(blocked, 1.0)
    starts, goals = _mapf(g, 16, seed=1)
    res = plan(g, starts, goals, 0.5, 1.0, time_limit=None, max_expansions=400000)
    assert res.success, res.reason
    assert validate_paths(g, res.paths, 0.5, 1.0, starts, goals) == []


def test_partial_with_exhausted_budget_is_still_valid() -> None:
    g, starts, goals = _hard_task(k=8, n=24)
    res = plan(g, starts, goals, 0.5, 1.0, time_limit=None, max_expansions=150, partial=True)
    assert len(res.paths) == 8 and res.failed_robots
    assert "expansion budget" in res.reason
    kept = [[] if i in res.failed_robots else goals[i] for i in range(8)]
    assert validate_paths(g, res.paths, 0.5, 1.0, starts, kept) == []
    for i in res.failed_robots:
        assert res.paths[i].shape == (1, 3) and res.goal_times[i] == ()


def test_goal_map_lru_matches_dijkstra_and_is_bounded(monkeypatch: pytest.MonkeyPatch) -> None:
    from maner_env.planning import prioritized

    b = np.zeros((12, 12), dtype=bool)
    b[3:9, 6] = True
    g = GridMap(b, 0.5)
    region = g.reach_region((4.5, 4.5), reach=0.8, radius=0.2)
    cells = np.flatnonzero(region)
    m1 = prioritized.goal_distance_map(g, cells, 0.2)
    np.testing.assert_array_equal(m1, g.distance_map(region, 0.2).ravel())
    assert not m1.flags.writeable
    # same goal (any order, repeats) -> the stored map, no new Dijkstra
    assert prioritized.goal_distance_map(g, np.concatenate([cells[::-1], cells[:3]]), 0.2) is m1
    # a re-plan of the same task reuses the maps and gives the same plan
    starts = [(0.75, 0.75), (5.25, 0.75)]
    goals = [[region, (0.75, 5.25)], [(5.25, 5.25)]]
    r1 = plan(g, starts, goals, 0.2, 1.0, dwell=[[1.0, 1.0], 0.5], time_limit=None)
    calls = []
    orig = GridMap.distance_map
    monkeypatch.setattr(GridMap, "distance_map", lambda self, *a, **k: calls.append(a) or orig(
        self, *a, **k))
    r2 = plan(g, starts, goals, 0.2, 1.0, dwell=[[1.0, 1.0], 0.5], time_limit=None)
    assert r1.success and calls == []
    for p, q in zip(r1.paths, r2.paths, strict=True):
        np.testing.assert_array_equal(p, q)
    # bounded: the oldest maps are evicted
    monkeypatch.setattr(prioritized, "GOAL_MAP_CACHE_BYTES", 4 * 8 * 144)
    g2 = GridMap(b, 0.5)
    free = np.flatnonzero(g2.free_mask(0.2))
    first = prioritized.goal_distance_map(g2, free[:1], 0.2)
    for c in free[1:8]:
        prioritized.goal_distance_map(g2, [c], 0.2)
    again = prioritized.goal_distance_map(g2, free[:1], 0.2)
    assert again is not first
    np.testing.assert_array_equal(again, first)
    assert len(g2.cached("maner_env.planning.goal_map_lru", 0.2, lambda _r: None).maps) == 4
