"""Behaviour of the rearrangement env: semantics, metrics, determinism, errors."""

from __future__ import annotations

import pickle
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import maner_env
from maner_env.actions import pick_place_action, wait_action
from maner_env.matching import match_targets
from maner_env.physics import DEFAULT_PHYSICS

SMALL = {"image_size": 128, "n_agents": 2, "n_objects": 4, "n_obstacles": 3, "max_cycles": 30}


def uv(env, xy):
    return env.unwrapped.camera.world_to_pixel(np.asarray(xy, dtype=float))


def free_target(scene, j, used):
    """A target of object j's colour with no floor object on it, not in ``used``."""
    ro = scene.robot.object_radius
    for t in np.flatnonzero(scene.target_colors == scene.object_colors[j]):
        if t in used:
            continue
        d = np.linalg.norm(scene.object_positions - scene.target_positions[t], axis=1)
        if np.all(np.delete(d, j) >= 2 * ro + 1e-6):
            return int(t)
    return None


def oracle(env):
    """Privileged oracle: each robot moves a distinct unmatched object onto a free target."""
    scene = env.unwrapped.scene
    match = match_targets(scene, tolerance=env.unwrapped.config.success_tol)
    used_obj: set[int] = set()
    used_tgt: set[int] = {int(t) for t in np.flatnonzero(match.target_object >= 0)}
    actions = {}
    for i, agent in enumerate(env.agents):
        pos = scene.robot_poses[i, :2]
        order = np.argsort(np.linalg.norm(scene.object_positions - pos, axis=1))
        actions[agent] = wait_action()
        for j in order:
            if match.object_target[j] >= 0 or j in used_obj:
                continue
            t = free_target(scene, int(j), used_tgt)
            if t is None:
                continue
            used_obj.add(int(j))
            used_tgt.add(t)
            actions[agent] = pick_place_action(uv(env, scene.object_positions[j]),
                                               uv(env, scene.target_positions[t]))
            break
    return actions


def test_scripted_pick_place_moves_known_object_and_counts_it():
    env = maner_env.parallel_env(**{**SMALL, "task": "random"})
    env.reset(seed=3)
    scene = env.unwrapped.scene
    before = match_targets(scene, tolerance=env.config.success_tol).placed
    j = 0
    t = free_target(scene, j, set())
    assert t is not None
    action = pick_place_action(uv(env, scene.object_positions[j]),
                               uv(env, scene.target_positions[t]))
    obs, rewards, terms, truncs, infos = env.step({"robot_0": action})
    assert infos["robot_0"]["action_status"] == "placed"
    assert infos["robot_1"]["action_status"] == "wait"
    np.testing.assert_allclose(scene.object_positions[j], scene.target_positions[t], atol=1e-6)
    assert env.unwrapped.placed == before + 1
    d0 = infos["robot_0"]["step_distance_m"]
    assert d0 > 0 and infos["robot_1"]["step_distance_m"] == 0.0
    assert rewards["robot_0"] == pytest.approx(1.0 - 0.01 * d0)
    assert rewards["robot_1"] == pytest.approx(1.0)
    assert all(isinstance(r, float) for r in rewards.values())
    assert infos["robot_0"]["step_duration_s"] >= 2 * scene.robot.pick_duration


def test_distance_equals_integrated_robot_positions():
    env = maner_env.parallel_env(**SMALL)
    env.reset(seed=5)
    base = env.unwrapped
    frames: list[np.ndarray] = []
    base.frame_interval = DEFAULT_PHYSICS.dt  # a frame at every physics step
    base.frame_callback = lambda frame, t: frames.append(base.scene.robot_poses[:, :2].copy())
    total = 0.0
    for _ in range(3):
        frames.clear()
        start = base.scene.robot_poses[:, :2].copy()
        _, _, _, _, infos = env.step(oracle(env))
        traj = np.concatenate([start[None], np.stack(frames)]) if frames else start[None]
        independent = np.linalg.norm(np.diff(traj, axis=0), axis=-1).sum(axis=0)
        for i, a in enumerate(env.possible_agents):
            assert infos[a]["step_distance_m"] == pytest.approx(independent[i], abs=1e-9)
        total += independent.sum()
        if not env.agents:
            break
    assert total > 0.5
    assert base.episode_metrics()["distance_m"] == pytest.approx(total, abs=1e-9)


