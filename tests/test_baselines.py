"""Classical baselines (baselines/): decision machinery and closed-loop behaviour in the env."""

from __future__ import annotations

import dataclasses
import gc
import itertools
import types

import numpy as np
import pytest

import maner_env
from baselines.clearing import find_obstructors, relocation_spots
from baselines.config import BaselineConfig
from baselines.greedy_classical import GreedyClassical
from baselines.history import LayoutHistory
from baselines.random_classical import RandomClassical
from baselines.world import EpisodeContext, WorldState
from maner_agents.perception import perceive
from maner_agents.registry import make
from maner_agents.world import static_occupancy
from maner_env.actions import parse_action
from maner_env.generator import rasterize
from maner_env.palette import OBJECT_CLASS_RGB
from maner_env.planning import GridMap
from maner_env.rules import place_points_ok, scene_planning_grid
from maner_env.scene import Obstacle, Scene

POLICIES = ["random", "greedy"]
CS = 0.05


def _box(x0: float, y0: float, x1: float, y1: float) -> Obstacle:
    return Obstacle("box", (np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float),))


def hand_scene(arena, robots, objects, ocol, targets, tcol, obstacles=()) -> Scene:
    """A hand-made Scene (robots (x, y, theta), objects/targets (x, y), colour classes)."""
    n = int(np.floor(arena / CS + 1e-9))
    ocol = np.asarray(ocol, dtype=np.int64)
    return Scene(
        arena_size=arena, robot_poses=np.asarray(robots, float),
        object_positions=np.asarray(objects, float), object_colors=ocol,
        object_rgb=np.asarray(OBJECT_CLASS_RGB, np.uint8)[ocol],
        target_positions=np.asarray(targets, float), target_colors=np.asarray(tcol, np.int64),
        obstacles=tuple(obstacles), occupancy=rasterize(tuple(obstacles), (n, n), CS),
        cell_size=CS, floor_gray=190, task="random",
    )


class _Forbidden:
    """Stands in for the privileged scene while the policy acts: any access fails the test."""

    def __getattr__(self, name):
        raise AssertionError(f"policy read the privileged scene (attribute {name!r})")


def run_episode(policy_name, env_kw, seed, scene=None, guard=True, **policy_kw):
    """Run one episode; return (final infos of robot_0, list of actions)."""
    env = maner_env.parallel_env(**env_kw)
    options = {"scene": scene} if scene is not None else None
    obs, infos = env.reset(seed=seed, options=options)
    policy = make(policy_name, **policy_kw)
    policy.reset(infos, seed=seed)
    actions_log = []
    info = {}
    while env.agents:
        if guard:
            real, env.unwrapped.scene = env.unwrapped.scene, _Forbidden()
            try:
                actions = policy.act(obs)
            finally:
                env.unwrapped.scene = real
        else:
            actions = policy.act(obs)
        for agent, act in actions.items():
            assert env.action_space(agent).contains(act), (agent, act)
            parse_action(agent, act, env_kw["image_size"])  # the env's own validation
        actions_log.append(actions)
        obs, _, _, _, info = env.step(actions)
    return info["robot_0"], actions_log, policy


# ---------------------------------------------------------------------------- machinery
def _generated(seed=3, image_size=200):
    env = maner_env.parallel_env(image_size=image_size, n_agents=2, n_objects=5, n_obstacles=4)
    obs, infos = env.reset(seed=seed)
    return env, obs, infos


def test_static_occupancy_matches_the_true_grid():
    env, obs, infos = _generated()
    scene = env.unwrapped.scene
    ctx = EpisodeContext.build(infos, obs["robot_0"]["target"])
    assert ctx.static_blocked.shape == scene.occupancy.shape
    disagree = np.mean(ctx.static_blocked != scene.occupancy)
    assert disagree < 0.01  # boundary cells only (a pixel is ~0.5 cell here)
    with pytest.raises(ValueError, match="cell_size"):
        static_occupancy(ctx.targets.obstacle_mask, ctx.camera, 0.0)


