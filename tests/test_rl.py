"""RL with stable-baselines3: central env readiness, masks, adapter, MANER-initialised policy."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
import torch

import maner_env
from maner_agents.rl.train import CENTRAL_ID, build_model, make_central_vec_env
from maner_env.central import RearrangeCentralEnv

torch.set_num_threads(1)

SMALL = {"n_agents": 2, "n_objects": 3, "n_obstacles": 2, "image_size": 96, "max_cycles": 4}


@pytest.fixture
def hand_scene(make_scene):
    """4 m arena split by a wall at x = 2 (gap at y in [1.7, 2.3]); 2 robots, 2 objects.

    With 24 patches a patch is 1/6 m; the objects sit at patch centres (pixels (74, 26) and
    (14, 86) of a 96-pixel image).
    """
    from maner_env.scene import Obstacle

    parts = tuple(np.array([[1.9, y0], [2.1, y0], [2.1, y1], [1.9, y1]])
                  for y0, y1 in ((0.0, 1.7), (2.3, 4.0)))
    return make_scene(4.0, [(1.0, 1.0), (3.0, 3.0)], [(37 / 12, 13 / 12), (7 / 12, 43 / 12)],
                      [0, 2], [(3.0, 2.0), (1.0, 3.0)], [0, 2], [Obstacle("wall", parts)],
                      floor_gray=180)


def patch_index(xy, size=4.0, patches=24):
    col, row = (np.floor(np.asarray(xy) / size * patches)).astype(int)
    return int(row * patches + col)


def expected_pixel_actions(model, central_obs, image, camera, robot, n_robots, patches=24):
    """What the adapter must return, computed without it: the model's deterministic
    ``predict`` on the central observation (masks from perception of the full image, as the
    adapter documents) mapped to pixels by the documented rule: the pick point is the
    perceived object centroid in the pick patch nearest the patch centre, the place point the
    place patch's centre, index ``P`` = wait. Returns ``(actions, raw MultiDiscrete action)``."""
    from maner_agents.perception import perceive

    est = perceive(image, camera, n_robots=n_robots, robot=robot)
    s = camera.image_size / patches
    n_patch = patches * patches

    def centre(k):
        return np.array([(k % patches + 0.5) * s, (k // patches + 0.5) * s])

    from sb3_contrib import MaskablePPO

    kwargs = {}
    if isinstance(model, MaskablePPO):
        from maner_env.parallel import under_robot_distance

        pick = np.zeros(n_patch + 1, dtype=bool)
        cols = np.clip(np.floor(est.object_pixels / s).astype(int), 0, patches - 1)
        pick[cols[:, 1] * patches + cols[:, 0]] = True
        pick[-1] = True
        # Place mask: the adapter's documented rule (disc of the object radius free of
        # perceived obstacles/objects, inside the image, not under a robot).
        import cv2

        r = robot.object_radius * camera.pixels_per_meter
        k = int(np.ceil(r))
        dil = cv2.dilate(est.blocked.astype(np.uint8),
                         cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1)))
        cen = np.array([centre(i) for i in range(n_patch)])
        ci = np.clip(cen.astype(int), 0, camera.image_size - 1)
        free = (dil[ci[:, 1], ci[:, 0]] == 0) & np.all(
            (cen >= r) & (cen <= camera.image_size - r), axis=1)
        ruv = camera.world_to_pixel(np.asarray(central_obs["poses"])[:, :2].astype(np.float64))
        free &= (np.linalg.norm(cen[:, None] - ruv[None], axis=-1).min(axis=1)
                 >= under_robot_distance(robot) * camera.pixels_per_meter)
        kwargs["action_masks"] = np.tile(np.concatenate([pick, np.append(free, True)]),
                                         n_robots)
    action, _ = model.predict(central_obs, deterministic=True, **kwargs)
    action = np.asarray(action).reshape(-1)
    out = {}
    for i in range(n_robots):
        pk, pl = int(action[2 * i]), int(action[2 * i + 1])
        if pk >= n_patch or pl >= n_patch:
            out[f"robot_{i}"] = None
            continue
        cols = np.floor(est.object_pixels / s).astype(int)
        inside = np.flatnonzero(cols[:, 1] * patches + cols[:, 0] == pk)
        if inside.size:
            d = np.linalg.norm(est.object_pixels[inside] - centre(pk), axis=1)
            pick_uv = est.object_pixels[inside[np.argmin(d)]]
        else:
            pick_uv = centre(pk)
        out[f"robot_{i}"] = np.concatenate([pick_uv, centre(pl)])
    return out, action


def assert_same_actions(got, want):
    assert set(got) == set(want)
    for a in want:
        if want[a] is None:
            assert got[a] is None, (a, got[a])
        else:
            assert got[a] is not None, a
            np.testing.assert_allclose(np.asarray(got[a], dtype=np.float64), want[a], atol=1e-4)


def test_observation_memory_fits_a_2048x8_rollout_buffer():
    from sb3_contrib.common.maskable.buffers import MaskableDictRolloutBuffer

    env = RearrangeCentralEnv(n_agents=2, n_objects=8, image_size=96)
    obs, _ = env.reset(seed=0)
    o, m = env.obs_size, 2
    expected = 2 * o * o * 3 + m * 3 * 4 + m * 2 * 4 + 4
    assert sum(v.nbytes for v in obs.values()) == expected
    assert sum(int(np.prod(s.shape)) * s.dtype.itemsize
               for s in env.observation_space.values()) == expected
    buf = MaskableDictRolloutBuffer(4, env.observation_space, env.action_space, n_envs=2)
    per_step = (sum(v.nbytes for v in buf.observations.values()) + buf.action_masks.nbytes
                + buf.actions.nbytes) / 8
    assert per_step < 2e9 / (2048 * 8)
    assert buf.observations["current"].dtype == np.uint8  # stored as uint8, not float32


#: Checker warnings known to be harmless: the per-robot ``(M, 3)`` poses and ``(M, 2)`` pixel
#: positions are 2-D Boxes on purpose (MultiInputPolicy flattens them).
HARMLESS_WARNINGS = (r"Your observation (poses|robot_uv) has an unconventional shape",)


def test_sb3_check_env_on_central_view():
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # anything else the checker says fails the test
        for pattern in HARMLESS_WARNINGS:
            warnings.filterwarnings("ignore", message=pattern, category=UserWarning)
        check_env(gymnasium.make(CENTRAL_ID, **SMALL).unwrapped, warn=True)


def test_subproc_make_vec_env_steps_two_envs():
    venv = make_central_vec_env(2, seed=3, subproc=True, **SMALL)
    try:
        obs = venv.reset()
        assert obs["current"].shape == (2, 96, 96, 3) and obs["robot_uv"].shape == (2, 2, 2)
        masks = np.stack(venv.env_method("action_masks"))
        assert masks.shape == (2, 4 * 577)
        for _ in range(3):
            obs, rew, done, info = venv.step(np.stack([venv.action_space.sample()] * 2))
            assert rew.shape == (2,) and np.all(np.isfinite(rew))
    finally:
        venv.close()


def test_masks_on_a_hand_made_scene_and_adapter_masks_agree(hand_scene):
    from maner_agents.rl.sb3_policy import SB3Policy

    env = RearrangeCentralEnv(n_agents=2, n_objects=2, image_size=96)
    obs, info = env.reset(seed=0, options={"scene": hand_scene})
    mask = env.action_masks().reshape(2, 2, 577)
    np.testing.assert_array_equal(mask[0], mask[1])
    pick, place = mask[0]
    assert set(np.flatnonzero(pick)) == {patch_index((3.0, 1.0)), patch_index((0.5, 3.5)), 576}
    assert place[576]
    assert not place[patch_index((3.0, 1.0))] and not place[patch_index((0.5, 3.5))]
    assert not place[patch_index((2.0, 0.5))] and not place[patch_index((2.0, 3.5))]  # wall
    assert not place[patch_index((1.0, 1.0))] and not place[patch_index((3.0, 3.0))]  # robots
    assert place[patch_index((3.4, 1.9))] and place[patch_index((0.6, 0.6))]
    np.testing.assert_allclose(obs["robot_uv"], [[24, 24], [72, 72]], atol=1e-4)
    assert obs["pixels_per_meter"][0] == pytest.approx(24.0)

    # The adapter's perception-based masks (no ground truth) match on this clean scene.
    policy = SB3Policy.__new__(SB3Policy)
    policy.n_robots, policy.patches, policy.n_patches = 2, 24, 576
    policy._camera, policy._robot = info["camera"], info["robot"]
    policy._cell, policy._occupancy = env.env.scene.cell_size, None
    from maner_agents.perception import perceive

    par_obs = env.env._observations()
    est = perceive(par_obs["robot_0"]["current"], info["camera"], n_robots=2)
    amask = policy._masks(est, obs["poses"], par_obs["robot_0"]["target"]).reshape(2, 2, 577)
    np.testing.assert_array_equal(amask[0, 0], pick)
    assert np.mean(amask[0, 1] == place) > 0.95
    policy._agents = ["robot_0", "robot_1"]
    acts = policy.to_pixel_actions(np.array([patch_index((3.0, 1.0)), patch_index((3.4, 1.9)),
                                             576, 3]), est)
    assert acts["robot_1"] is None
    np.testing.assert_allclose(acts["robot_0"][:2], [74, 26], atol=0.5)


def test_supersuit_parameter_sharing_route_is_unsupported():
    import supersuit as ss
    from stable_baselines3 import PPO

    venv = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(maner_env.parallel_env(**SMALL)),
                                 1, num_cpus=0, base_class="stable_baselines3")
    try:
        venv.reset()
        with pytest.raises(AssertionError, match="action space"):
            PPO("MultiInputPolicy", venv)
        acts = [venv.action_space.sample() for _ in range(venv.num_envs)]
        with pytest.raises((IndexError, TypeError)):  # list -> TypeError, array -> IndexError
            venv.step(acts)
    finally:
        venv.close()