def run_oracle_episode(env, seed, steps=20):
    obs, infos = env.reset(seed=seed)
    trace = [(obs, infos)]
    for _ in range(steps):
        if not env.agents:
            break
        trace.append(env.step(oracle(env)))
    return trace


def assert_same(a, b):
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            assert_same(a[k], b[k])
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            assert_same(x, y)
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b)
    else:
        assert a == b


def test_episode_terminates_with_metrics_and_success():
    env = maner_env.parallel_env(**{**SMALL, "task": "random"})
    trace = run_oracle_episode(env, seed=11, steps=30)
    _, rewards, terms, truncs, infos = trace[-1]
    assert env.agents == []
    assert all(terms.values()) and not any(truncs.values())
    info = infos["robot_0"]
    for key in ("placed", "n_targets", "success", "distance_m", "completion_time_s",
                "collisions", "plan_failures", "steps"):
        assert key in info
    assert info["success"] and info["placed"] == info["n_targets"] == 4
    assert info["steps"] == len(trace) - 1
    assert info["completion_time_s"] > 0 and info["distance_m"] > 0
    # Metrics appear only at the episode end.
    assert all("placed" not in step[4]["robot_0"] for step in trace[1:-1])
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def test_truncation_at_max_cycles():
    env = maner_env.parallel_env(**{**SMALL, "max_cycles": 3})
    env.reset(seed=0)
    for k in range(3):
        _, _, terms, truncs, infos = env.step({})
        assert all(v == (k == 2) for v in truncs.values())
        assert not any(terms.values())
    assert infos["robot_0"]["steps"] == 3 and infos["robot_0"]["completion_time_s"] == 0.0
    assert env.agents == []


def test_multistep_determinism_same_process_and_pickle():
    cfg = {**SMALL, "image_noise": 4.0, "odometry_drift": 0.02, "execution_noise": 0.01,
           "camera_error": 0.01, "lighting": 0.2, "blur": 0.5}
    a = run_oracle_episode(maner_env.parallel_env(**cfg), seed=7)
    b = run_oracle_episode(maner_env.parallel_env(**cfg), seed=7)
    assert len(a) > 3
    assert_same(a, b)
    # Pickle round-trip mid-episode, then continue: same as uninterrupted.
    env = maner_env.parallel_env(**cfg)
    env.reset(seed=7)
    env.step(oracle(env))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(3):
        if not env.agents:
            break
        acts = oracle(env)
        assert_same(env.step(acts), clone.step(acts))
    # A different seed gives a different episode.
    c = run_oracle_episode(maner_env.parallel_env(**cfg), seed=8, steps=1)
    assert not np.array_equal(a[0][0]["robot_0"]["current"], c[0][0]["robot_0"]["current"])


FRESH = textwrap.dedent(
    """
    import hashlib, pickle, sys
    import numpy as np
    sys.path.insert(0, {tests!r})
    import maner_env
    from test_env_behaviour import SMALL, run_oracle_episode
    trace = run_oracle_episode(maner_env.parallel_env(**SMALL, execution_noise=0.01), seed=7)
    h = hashlib.sha256()
    for step in trace[1:]:
        obs, rewards, terms, truncs, infos = step
        for a in sorted(obs):
            h.update(obs[a]["current"].tobytes()); h.update(obs[a]["pose"].tobytes())
        h.update(repr(sorted(rewards.items())).encode()); h.update(repr(infos).encode())
    print(h.hexdigest())
    """
)