def _exact_state(env, obs, infos):
    """A WorldState built from the true scene (perception replaced by the truth)."""
    scene = env.unwrapped.scene
    ctx = EpisodeContext.build(infos, obs["robot_0"]["target"])
    ctx = dataclasses.replace(ctx, static_blocked=scene.occupancy,
                              static_grid=GridMap(scene.occupancy, scene.cell_size))
    truth = types.SimpleNamespace(
        object_positions=scene.object_positions, object_colors=scene.object_colors,
        object_pixels=ctx.camera.world_to_pixel(scene.object_positions),
        robot_positions=scene.robot_poses[:, :2], robot_headings=scene.robot_poses[:, 2])
    return WorldState(ctx, truth)


def test_sigma_checks_plan_on_the_env_grid():
    env, obs, infos = _generated()
    scene = env.unwrapped.scene
    st = _exact_state(env, obs, infos)
    starts = scene.robot_poses[:, :2]
    places = scene.target_positions[:2]
    ref_grid, ref_radii = env.unwrapped._planning_grid(starts.copy(), places)
    grid, radii = scene_planning_grid(st.scene, places, starts=starts)
    np.testing.assert_array_equal(grid.blocked, ref_grid.blocked)
    np.testing.assert_allclose(radii, ref_radii)


def test_world_state_assessment_on_a_shuffle_scene():
    # Two objects on each other's targets (occupied), one placed, one with a free target.
    scene = hand_scene(
        3.0, [[0.5, 0.5, 0.0], [2.5, 0.5, 0.0]],
        [[1.0, 2.0], [2.0, 2.0], [1.5, 1.0], [0.6, 1.5]], [0, 1, 2, 0],
        [[2.0, 2.0], [1.0, 2.0], [1.5, 1.0], [2.5, 2.6]], [0, 1, 2, 0],
    )
    env = maner_env.parallel_env(image_size=200, n_agents=2, n_objects=4, n_obstacles=0,
                                 arena_size=3.0)
    obs, infos = env.reset(seed=0, options={"scene": scene})
    ctx = EpisodeContext.build(infos, obs["robot_0"]["target"])
    cur = perceive(obs["robot_0"]["current"], ctx.camera, n_robots=2, robot=ctx.spec)
    st = WorldState(ctx, cur)
    # Map perceived indices back to the scene's by position.
    def obj_at(p):
        return int(np.argmin(np.linalg.norm(st.objects - p, axis=1)))

    def tgt_at(p):
        return int(np.argmin(np.linalg.norm(st.targets - p, axis=1)))

    assert st.object_target[obj_at([1.5, 1.0])] == tgt_at([1.5, 1.0])
    assert set(st.misplaced.tolist()) == {obj_at([1.0, 2.0]), obj_at([2.0, 2.0]),
                                          obj_at([0.6, 1.5])}
    assert st.occupant[tgt_at([2.0, 2.0])] == obj_at([2.0, 2.0])
    assert st.occupant[tgt_at([1.0, 2.0])] == obj_at([1.0, 2.0])
    assert st.free_targets().tolist() == [tgt_at([2.5, 2.6])]
    assert not st.solved()
    # Place checks: a free target is fine, an occupied one and a robot's spot are not.
    assert st.place_ok(st.targets[tgt_at([2.5, 2.6])], obj_at([0.6, 1.5]), [])
    assert not st.place_ok(st.targets[tgt_at([2.0, 2.0])], obj_at([0.6, 1.5]), [])
    assert not st.place_ok(np.array([0.5, 0.6]), obj_at([0.6, 1.5]), [])
    # Relocation spots: legal, away from targets and off the given route.
    route = np.stack([np.linspace(0.3, 2.7, 50), np.full(50, 0.5)], axis=1)
    j = obj_at([0.6, 1.5])
    spots, costs = relocation_spots(st, st.object_distance_map(j), [route], [], j, 0.3, 200)
    assert len(spots) > 0 and np.all(np.isfinite(costs)) and np.all(costs >= 0)
    assert np.linalg.norm(spots[:, None] - st.targets[None], axis=-1).min() >= 0.3
    assert np.linalg.norm(spots[:, None] - route[None], axis=-1).min() >= ctx.plan_radius + 0.05
    assert all(st.place_ok(p, j, []) for p in spots)