def test_ppo_trains_saves_reloads_and_benchmarks_through_the_adapter(tmp_path):
    from maner_agents.cli import main

    venv = make_central_vec_env(1, seed=0, **SMALL)
    model = build_model("ppo", venv, seed=0, n_steps=100, batch_size=50, n_epochs=1)
    model.learn(200)
    assert model.num_timesteps == 200
    path = tmp_path / "ppo.zip"
    model.save(path)
    out = tmp_path / "bench"
    rc = main(["bench", "--policies", f"sb3:{path}", "--agents", "2", "--objects", "3",
               "--episodes", "1", "--out", str(out), "--no-plots", "--no-progress",
               "--no-lower-bound", "--workers", "1", "--env", "max_cycles=3", "image_size=96",
               "n_obstacles=2"])
    assert rc == 0
    import json

    rec = json.loads((out / "episodes.jsonl").read_text().splitlines()[0])
    assert rec["policy"] == "sb3:ppo" and rec["steps"] >= 1 and "error" not in str(
        rec.get("failure_reason") or "")


def test_adapter_matches_model_prediction_on_the_central_observation(tmp_path):
    from sb3_contrib import MaskablePPO

    from maner_agents.rl.sb3_policy import SB3Policy

    env = gymnasium.make(CENTRAL_ID, **SMALL)
    model = MaskablePPO("MultiInputPolicy", env, n_steps=16, batch_size=16, seed=0)
    model.save(tmp_path / "m.zip")
    policy = SB3Policy(str(tmp_path / "m.zip"))
    assert policy.maskable
    central = env.unwrapped
    obs_c, _ = central.reset(seed=5)
    par_obs = central.env._observations()
    infos = {a: {"camera": central.env.estimated_camera, "robot": central.scene.robot,
                 "agent_index": i} for i, a in enumerate(central.env.possible_agents)}
    policy.reset(infos, seed=5)
    rebuilt = policy.central_observation(par_obs)
    for k in obs_c:
        np.testing.assert_allclose(rebuilt[k], obs_c[k], atol=1e-4)
    acts = policy.act(par_obs)
    assert set(acts) == {"robot_0", "robot_1"}
    for a in acts.values():
        assert a is None or (a.shape == (4,) and np.all((a >= 0) & (a <= 96)))
    # The same as the model's own deterministic prediction on the env's central observation,
    # mapped to pixels by the documented rule (computed here without the adapter).
    want, raw = expected_pixel_actions(MaskablePPO.load(tmp_path / "m.zip"), obs_c,
                                       par_obs["robot_0"]["current"], central.env.camera,
                                       central.scene.robot, 2)
    assert_same_actions(acts, want)
    assert any(v is not None for v in want.values()), raw  # not a trivial all-wait comparison
    with pytest.raises(ValueError, match="not found"):
        SB3Policy(str(tmp_path / "missing.zip"))