def test_determinism_across_fresh_processes():
    import pathlib

    tests = str(pathlib.Path(__file__).parent)
    code = FRESH.format(tests=tests)
    root = str(pathlib.Path(__file__).parent.parent)
    outs = [
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                       cwd=root, env={"PYTHONHASHSEED": str(k), "PATH": "/usr/bin:/bin",
                                      "PYTHONPATH": root}).stdout.strip()
        for k in (1, 2)
    ]
    assert len(outs[0]) == 64 and outs[0] == outs[1]


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"n_agents": 0}, "n_agents"), ({"n_agents": 2.5}, "n_agents"),
        ({"n_objects": 100}, "n_objects"), ({"n_obstacles": (5, 2)}, "n_obstacles"),
        ({"arena_size": -1.0}, "arena_size"), ({"task": "juggle"}, "task"),
        ({"image_size": 10}, "image_size"), ({"max_cycles": 0}, "max_cycles"),
        ({"render_mode": "ansi"}, "render_mode"), ({"image_noise": -1.0}, "image_noise"),
        ({"lighting": 2.0}, "lighting"), ({"planner_budget": 0}, "planner_budget"),
        ({"bogus": 1}, "bogus"),
    ],
)
def test_bad_config_keywords_raise(kwargs, name):
    with pytest.raises(ValueError, match=name):
        maner_env.parallel_env(**kwargs)
    with pytest.raises(ValueError, match=name):
        maner_env.env(**kwargs)


BAD_ACTIONS = [
    ({"robot_0": np.zeros(3)}, "shape"),
    ({"robot_0": np.array([1.0, np.nan, 2.0, 2.0])}, "finite"),
    ({"robot_0": np.array([1.0, 1.0, 2.0, np.inf])}, "finite"),
    ({"robot_0": np.array([1.0, 1.0, 2.0, 1000.0])}, r"\[0, 128\]"),
    ({"robot_0": np.array([-1.0, 1.0, 2.0, 2.0])}, r"\[0, 128\]"),
    ({"robot_0": {"mode": 2, "pick": np.zeros(2), "place": np.zeros(2)}}, "mode"),
    ({"robot_0": {"mode": 1, "pick": np.zeros(2)}}, "keys"),
    ({"robot_0": {"mode": 1, "pick": np.zeros(3), "place": np.zeros(2)}}, "pick"),
    ({"robot_0": "pick"}, "expected"),
    ({"robot_9": None}, "unknown agent"),
]


@pytest.mark.parametrize(("actions", "match"), BAD_ACTIONS)
def test_bad_actions_raise_and_leave_env_unchanged(actions, match):
    env = maner_env.parallel_env(**SMALL)
    env.reset(seed=2)
    scene = env.unwrapped.scene
    snapshot = (scene.robot_poses.copy(), scene.object_positions.copy())
    # A valid action for robot_1 alongside must not be executed either.
    good = oracle(env)
    with pytest.raises(ValueError, match=match):
        env.step({**good, **actions})
    np.testing.assert_array_equal(scene.robot_poses, snapshot[0])
    np.testing.assert_array_equal(scene.object_positions, snapshot[1])
    assert env.unwrapped.episode_metrics()["steps"] == 0
    # Still usable, and the step behaves exactly as in an env that never saw the bad action.
    ref = maner_env.parallel_env(**SMALL)
    ref.reset(seed=2)
    assert_same(env.step(good), ref.step(oracle(ref)))


def test_bad_actions_raise_in_aec_form():
    env = maner_env.env(**SMALL)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 1.0, 1.0, 1.0]))
    assert env.agent_selection == "robot_0"
    env.step(None)
    env.step(wait_action())
    assert env.unwrapped.episode_metrics()["steps"] == 1


