"""Regression tests for the bad-input holes of issue 16 (one probe per hole, as reported).

Each test reproduces a probe that crashed, hung, ran out of memory or returned garbage on the
code before the fix: physical bounds on the config and the robot, the physics keeping bodies
inside the arena whatever noise it accepts, bounded perception cost, strict action parsing,
results files naming the bad file and line, checked reset scenes and checksummed weights.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import maner_env
import maner_env.parallel as parallel_mod
from maner_env.actions import pick_place_action
from maner_env.config import NOISE_RANGES, EnvConfig
from maner_env.physics import MAX_EXECUTION_NOISE, PhysicsWorld
from maner_env.render import apply_image_noise
from maner_env.robot import ROBOT_RANGES, RobotSpec


def _inside(scene, tol: float = 0.0021) -> bool:
    """Every robot and object centre at least its radius (minus ``tol``) from the border."""
    size, spec = scene.arena_size, scene.robot
    robots, objects = scene.robot_poses[:, :2], scene.object_positions
    return bool(np.all(np.isfinite(robots)) and np.all(np.isfinite(objects))
                and np.all(robots >= spec.radius - tol)
                and np.all(robots <= size - spec.radius + tol)
                and np.all(objects >= spec.object_radius - tol)
                and np.all(objects <= size - spec.object_radius + tol))


# ---------------------------------------------------------------- 1. execution noise and walls
def test_execution_noise_has_a_physical_bound():
    lo, hi = NOISE_RANGES["execution_noise"]
    with pytest.raises(ValueError, match=r"execution_noise .*\[0, 0\.1\]"):
        maner_env.parallel_env(n_agents=1, n_objects=4, execution_noise=0.2)
    with pytest.raises(ValueError, match="execution_noise"):
        maner_env.parallel_env(execution_noise=1e308)
    assert EnvConfig(execution_noise=hi).execution_noise == hi
    with pytest.raises(ValueError, match="execution_noise"):
        PhysicsWorld(_scene(), np.random.default_rng(0), execution_noise=1e308)


def _scene():
    env = maner_env.parallel_env(n_agents=1, n_objects=4, image_size=96)
    env.reset(seed=4)
    return env.scene


@pytest.mark.parametrize("noise", [0.1, 0.2, MAX_EXECUTION_NOISE])
def test_issue_probe_robot_stays_in_the_arena_under_execution_noise(monkeypatch, noise):
    # The issue's probe: 1 robot, seed 4, one step picking object 0 and placing it on target 0
    # left the robot at (5.58, 1.99) in a 5.09 m arena at execution_noise = 0.2. The env now
    # refuses 0.2, so the physics is run at that noise (and at its own maximum) directly.
    monkeypatch.setattr(parallel_mod, "PhysicsWorld",
                        lambda scene, rng, _noise: PhysicsWorld(scene, rng, noise))
    env = maner_env.parallel_env(n_agents=1, n_objects=4)
    env.reset(seed=4)
    scene, cam = env.scene, env.camera
    action = pick_place_action(cam.world_to_pixel(scene.object_positions[0]),
                               cam.world_to_pixel(scene.target_positions[0]))
    _, _, _, _, infos = env.step({"robot_0": action})
    assert infos["robot_0"]["step_duration_s"] > 0  # the step really executed
    assert _inside(env.scene), (env.scene.robot_poses, env.scene.arena_size)


def test_robot_driven_into_the_wall_with_heavy_slip_never_leaves(make_scene, box):
    scene = make_scene(5.0, [[2.5, 2.5, 0.0]], [[2.5, 1.0]], obstacles=[box(3.2, 0.0, 3.6, 5.0)])
    for seed in range(2):
        s = scene.copy()
        world = PhysicsWorld(s, np.random.default_rng(seed), execution_noise=0.5)
        # References far beyond the obstacle and beyond the arena border.
        world.execute([np.array([[0.0, 2.5, 2.5], [20.0, 2.5, -3.0], [40.0, 9.0, 2.5]])])
        assert _inside(s)
        assert s.robot_poses[0, 0] < 3.2  # never crossed the 0.4 m obstacle wall


# ---------------------------------------------------------------- 2. blur
def test_blur_has_an_upper_bound():
    with pytest.raises(ValueError, match=r"blur .*\[0, 10\]"):
        maner_env.parallel_env(image_size=96, blur=1e308)
    with pytest.raises(ValueError, match="blur"):
        maner_env.parallel_env(image_size=96, blur=1e5)
    image = np.zeros((64, 64, 3), np.uint8)
    with pytest.raises(ValueError, match="blur"):
        apply_image_noise(image, blur=1e5)
    with pytest.raises(ValueError, match="noise_std"):
        apply_image_noise(image, noise_std=1e308, rng=np.random.default_rng(0))
    env = maner_env.parallel_env(image_size=96, blur=NOISE_RANGES["blur"][1], n_objects=2)
    obs, _ = env.reset(seed=0)
    assert obs["robot_0"]["current"].shape == (96, 96, 3)


# ---------------------------------------------------------------- 4. RobotSpec bounds
@pytest.mark.parametrize(("name", "value"), [
    ("place_duration", 1e6), ("place_duration", 1e9), ("pick_duration", 1e6),
    ("max_speed", 1e-9), ("max_speed", math.inf), ("max_speed", math.nan),
    ("radius", 50.0), ("object_radius", 1e-6), ("reach", 1e3), ("radius", "0.2"),
    ("pick_duration", True),
])
def test_robot_spec_has_physical_bounds(name, value):
    lo, hi = ROBOT_RANGES[name]
    with pytest.raises(ValueError, match=rf"RobotSpec\.{name} .*\[{lo:g}, {hi:g}\]"):
        RobotSpec(**{name: value})
    with pytest.raises(ValueError, match=name):
        maner_env.parallel_env(robot={name: value})


def test_robot_spec_bounds_admit_the_defaults_and_the_extremes():
    RobotSpec()
    RobotSpec(max_speed=ROBOT_RANGES["max_speed"][0], place_duration=60.0, pick_duration=0.0)
    RobotSpec(radius=1.0, reach=2.0, object_radius=0.5)


# ---------------------------------------------------------------- 5. huge noise values
@pytest.mark.parametrize("name", ["odometry_drift", "camera_error", "image_noise"])
def test_huge_noise_values_are_rejected_naming_the_range(name):
    hi = NOISE_RANGES[name][1]
    with pytest.raises(ValueError, match=rf"{name} .*\[0, {hi:g}\]"):
        maner_env.parallel_env(**{name: 1e308})
    EnvConfig(**{name: hi})


def test_noise_at_its_bounds_gives_finite_poses_and_cameras():
    env = maner_env.parallel_env(n_agents=2, n_objects=4, image_size=96,
                                 odometry_drift=NOISE_RANGES["odometry_drift"][1],
                                 camera_error=NOISE_RANGES["camera_error"][1])
    for seed in range(5):
        obs, infos = env.reset(seed=seed)
        cam = infos["robot_0"]["camera"]
        assert math.isfinite(cam.pixels_per_meter) and cam.pixels_per_meter > 0
        assert all(math.isfinite(v) for v in (*cam.offset, cam.theta))
        scene = env.scene
        actions = {a: pick_place_action(env.camera.world_to_pixel(scene.object_positions[i]),
                                        env.camera.world_to_pixel(scene.target_positions[i]))
                   for i, a in enumerate(env.agents)}
        obs, *_ = env.step(actions)
        for a in obs:
            pose = obs[a]["pose"]
            assert np.all(np.isfinite(pose)) and env.observation_space(a)["pose"].contains(pose)


# ---------------------------------------------------------------- 6. malformed actions
@pytest.fixture(scope="module")
def small_env():
    env = maner_env.parallel_env(n_agents=1, n_objects=2, image_size=96)
    env.reset(seed=0)
    return env


@pytest.mark.parametrize("action", [
    [10**400, 1, 1, 1],
    np.array([1, 2, 3, 4], dtype=complex),
    [1 + 0j, 2, 3, 4],
    ["1", "2", "3", "4"],
    np.array(["1", "2", "3", "4"]),
    np.array([True, True, False, True]),
    [True, 1, 1, 1],
    [1.5, True, 1, 1],
    [1, 2, [3], 4],
    {"mode": 1, "pick": [10**400, 1], "place": [1, 1]},
    {"mode": 1, "pick": np.array([1, 2], dtype=complex), "place": [1, 1]},
    {"mode": 1, "pick": ["1", "2"], "place": [1, 1]},
    {"mode": 1, "pick": [True, False], "place": [1, 1]},
    {"mode": 10**400, "pick": [1, 1], "place": [1, 1]},
    {"mode": 0, "pick": "12", "place": [1, 1]},
])
def test_every_malformed_action_raises_value_error(small_env, action):
    before = small_env.scene.robot_poses.copy()
    with pytest.raises(ValueError, match="robot_0"):
        small_env.step({"robot_0": action})
    np.testing.assert_array_equal(small_env.scene.robot_poses, before)  # nothing changed
    assert small_env.agents == ["robot_0"]


def test_real_number_actions_of_any_int_or_float_dtype_are_accepted(small_env):
    from maner_env.actions import parse_action

    for arr in ([1, 2, 3, 4], np.array([1, 2, 3, 4], np.uint8), np.float32([1.5, 2, 3, 4]),
                np.float16([1, 2, 3, 4]), (np.int64(1), 2.0, 3, 4)):
        act = parse_action("robot_0", arr, 96)
        assert act is not None and act.pick[0] in (1.0, 1.5)


# ---------------------------------------------------------------- 7. results folder
TINY_BENCH = ["--policies", "wait", "--agents", "1", "--objects", "2", "--episodes", "1",
              "--workers", "1", "--no-progress", "--no-plots", "--no-html", "--no-lower-bound",
              "--env", "n_obstacles=0", "image_size=96", "max_cycles=2"]


@pytest.fixture()
def bench_dir(tmp_path, capsys):
    from maner_agents.cli import main

    out = tmp_path / "res"
    assert main(["bench", *TINY_BENCH, "--out", str(out), "--reference", "wait"]) == 0
    capsys.readouterr()
    return out


def test_bench_names_the_file_and_line_of_a_record_without_keys(bench_dir, capsys):
    from maner_agents.cli import main

    with open(bench_dir / "episodes.jsonl", "a") as fh:
        fh.write('{"policy": "wait", "placed": 1}\n')  # a JSON line without the expected keys
    code = main(["bench", *TINY_BENCH, "--out", str(bench_dir), "--reference", "wait"])
    err = capsys.readouterr().err
    assert code == 2
    assert f"{bench_dir / 'episodes.jsonl'}:2" in err and "config_key" in err
    assert main(["report", str(bench_dir), "--no-plots"]) == 2
    assert f"{bench_dir / 'episodes.jsonl'}:2" in capsys.readouterr().err


def test_bench_names_a_truncated_run_json(bench_dir, capsys):
    from maner_agents.cli import main

    run = bench_dir / "run.json"
    run.write_text(run.read_text()[:40])
    code = main(["bench", *TINY_BENCH, "--out", str(bench_dir), "--reference", "wait"])
    err = capsys.readouterr().err
    assert code == 2 and str(run) in err and "not valid JSON" in err
    assert "Traceback" not in err


@pytest.mark.parametrize(("text", "message"), [
    ('{"config_key": "c", "seed": 1}\n', "policy"),
    ('{"policy": "a", "config_key": "c", "seed": "1"}\n', "seed"),
    ('{"policy": "a", "config_key": "c", "seed": true}\n', "seed"),
])
def test_results_dir_rejects_unkeyable_records_naming_file_and_line(tmp_path, text, message):
    from maner_agents.bench.results import ResultsDir, ResultsFileError
    from maner_agents.bench.summary import summarize_file

    rd = ResultsDir(tmp_path)
    rd.append({"policy": "a", "config_key": "c", "seed": 0})
    with open(rd.episodes_path, "a") as fh:
        fh.write(text)
    for call in (rd.load_records, lambda: summarize_file(str(rd.episodes_path))):
        with pytest.raises(ResultsFileError, match=rf"episodes\.jsonl:2: .*{message}"):
            call()


def test_results_dir_names_malformed_json_files(tmp_path):
    from maner_agents.bench.results import ResultsDir, ResultsFileError

    rd = ResultsDir(tmp_path)
    rd.run_path.write_text('{"suite": {"name": "q"')
    with pytest.raises(ResultsFileError, match=r"run\.json:1:\d+: not valid JSON"):
        rd.load_spec()
    rd.summary_path.write_text("[1, 2]")
    with pytest.raises(ResultsFileError, match=r"summary\.json: expected a JSON object"):
        rd.load_summary()


# ---------------------------------------------------------------- 3. perception on saturated images
def _blocks(size: int, block: int, seed: int) -> np.ndarray:
    """Random blocks of palette colours (objects, ID rings, greys): thousands of blobs."""
    from maner_env.palette import OBJECT_CLASS_RGB, ROBOT_ID_RGB

    pal = np.array(list(OBJECT_CLASS_RGB) + list(ROBOT_ID_RGB) + [(128, 128, 128)] * 3, np.uint8)
    rng = np.random.default_rng(seed)
    small = pal[rng.integers(0, len(pal), (size // block + 1, size // block + 1))]
    return np.ascontiguousarray(np.repeat(np.repeat(small, block, 0), block, 1)[:size, :size])


def _check_estimate(est) -> None:
    assert np.all(np.isfinite(est.object_positions)) and np.all(np.isfinite(est.object_pixels))
    found = est.robot_found
    assert np.all(np.isfinite(est.robot_positions[found]))
    assert np.all(np.isfinite(est.robot_headings[found]))  # never NaN for a found robot
    assert est.n_objects <= 256


@pytest.mark.parametrize("size", [96, 480])
def test_perceive_on_an_all_red_image_is_fast_and_finds_no_objects(size):
    import time

    from maner_agents.perception import perceive
    from maner_env.camera import Camera

    image = np.zeros((size, size, 3), np.uint8)
    image[..., 0] = 255
    t0 = time.process_time()
    est = perceive(image, Camera.for_arena(5.0, size))
    # Was 32 s (2,418 objects) at 96 px and a 10.9 GiB allocation at 480 px; linear now
    # (about 0.1 s at 480 px on an idle core), so 30 s of CPU is a loose guard, not a timing.
    assert time.process_time() - t0 < 30.0
    assert est.n_objects == 0 and est.blocked.all()
    _check_estimate(est)


@pytest.mark.parametrize(("size", "block", "seed"), [(96, 2, 0), (96, 4, 1), (480, 8, 2),
                                                     (480, 16, 3)])
def test_perceive_on_random_saturated_images_is_bounded_and_finite(size, block, seed):
    from maner_agents.perception import perceive
    from maner_env.camera import Camera

    est = perceive(_blocks(size, block, seed), Camera.for_arena(5.0, size))
    _check_estimate(est)


def test_perceive_caps_the_components_it_considers():
    from maner_agents.perception import PerceptionConfig, perceive
    from maner_env.camera import Camera

    image = np.full((96, 96, 3), 200, np.uint8)
    image[1::3, 1::3] = (230, 30, 30)  # 1,024 isolated red pixels: 1,024 components
    cam = Camera.for_arena(5.0, 96)
    est = perceive(image, cam, config=PerceptionConfig(max_components=10, min_object_mass=0.0))
    assert est.n_objects <= 10
    with pytest.raises(ValueError, match="max_components"):
        PerceptionConfig(max_components=0)


# ---------------------------------------------------------------- 8. degenerate perception input
@pytest.mark.parametrize("size", [0, 1, 7])
def test_perceive_rejects_tiny_images_with_value_error(size):
    from maner_agents.perception import perceive
    from maner_env.camera import Camera

    image = np.zeros((size, size, 3), np.uint8)
    if size == 0:
        with pytest.raises(ValueError, match="image_size"):
            Camera(size, 1.0)
        return
    with pytest.raises(ValueError, match="at least 8"):
        perceive(image, Camera(size, size / 5.0))


@pytest.mark.parametrize("kwargs", [dict(pixels_per_meter=0), dict(pixels_per_meter=-2.0),
                                    dict(pixels_per_meter=math.inf),
                                    dict(pixels_per_meter=19.2, offset=(math.nan, 0.0)),
                                    dict(pixels_per_meter=19.2, theta=math.inf)])
def test_camera_rejects_degenerate_calibrations(kwargs):
    from maner_env.camera import Camera

    with pytest.raises(ValueError, match=next(iter(kwargs)) if len(kwargs) == 1
                       else list(kwargs)[1]):
        Camera(96, **kwargs)


# ---------------------------------------------------------------- 9. checked resets
@pytest.fixture()
def reset_env():
    env = maner_env.parallel_env(n_agents=2, n_objects=4, image_size=96, n_obstacles=(3, 3))
    env.reset(seed=3)
    return env


def _with(scene, **changes):
    s = scene.copy()
    for k, v in changes.items():
        setattr(s, k, v)
    return s


def test_reset_rejects_nan_positions(reset_env):
    scene = reset_env.scene
    poses = scene.robot_poses.copy()
    poses[0, 0] = np.nan
    with pytest.raises(ValueError, match=r"options\['scene'\]\.robot_poses holds NaN"):
        reset_env.reset(options={"scene": _with(scene, robot_poses=poses)})
    objects = scene.object_positions.copy()
    objects[1, 1] = np.inf
    with pytest.raises(ValueError, match="object_positions holds NaN or inf"):
        reset_env.reset(options={"scene": _with(scene, object_positions=objects)})


def test_reset_rejects_objects_outside_the_arena(reset_env):
    scene = reset_env.scene
    objects = scene.object_positions.copy()
    objects[2] = (scene.arena_size + 1.0, 1.0)
    with pytest.raises(ValueError, match="object 2 .* outside the"):
        reset_env.reset(options={"scene": _with(scene, object_positions=objects)})
    targets = scene.target_positions.copy()
    targets[0] = (-0.5, 1.0)
    with pytest.raises(ValueError, match="target 0 .* outside the"):
        reset_env.reset(options={"scene": _with(scene, target_positions=targets)})


def test_reset_rejects_robots_and_objects_inside_obstacles(reset_env):
    scene = reset_env.scene
    part = scene.obstacles[0].parts[0]
    inside = part.mean(axis=0)  # centroid of a convex part: inside the obstacle
    r, c = int(inside[1] // scene.cell_size), int(inside[0] // scene.cell_size)
    assert scene.occupancy[r, c]
    poses = scene.robot_poses.copy()
    poses[1, :2] = inside
    with pytest.raises(ValueError, match="robot 1 .* overlaps a static obstacle"):
        reset_env.reset(options={"scene": _with(scene, robot_poses=poses)})
    objects = scene.object_positions.copy()
    objects[0] = inside
    with pytest.raises(ValueError, match="object 0 .* inside a static obstacle"):
        reset_env.reset(options={"scene": _with(scene, object_positions=objects)})


def test_reset_rejects_inconsistent_scenes(reset_env):
    scene = reset_env.scene
    colors = scene.object_colors.copy()
    colors[0] = (colors[0] + 1) % 3
    with pytest.raises(ValueError, match="could never be matched"):
        reset_env.reset(options={"scene": _with(scene, object_colors=colors)})
    poses = scene.robot_poses.copy()
    poses[1, :2] = poses[0, :2] + 0.05
    with pytest.raises(ValueError, match="robots 0 and 1 overlap"):
        reset_env.reset(options={"scene": _with(scene, robot_poses=poses)})
    with pytest.raises(ValueError, match="task"):
        reset_env.reset(options={"scene": _with(scene, task="stack")})


def test_reset_rejects_unknown_option_keys(reset_env):
    with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['scnee'\]"):
        reset_env.reset(seed=0, options={"scnee": reset_env.scene})
    reset_env.reset(seed=0, options={})  # empty options are fine
    reset_env.reset(seed=0, options={"scene": reset_env.scene})


def test_scenes_the_physics_produces_are_valid_reset_scenes():
    from maner_env.scene import validate_scene

    env = maner_env.parallel_env(n_agents=3, n_objects=8, image_size=96,
                                 execution_noise=NOISE_RANGES["execution_noise"][1])
    for seed in range(2):
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        for _ in range(4):
            scene = env.scene
            actions = {a: pick_place_action(
                np.clip(env.camera.world_to_pixel(scene.object_positions[rng.integers(8)]), 0, 96),
                rng.uniform(5, 91, 2)) for a in env.agents}
            env.step(actions)
            validate_scene(env.scene)
            # Objects pushed into obstacles sank 1.2 cm at execution_noise 0.1; now a few mm.
            assert _obstacle_penetration(env.scene) < 0.005
            if not env.agents:
                break


def _obstacle_penetration(scene) -> float:
    """Deepest overlap in metres of a robot or object disc with a static obstacle polygon."""
    import pymunk

    space = pymunk.Space()
    for ob in scene.obstacles:
        for part in ob.parts:
            space.add(pymunk.Poly(space.static_body, [tuple(map(float, v)) for v in part]))
    spec, worst = scene.robot, 0.0
    bodies = [(p[:2], spec.radius) for p in scene.robot_poses]
    bodies += [(p, spec.object_radius) for p in scene.object_positions]
    for xy, rad in bodies:
        hit = space.point_query_nearest(tuple(map(float, xy)), rad, pymunk.ShapeFilter())
        if hit is not None:
            worst = max(worst, rad - hit.distance)
    return worst


# ---------------------------------------------------------------- 10. checksummed weights
def test_shipped_sidecars_carry_the_sha256_of_their_weights():
    import json

    from maner_agents.maner.checkpoint import (
        DEFAULT_WEIGHTS_DIR,
        file_sha256,
        verify_checksum,
    )

    for net in ("pick", "feas", "qual"):
        side = json.loads((DEFAULT_WEIGHTS_DIR / f"{net}.json").read_text())
        digest = file_sha256(DEFAULT_WEIGHTS_DIR / f"{net}.safetensors")
        assert side["sha256"] == digest
        assert verify_checksum(DEFAULT_WEIGHTS_DIR / f"{net}.safetensors") == digest


def test_corrupted_tensor_data_is_refused_naming_the_file(tmp_path):
    import shutil

    from maner_agents.maner.checkpoint import (
        DEFAULT_WEIGHTS_DIR,
        CheckpointError,
        load_checkpoint,
    )
    from maner_agents.maner.policy import ManerPolicy

    folder = tmp_path / "weights"
    shutil.copytree(DEFAULT_WEIGHTS_DIR, folder)
    path = folder / "feas.safetensors"
    data = bytearray(path.read_bytes())
    data[-8] ^= 0x40  # flip one bit of the last tensor's data: still a valid safetensors file
    path.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=r"feas\.safetensors is corrupt: its sha256"):
        load_checkpoint(path, "feas")
    with pytest.raises(CheckpointError, match=r"feas\.safetensors .*feas\.json"):
        ManerPolicy.from_pretrained(folder)
    # A broken sidecar is named too.
    (folder / "feas.json").write_text('{"sha256": "abc"}')
    with pytest.raises(CheckpointError, match=r"feas\.json has an invalid sha256"):
        load_checkpoint(path, "feas")
    (folder / "feas.json").write_text("{")
    with pytest.raises(CheckpointError, match=r"feas\.json is not valid JSON"):
        load_checkpoint(path, "feas")