def test_find_obstructors_orders_along_the_route():
    route = np.stack([np.linspace(0.0, 3.0, 61), np.full(61, 1.0)], axis=1)
    objects = np.array([[2.5, 1.1], [0.5, 0.9], [1.5, 2.0], [1.0, 1.0]])
    got = find_obstructors(route, objects, exclude=[3], radius=0.22, object_radius=0.05,
                           cell_size=0.05)
    assert got == [1, 0]  # the far-off object 2 is no obstructor, 3 is excluded
    assert find_obstructors(route, np.zeros((0, 2)), [], 0.22, 0.05, 0.05) == []


def test_config_validation_and_registry_factories():
    with pytest.raises(ValueError, match="plan_budget"):
        BaselineConfig(plan_budget=0)
    with pytest.raises(ValueError, match="satisfied_tol_frac"):
        BaselineConfig(satisfied_tol_frac=1.5)
    with pytest.raises(ValueError, match="max_plan_calls"):
        BaselineConfig(max_plan_calls=0)
    with pytest.raises(ValueError, match="unknown keyword"):
        GreedyClassical(horizon=3)
    r, g = make("random", plan_budget=1000), make("greedy")
    assert isinstance(r, RandomClassical) and r.config.plan_budget == 1000
    assert isinstance(g, GreedyClassical) and not getattr(g, "requires_privileged_scene", False)
    with pytest.raises(RuntimeError, match="reset"):
        make("greedy").act({"robot_0": {}})


# ---------------------------------------------------------------------------- closed loop
SMALL = {"image_size": 200, "n_agents": 2, "n_objects": 4, "n_obstacles": 3, "max_cycles": 16,
         "task": "random"}


@pytest.mark.parametrize("name", POLICIES)
def test_solves_simple_monotone_scenes(name):
    for seed in (0, 1):
        info, _, _ = run_episode(name, SMALL, seed)
        assert info["success"], (name, seed, info)


@pytest.mark.parametrize("name", POLICIES)
def test_solves_a_swap_of_two_objects(name):
    # Red on the green target and green on the red target: a 2-cycle, needs a buffer move.
    scene = hand_scene(3.0, [[0.5, 0.5, 0.0], [2.5, 0.5, 0.0]],
                       [[1.0, 1.8], [2.0, 1.8]], [0, 1], [[2.0, 1.8], [1.0, 1.8]], [0, 1])
    kw = {"image_size": 160, "n_agents": 2, "n_objects": 2, "n_obstacles": 0,
          "arena_size": 3.0, "max_cycles": 8}
    info, actions, _ = run_episode(name, kw, 0, scene=scene)
    assert info["success"], info
    assert info["steps"] >= 2  # the cycle cannot be solved in one macro-step


@pytest.mark.parametrize("name", POLICIES)
def test_solves_a_blocked_goal_and_a_blocked_corridor(name):
    # A wall splits the arena; its only gap holds an object already on its target, and the
    # red target is occupied by a blue object whose own target lies beyond the wall.
    wall = [_box(0.0, 1.45, 1.3, 1.6), _box(1.9, 1.45, 3.0, 1.6)]
    scene = hand_scene(
        3.0, [[0.5, 0.5, 0.0], [2.5, 0.5, 0.0]],
        [[1.6, 1.52], [1.5, 0.6], [2.0, 0.9]], [1, 2, 0],
        [[1.6, 1.52], [1.5, 2.5], [1.5, 0.6]], [1, 2, 0], obstacles=wall,
    )
    kw = {"image_size": 200, "n_agents": 2, "n_objects": 3, "n_obstacles": 0,
          "arena_size": 3.0, "max_cycles": 12}
    info, _, _ = run_episode(name, kw, 0, scene=scene)
    assert info["success"], info