# ---------------------------------------------------------------------------- MANER policy
def test_maner_policy_needs_weights_or_random_init(tmp_path):
    from maner_agents.maner.checkpoint import CheckpointNotFoundError

    venv = make_central_vec_env(1, **SMALL)
    with pytest.raises(CheckpointNotFoundError):
        build_model("maner_ppo", venv, weights=str(tmp_path / "nope"))
    with pytest.raises(ValueError, match="patch grid"):
        build_model("maner_ppo", make_central_vec_env(1, patches=12, **SMALL), random_init=True)


def test_maner_features_find_the_picked_object(hand_scene):
    from maner_agents.rl.maner_features import central_frame, feas_qual_for_pick, pick_inputs

    env = RearrangeCentralEnv(n_agents=2, n_objects=2, image_size=96)
    obs, _ = env.reset(seed=0, options={"scene": hand_scene})
    frame = central_frame(obs["current"], obs["target"], obs["robot_uv"],
                          float(obs["pixels_per_meter"][0]), 96, 4)
    pi = pick_inputs(frame)
    assert len(pi) == 2 and pi[0].img.shape == (6, 96, 96) and pi[0].map.shape == (1, 96, 96)
    assert pi[0].map[0, 24, 24] == 127 and pi[0].map[0, 72, 72] == -127
    fq = feas_qual_for_pick(frame, np.array([patch_index((3.0, 1.0)), 576]), 24)
    assert fq[1] is None
    feas, qual = fq[0]
    assert feas.map[1, 26, 74] == 127  # +1 marker at the object (u=74, v=26)
    assert qual.map[0].max() == 127 and qual.map[1:].max() == 0  # red one-hot channel
    assert feas.map[0, 20, 48] > 100 and feas.map[0, 48, 48] == 0  # wall blocked, gap free