def test_pick_resolution_statuses():
    env = maner_env.parallel_env(**{**SMALL, "task": "random"})
    env.reset(seed=4)
    scene = env.unwrapped.scene
    j = 1
    t = free_target(scene, j, set())
    obj_uv = uv(env, scene.object_positions[j])
    tgt_uv = uv(env, scene.target_positions[t])
    # Both robots ask for the same object: the lower index wins.
    _, _, _, _, infos = env.step({"robot_0": pick_place_action(obj_uv + 1.0, tgt_uv),
                                  "robot_1": pick_place_action(obj_uv, tgt_uv)})
    assert infos["robot_0"]["action_status"] == "placed"
    assert infos["robot_1"]["action_status"] == "object_taken"
    # Empty floor -> no_object; a place point on an obstacle or on another object -> blocked.
    rng = np.random.default_rng(0)
    free = None
    for _ in range(1000):
        p = rng.uniform(0.2, scene.arena_size - 0.2, 2)
        if np.min(np.linalg.norm(scene.object_positions - p, axis=1)) > 0.3:
            free = p
            break
    assert free is not None
    occ_r, occ_c = np.nonzero(scene.occupancy)
    on_obstacle = (np.array([occ_c[0], occ_r[0]]) + 0.5) * scene.cell_size
    k = 2
    _, _, _, _, infos = env.step({
        "robot_0": pick_place_action(uv(env, free), uv(env, free)),
        "robot_1": pick_place_action(uv(env, scene.object_positions[k]), uv(env, on_obstacle)),
    })
    assert infos["robot_0"]["action_status"] == "no_object"
    assert infos["robot_1"]["action_status"] == "place_blocked"
    _, _, _, _, infos = env.step({
        "robot_1": pick_place_action(uv(env, scene.object_positions[k]),
                                     uv(env, scene.object_positions[0])),
    })
    assert infos["robot_1"]["action_status"] == "place_blocked"
    assert infos["robot_0"]["action_status"] == "wait"


def test_reset_infos_and_options_scene():
    env = maner_env.parallel_env(**SMALL)
    obs, infos = env.reset(seed=1)
    info = infos["robot_1"]
    assert info["agent_index"] == 1
    assert info["camera"] == env.unwrapped.camera
    assert info["robot"] == env.unwrapped.scene.robot
    assert info["config"]["n_objects"] == 4
    pose = obs["robot_1"]["pose"]
    np.testing.assert_allclose(pose, env.unwrapped.scene.robot_poses[1], atol=1e-6)
    scene = env.unwrapped.scene.copy()
    scene.object_positions[0] += 0.0
    other = maner_env.parallel_env(**SMALL)
    obs2, _ = other.reset(seed=99, options={"scene": scene})
    np.testing.assert_array_equal(obs2["robot_0"]["current"], obs["robot_0"]["current"])
    with pytest.raises(ValueError, match="n_agents"):
        maner_env.parallel_env(**{**SMALL, "n_agents": 3}).reset(options={"scene": scene})


def test_noise_knobs_change_observations_only_as_documented():
    clean = maner_env.parallel_env(**SMALL, task="random")
    noisy = maner_env.parallel_env(**SMALL, task="random", camera_error=0.02,
                                   odometry_drift=0.05, image_noise=8.0)
    o1, i1 = clean.reset(seed=6)
    o2, i2 = noisy.reset(seed=6)
    # Same scene; perturbed camera estimate; noisy images.
    np.testing.assert_array_equal(clean.unwrapped.scene.object_positions,
                                  noisy.unwrapped.scene.object_positions)
    assert i1["robot_0"]["camera"] == clean.unwrapped.camera
    assert i2["robot_0"]["camera"] != noisy.unwrapped.camera
    diff = o1["robot_0"]["current"].astype(int) - o2["robot_0"]["current"].astype(int)
    assert 4.0 < diff.std() < 12.0
    o1, *_ = clean.step(oracle(clean))
    driven = np.zeros(2)
    for _ in range(3):
        if not noisy.agents:
            break
        o2, _, _, _, info2 = noisy.step(oracle(noisy))
        driven += [info2[a]["step_distance_m"] for a in noisy.possible_agents]
    i = int(np.argmax(driven))
    agent = noisy.possible_agents[i]
    drift = o2[agent]["pose"][:2] - noisy.unwrapped.scene.robot_poses[i, :2]
    assert driven[i] > 0.5
    assert 1e-4 < np.linalg.norm(drift) < 6 * 0.05 * driven[i]  # sigma: 0.05 m per m driven
    np.testing.assert_allclose(o1["robot_0"]["pose"][:2],
                               clean.unwrapped.scene.robot_poses[0, :2], atol=1e-6)