@pytest.mark.parametrize("name", POLICIES)
def test_deterministic_and_holds_no_scene(name):
    kw = dict(SMALL, max_cycles=3)
    _, a1, policy = run_episode(name, kw, 5)
    _, a2, _ = run_episode(name, kw, 5)
    assert len(a1) == len(a2)
    for s1, s2 in zip(a1, a2, strict=True):
        assert s1.keys() == s2.keys()
        for k in s1:
            assert s1[k]["mode"] == s2[k]["mode"]
            np.testing.assert_array_equal(s1[k]["pick"], s2[k]["pick"])
            np.testing.assert_array_equal(s1[k]["place"], s2[k]["place"])
    # No Scene anywhere in the policy's object graph.
    seen, stack = set(), [policy]
    while stack:
        obj = stack.pop()
        if id(obj) in seen or isinstance(obj, (np.ndarray, str, bytes, int, float)):
            continue
        seen.add(id(obj))
        assert not isinstance(obj, Scene), "the policy holds a reference to the scene"
        stack.extend(gc.get_referents(obj))
        if len(seen) > 20000:
            break


# ---------------------------------------------------------------------------- Greedy matching
def _world_state(scene, n_agents, image_size=200):
    env = maner_env.parallel_env(image_size=image_size, n_agents=n_agents,
                                 n_objects=len(scene.object_positions), n_obstacles=0,
                                 arena_size=scene.arena_size)
    obs, infos = env.reset(seed=0, options={"scene": scene})
    ctx = EpisodeContext.build(infos, obs["robot_0"]["target"])
    cur = perceive(obs["robot_0"]["current"], ctx.camera, n_robots=n_agents, robot=ctx.spec)
    return WorldState(ctx, cur)


def _spread_points(rng, n, lo, hi, sep):
    pts = []
    while len(pts) < n:
        p = rng.uniform(lo, hi, size=2)
        if all(np.hypot(*(p - q)) >= sep for q in pts):
            pts.append(p)
    return np.array(pts)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_greedy_match_is_a_minimum_cost_matching_per_colour(seed):
    # Issue 18 item 7: match() against brute force over every one-to-one assignment.
    rng = np.random.default_rng(seed)
    colors = [0, 0, 0, 1, 1]
    pts = _spread_points(rng, 2 * len(colors), 0.5, 3.5, 0.45)
    scene = hand_scene(4.0, [[0.3, 0.3, 0.0], [3.7, 0.3, 0.0]], pts[:5], colors,
                       pts[5:], list(rng.permutation(colors)))
    st = _world_state(scene, 2)
    g = GreedyClassical()
    pairs = g.match(st)
    assert len({o for o, _, _ in pairs}) == len(pairs) == len({t for _, t, _ in pairs})
    total = 0.0
    best_total = 0.0
    for color in (0, 1):
        objs = [int(j) for j in st.misplaced if st.colors[j] == color]
        tgts = [int(t) for t in st.open_targets if st.target_colors[t] == color]
        assert len(objs) == len(tgts) >= 2
        cost = np.stack([g._cost_at(st, j, st.targets[tgts], True) for j in objs])
        assert np.all(cost < 1e6)  # an open scene: every pair is drivable
        got = [(o, t, c) for o, t, c in pairs if st.colors[o] == color]
        assert len(got) == len(objs)
        for o, t, c in got:
            assert st.target_colors[t] == color
            assert c == pytest.approx(cost[objs.index(o), tgts.index(t)])
        total += sum(c for _, _, c in got)
        best_total += min(sum(cost[a, b] for a, b in enumerate(perm))
                          for perm in itertools.permutations(range(len(tgts))))
    assert total == pytest.approx(best_total, abs=1e-9)