def test_maner_policy_logprobs_masks_and_reload(tmp_path):
    from maner_agents.rl.maner_sb3 import load_maner_ppo
    from maner_agents.rl.sb3_policy import SB3Policy

    venv = make_central_vec_env(1, seed=0, **SMALL)
    model = build_model("maner_ppo", venv, random_init=True, n_steps=8, batch_size=8, n_epochs=1)
    pol = model.policy
    obs = venv.reset()
    masks = np.stack(venv.env_method("action_masks"))
    obs_t, _ = pol.obs_to_tensor(obs)
    with torch.no_grad():
        acts, values, logp = pol(obs_t, action_masks=masks)
        v2, logp2, ent = pol.evaluate_actions(obs_t, acts, action_masks=masks)
    torch.testing.assert_close(logp, logp2)
    torch.testing.assert_close(values, v2)
    assert values.shape == (1, 1) and torch.all(ent > 0)
    a = acts.numpy().reshape(2, 2)
    m = masks.reshape(2, 2, 577)
    for r in range(2):
        assert m[r, 0, a[r, 0]] and (a[r, 0] == 576 or m[r, 1, a[r, 1]])
    # the policy gradient reaches the heatmap networks, not the critic's extractor
    pol.optimizer.zero_grad()
    _, lp, _ = pol.evaluate_actions(obs_t, acts, action_masks=masks)
    lp.sum().backward()
    assert pol.pick_net.head.weight.grad is not None
    assert all(p.grad is None for p in pol.value_mlp.parameters())

    model.learn(8)
    path = tmp_path / "maner.zip"
    model.save(path)
    again = load_maner_ppo(path)
    for k, v in model.policy.state_dict().items():
        torch.testing.assert_close(again.policy.state_dict()[k], v)
    policy = SB3Policy(str(path))
    penv = maner_env.parallel_env(**SMALL)
    par_obs, infos = penv.reset(seed=2)
    policy.reset(infos, seed=2)
    out = policy.act(par_obs)
    # The reloaded MANER model drives the env: its act() is the model's deterministic choice ...
    want, _ = expected_pixel_actions(again, policy.central_observation(par_obs),
                                     par_obs["robot_0"]["current"], penv.unwrapped.camera,
                                     penv.unwrapped.scene.robot, 2)
    assert_same_actions(out, want)
    # ... and the env accepts it: robots given a pick-place try it, the others wait.
    _, rewards, _, _, step_infos = penv.step(out)
    assert set(step_infos) == set(rewards) == {"robot_0", "robot_1"}
    for agent, info in step_infos.items():
        assert info["action_status"] in maner_env.parallel.ACTION_STATUSES
        assert (info["action_status"] == "wait") == (out[agent] is None), (agent, info)
        assert np.isfinite(rewards[agent])