def test_render_rgb_array_and_video(tmp_path):
    from maner_env.video import EpisodeRecorder, write_video

    env = maner_env.parallel_env(**{**SMALL, "render_mode": "rgb_array"})
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (128, 2 * 128 + 4, 3)
    rec = EpisodeRecorder(env, interval=1.0)
    rec.capture()
    env.step(oracle(env))
    assert len(rec.frames) >= 3
    assert all(np.diff(rec.times) >= 0)
    path = rec.save(tmp_path / "ep.gif", fps=5)
    assert path.stat().st_size > 1000
    with pytest.raises(ValueError, match="suffix|end in"):
        write_video(rec.frames, tmp_path / "ep.avi")
    with pytest.raises(ValueError, match="at least one"):
        write_video([], tmp_path / "x.gif")
    rec.detach()
    assert env.unwrapped.frame_callback is None
    # MP4 needs the optional 'video' extra (imageio-ffmpeg); everything above does not.
    pytest.importorskip("imageio_ffmpeg", reason="the optional 'video' extra is not installed")
    mp4 = write_video(rec.frames, tmp_path / "ep.mp4", fps=5)
    assert mp4.stat().st_size > 1000


def corridor_scene(blocker_xy):
    """4 m arena split by a wall at x = 2 with a 0.6 m gap; robot 1 stands at ``blocker_xy``."""
    from maner_env.scene import Obstacle, Scene

    size, cs = 4.0, 0.05
    parts = [np.array([[1.9, y0], [2.1, y0], [2.1, y1], [1.9, y1]])
             for y0, y1 in ((0.0, 1.7), (2.3, 4.0))]
    n = int(size / cs)
    centres = (np.arange(n) + 0.5) * cs
    occ = np.zeros((n, n), dtype=bool)
    for p in parts:
        occ[np.ix_((centres > p[:, 1].min()) & (centres < p[:, 1].max()),
                   (centres > p[:, 0].min()) & (centres < p[:, 0].max()))] = True
    return Scene(
        arena_size=size, robot_poses=np.array([[1.0, 2.0, 0.0], [*blocker_xy, 0.0]]),
        object_positions=np.array([[3.0, 1.0]]), object_colors=np.array([0]),
        object_rgb=np.array([[200, 40, 40]], dtype=np.uint8),
        target_positions=np.array([[3.0, 3.0]]), target_colors=np.array([0]),
        obstacles=(Obstacle("wall", tuple(parts)),), occupancy=occ, cell_size=cs,
        floor_gray=180, task="random",
    )


@pytest.mark.parametrize(("blocker", "expected"), [((2.0, 2.0), "plan_failed"),
                                                   ((3.5, 3.6), "placed")])
def test_waiting_robot_in_a_corridor_blocks_the_plan(blocker, expected):
    env = maner_env.parallel_env(n_agents=2, n_objects=1, image_size=96, max_cycles=5)
    env.reset(seed=0, options={"scene": corridor_scene(blocker)})
    scene = env.unwrapped.scene
    action = pick_place_action(uv(env, scene.object_positions[0]),
                               uv(env, scene.target_positions[0]))
    _, _, terms, _, infos = env.step({"robot_0": action})
    assert infos["robot_0"]["action_status"] == expected
    if expected == "plan_failed":
        assert "waits" in infos["robot_0"]["plan_reason"]
        np.testing.assert_array_equal(scene.object_positions[0], [3.0, 1.0])
    else:
        assert all(terms.values()) and infos["robot_0"]["success"]