# ---------------------------------------------------------------------------- livelock, stalls
def test_layout_history_counts_entries_and_forbids_cycles():
    h = LayoutHistory(0.05)
    a = np.array([[1.0, 1.0], [2.0, 2.0]])
    col = np.array([0, 1])
    b = a.copy()
    b[0] = [1.5, 1.0]  # object 0 moved
    assert h.enter(a, col) == 0 and h.entries(0) == 1
    assert h.enter(a + 0.01, col) == 0 and h.entries(0) == 1  # a stay, within tol
    h.record(0, [(a[0], b[0])])
    assert h.enter(b, col) == 1
    assert h.find(a[::-1], col[::-1]) == 0  # order-free
    assert h.find(a, col[::-1]) == -1  # colours matter
    assert h.predicted(b, col, {0: a[0]}) == 0
    # b -> a would re-enter a (entered once): allowed with a cap of 2, forbidden with 1.
    assert len(h.forbidden_places(1, b, col, 0, max_entries=2)) == 0
    np.testing.assert_allclose(h.forbidden_places(1, b, col, 0, max_entries=1), [a[0]])
    h.record(1, [(b[0], a[0])])
    assert h.enter(a, col) == 0 and h.entries(0) == 2
    # Back at a (revisited): the move made from a before (0 -> b[0]) is forbidden.
    np.testing.assert_allclose(h.forbidden_places(0, a, col, 0, max_entries=3), [b[0]])
    assert len(h.forbidden_places(0, a, col, 1, max_entries=3)) == 0
    with pytest.raises(ValueError, match="tol"):
        LayoutHistory(0.0)
    with pytest.raises(ValueError, match="max_layout_entries"):
        BaselineConfig(max_layout_entries=0)


def test_greedy_escapes_the_clear_and_return_livelock():
    # 3 robots x 8 objects, shuffle, seed 0: the old Greedy cleared an object off its target
    # and put it back, step after step, until max_cycles (2 of 8 placed in 32 steps).
    kw = {"n_agents": 3, "n_objects": 8, "task": "shuffle", "image_size": 480,
          "max_cycles": 8}
    info, _, policy = run_episode("greedy", kw, 0, guard=False)
    h = policy.history
    assert max(h.entries(k) for k in range(len(h))) <= policy.config.max_layout_entries
    assert info["placed"] >= 3, info


def test_greedy_acts_on_the_quick_suite_seed_it_stalled_on():
    # Issue 18 item 1: quick suite, 3 robots x 8 objects, seed 1709752929 (a shuffle scene).
    # Every first task is walled off; the old Greedy sent wait to every robot for 32 steps.
    env = maner_env.parallel_env(n_agents=3, n_objects=8, task="mixed")
    obs, infos = env.reset(seed=1709752929)
    assert env.unwrapped.scene.task == "shuffle"
    policy = make("greedy")
    policy.reset(infos, seed=1709752929)
    placed = 0
    for _ in range(2):
        actions = policy.act(obs)
        obs, _, _, _, info = env.step(actions)
        placed += sum(v["action_status"] == "placed" for v in info.values())
    assert placed >= 1
    assert policy.failure_reason is None


class StalledGreedy(GreedyClassical):
    """Greedy whose every proposal is dropped (what σ's pre-check did on the stalled seed)."""

    def propose(self, state, robots, busy=frozenset(), taken=()):
        return {}


def test_the_stall_escape_finds_a_plannable_move_where_proposal_found_none():
    env = maner_env.parallel_env(n_agents=2, n_objects=3, n_obstacles=0, image_size=128,
                                 max_cycles=6, task="random")
    obs, infos = env.reset(seed=0)
    stuck = StalledGreedy(escape_checks=0)
    stuck.reset(infos, seed=0)
    assert not stuck.act(obs) == {} and stuck.last_tasks == {}  # every robot waits
    policy = StalledGreedy()
    policy.reset(infos, seed=0)
    placed = 0
    for _ in range(6):
        actions = policy.act(obs)
        assert len(policy.last_tasks) == 1  # one σ-checked move per stalled step
        obs, _, _, _, info = env.step(actions)
        statuses = [v["action_status"] for v in info.values()]
        assert "plan_failed" not in statuses, statuses  # σ checked it: the env plans it too
        placed = env.unwrapped.placed
        if placed == 3:
            break
    assert placed == 3  # free same-colour targets come first: the escape solves the scene
    with pytest.raises(ValueError, match="escape_checks"):
        BaselineConfig(escape_checks=-1)


def test_a_stall_is_recorded_as_the_failure_reason():
    from maner_agents.bench.runner import EpisodeTask
    from maner_agents.bench.runner import run_episode as bench_episode
    from maner_agents.registry import PolicySpec

    task = EpisodeTask(PolicySpec("stalled-greedy", f"{__name__}:StalledGreedy",
                                  (("escape_checks", 0),)),
                       {"n_agents": 2, "n_objects": 3, "n_obstacles": 0, "image_size": 128,
                        "max_cycles": 2, "task": "random"}, 0, lower_bound=False)
    rec = bench_episode(task)
    assert not rec["success"] and rec["steps"] == 2
    assert rec["failure_reason"].startswith("stalled"), rec["failure_reason"]
    # A policy that progresses reports nothing of the kind.
    ok = bench_episode(EpisodeTask(PolicySpec("greedy", "baselines.greedy_classical:make_policy"),
                                   {**task.config, "max_cycles": 1}, 0, lower_bound=False))
    assert ok["failure_reason"] in (None, "max_cycles")


# ---------------------------------------------------------------------------- the env's rules
def _candidate_points(scene, rng, k=120):
    """Uniform points plus points around objects, robots and static cells (the boundaries)."""
    side = scene.occupancy.shape[0] * scene.cell_size
    ro = scene.robot.object_radius
    parts = [rng.uniform(0.0, side, (k, 2))]
    for centres, spread in ((scene.object_positions, 3 * ro),
                            (scene.robot_poses[:, :2], scene.robot.radius + 3 * ro)):
        parts.append(centres[rng.integers(len(centres), size=k)]
                     + rng.uniform(-spread, spread, (k, 2)))
    rows, cols = np.nonzero(scene.occupancy)
    if len(rows):
        j = rng.integers(len(rows), size=k)
        parts.append(np.column_stack([cols[j] + 0.5, rows[j] + 0.5]) * scene.cell_size
                     + rng.uniform(-3 * ro, 3 * ro, (k, 2)))
    pts = np.concatenate(parts)
    return pts[np.all((pts > 0) & (pts < side), axis=1)]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_baselines_accept_exactly_the_env_place_points(seed):
    # The baselines' place check is the env's rule: on random scenes (with the truth as the
    # perceived world) it accepts and rejects exactly the points the env's macro-step does.
    from maner_env.actions import MacroAction

    env = maner_env.parallel_env(n_agents=2, n_objects=8, image_size=240)
    obs, infos = env.reset(seed=seed)
    u = env.unwrapped
    scene, cam = u.scene, u.camera
    st = _exact_state(env, obs, infos)
    rng = np.random.default_rng(seed)
    obj = int(rng.integers(scene.n_objects))
    uv = cam.world_to_pixel(_candidate_points(scene, rng))
    pts = cam.pixel_to_world(uv)  # what the env sees after its pixel conversion
    mine = np.array([st.place_ok(p, obj, []) for p in pts])
    assert mine.any() and (~mine).any()
    np.testing.assert_array_equal(mine, place_points_ok(scene, pts, obj))
    # The env's own verdict (its claim step) on a subset: robot 1 carrying obj.
    obj_uv = cam.world_to_pixel(scene.object_positions)
    sub = rng.permutation(len(pts))[:80]
    for i in sub:
        status = ["wait"] * scene.n_robots
        claims = u._claims({1: MacroAction(tuple(obj_uv[obj]), tuple(uv[i]))}, status)
        assert any(c.robot == 1 for c in claims) == mine[i], (i, pts[i])
    # With another place point already taken, the claim distance is the env's too.
    taken = pts[mine][:1]
    near = taken + rng.uniform(-3, 3, (60, 2)) * scene.robot.object_radius
    got = np.array([st.place_ok(p, obj, list(taken)) for p in near])
    np.testing.assert_array_equal(got, place_points_ok(scene, near, obj, claimed=taken))


@pytest.mark.parametrize("max_clears", [0, 3])
def test_clearing_for_a_task_that_stays_unplannable_is_bounded(max_clears):
    """Robot 0's task on object 1 cannot be planned and gets a clearing move each step; after
    ``max_clears`` such clearings the (robot 0, object 1) pair is stuck (0: never)."""
    from types import SimpleNamespace

    from baselines.greedy_classical import GreedyClassical
    from baselines.world import Task

    pol = GreedyClassical(max_clears=max_clears)
    state = SimpleNamespace(obj_uv=np.array([[10.0, 10.0], [50.0, 60.0]]), robots=np.zeros((2, 2)))
    clear = Task(0, 0, np.zeros(2), np.zeros(2), kind="clear")
    for step in range(4):
        pol._clear_for = {0: (0, *pol.blocked_key(state, 1))}
        pol._record_issued(state, {0: clear})
        stuck = pol.pair_stuck(state, 0, 1)
        assert stuck == (max_clears > 0 and step + 1 >= max_clears)
    assert not pol.pair_stuck(state, 1, 1)  # the other robot may still try it
    with pytest.raises(ValueError, match="max_clears"):
        BaselineConfig(max_clears=-1)
    with pytest.raises(ValueError, match="solo_checks"):
        BaselineConfig(solo_checks=1)


def test_a_failing_buffer_pick_is_not_issued_more_than_max_repeats_times():
    """A certified 3 x 16 scene where Greedy's σ check accepted three buffer moves (parking the
    occupants of targets) that the env's σ kept failing: every step re-issued them, 64 steps
    and 192 failed moves, nothing placed. A pick of an object that has not moved is issued at
    most ``max_repeats`` times by the same robot, buffer moves included."""
    import collections

    from baselines.greedy_classical import GreedyClassical

    env = maner_env.parallel_env(n_agents=3, n_objects=16, certified=True, task="mixed")
    obs, infos = env.reset(seed=340812597)
    pol = GreedyClassical()
    pol.reset(infos, seed=340812597)
    from maner_env.actions import MODE_PICK_PLACE

    issued = collections.Counter()
    for _ in range(12):
        actions = pol.act(obs)
        for agent, a in actions.items():  # the same pick pixel = the same object, not moved
            if a["mode"] == MODE_PICK_PLACE:
                issued[(agent, *np.round(a["pick"]).astype(int).tolist())] += 1
        obs, _, _, _, _ = env.step(actions)
        if not env.agents:
            break
    assert max(issued.values()) <= pol.config.max_repeats
    assert env.unwrapped.placed > 0


def test_check_tasks_reports_each_robot_only_its_own_part_of_a_joint_failure(monkeypatch):
    """σ's joint reason names every failed robot; a robot whose goal is walled off must not
    inherit another robot's "budget exhausted" (the policy treats a budget failure as
    undecided and would issue the task: a certified scene's Greedy placed nothing that way)."""
    from types import SimpleNamespace

    import baselines.feasibility as feas
    from baselines.world import Task

    scene = hand_scene(4.0, [[0.5, 0.5, 0.0], [3.5, 0.5, 0.0]], [[1.5, 2.0], [2.5, 2.0]],
                       [0, 1], [[1.5, 3.0], [2.5, 3.0]], [0, 1])
    st = _world_state(scene, 2)
    joint = ("no path for robot 0: goal 0 is unreachable from its start (walled off); "
             "robots [1] stay at their start: expansion budget of 5 exhausted after 1 "
             "ordering(s) (robot 1 unplanned)")
    monkeypatch.setattr(feas, "plan", lambda *a, **k: SimpleNamespace(
        failed_robots=[0, 1], reason=joint, expansions=5))
    tasks = {r: Task(r, r, st.targets[r].copy(), st.target_uv[r].copy(), "target", r)
             for r in (0, 1)}
    check = feas.check_tasks(st, tasks, 5, 0)
    assert check.failed == frozenset({0, 1})
    assert "budget" not in check.reasons[0] and "walled off" in check.reasons[0]
    assert "budget" in check.reasons[1]
