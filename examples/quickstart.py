"""Quickstart: make the env, run one scripted episode, write a GIF of what the robots did.

The scripted policy here is an ORACLE: it reads the privileged ground truth
``env.unwrapped.scene`` (true object and target positions). Real policies only get the
observations (``current``/``target`` images, odometry ``pose``) and the reset ``infos``
(camera calibration); see ``maner_agents`` for MANER and ``baselines`` for the classical ones.

Run: ``python examples/quickstart.py [--out episode.gif] [--seed 0]``
"""

from __future__ import annotations

import argparse

import numpy as np

import maner_env
from maner_env.actions import pick_place_action, wait_action
from maner_env.matching import match_targets
from maner_env.video import EpisodeRecorder

FAILED = {"no_object", "object_taken", "place_blocked", "plan_failed", "pick_missed"}


def oracle_actions(env, rng: np.random.Generator, last_infos: dict | None = None) -> dict:
    """ORACLE (privileged): every robot moves a distinct misplaced object.

    Preferred move: onto a free target of the object's colour. When every such target is
    occupied (e.g. a shuffle task, where goals start occupied), the robot moves an object that
    sits on a target of another colour out of the way, to a random free spot. A robot whose last
    action failed (e.g. its path was blocked by a waiting robot) makes a random move instead,
    which also gets robots that stand on targets out of the way.
    """
    base = env.unwrapped
    scene, cam = base.scene, base.camera
    spec = scene.robot
    ro = spec.object_radius
    match = match_targets(scene, tolerance=base.config.success_tol)
    claimed: set[int] = set()
    places: list[np.ndarray] = []
    robots = scene.robot_poses[:, :2]

    def is_free(p: np.ndarray, moving: int) -> bool:
        others = np.delete(scene.object_positions, moving, axis=0)
        if others.size and np.linalg.norm(others - p, axis=1).min() < 2 * ro + 0.02:
            return False
        if np.linalg.norm(robots - p, axis=1).min() < spec.radius + ro + 0.05:
            return False
        return all(np.linalg.norm(p - q) >= 2 * ro + 0.02 for q in places)

    def random_free_spot(moving: int) -> np.ndarray | None:
        for _ in range(300):
            p = rng.uniform(0.3, scene.arena_size - 0.3, 2)
            r, c = np.floor(p[::-1] / scene.cell_size).astype(int)
            h, w = scene.occupancy.shape
            if r < h and c < w and not scene.occupancy[max(r - 2, 0):r + 3,
                                                       max(c - 2, 0):c + 3].any():
                if is_free(p, moving) and np.linalg.norm(
                        scene.target_positions - p, axis=1).min() > 3 * ro:
                    return p
        return None

    actions = {}
    for i, agent in enumerate(env.agents):
        actions[agent] = wait_action()
        pos = robots[i]
        order = [int(k) for k in np.argsort(np.linalg.norm(scene.object_positions - pos, axis=1))
                 if int(k) not in claimed]
        move = None
        stuck = last_infos is not None and last_infos.get(agent, {}).get("action_status") in FAILED
        if stuck:  # random unsticking move with a random nearby object
            near = order[:4]
            if near:
                j = near[int(rng.integers(len(near)))]
                spot = random_free_spot(j)
                if spot is not None:
                    move = (j, spot)
        for j in order:  # direct moves
            if move is not None:
                break
            if match.object_target[j] >= 0:
                continue
            for t in np.flatnonzero(scene.target_colors == scene.object_colors[j]):
                if match.target_object[t] < 0 and is_free(scene.target_positions[t], j):
                    move = (j, scene.target_positions[t])
                    break
        for j in order:  # clear a blocker sitting on someone else's target
            if move is not None:
                break
            if match.object_target[j] >= 0:
                continue
            d = np.linalg.norm(scene.target_positions - scene.object_positions[j], axis=1)
            if d.min() < 2 * ro:
                spot = random_free_spot(j)
                if spot is not None:
                    move = (j, spot)
        if move is None:
            continue
        j, place = move
        claimed.add(j)
        places.append(np.asarray(place))
        actions[agent] = pick_place_action(cam.world_to_pixel(scene.object_positions[j]),
                                           cam.world_to_pixel(place))
    return actions


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="episode.gif", help="output .gif or .mp4")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--agents", type=int, default=3)
    ap.add_argument("--objects", type=int, default=8)
    ap.add_argument("--image-size", type=int, default=240)
    args = ap.parse_args()

    env = maner_env.parallel_env(n_agents=args.agents, n_objects=args.objects,
                                 image_size=args.image_size, render_mode="rgb_array")
    recorder = EpisodeRecorder(env, interval=1.0)  # a frame every simulated second
    observations, infos = env.reset(seed=args.seed)
    recorder.capture()
    print(f"task {env.unwrapped.scene.task}: {args.agents} robots, {args.objects} objects; "
          f"camera {infos['robot_0']['camera']}")
    rng = np.random.default_rng(args.seed)
    infos = None
    while env.agents:
        observations, rewards, terminations, truncations, infos = env.step(
            oracle_actions(env, rng, infos))
        statuses = [infos[a]["action_status"] for a in infos]
        print(f"step {env.unwrapped.episode_metrics()['steps']:3d}: placed "
              f"{env.unwrapped.placed}/{args.objects}  {statuses}")
    final = next(iter(infos.values()))
    print({k: final[k] for k in ("success", "placed", "n_targets", "distance_m",
                                 "completion_time_s", "collisions", "plan_failures", "steps")})
    path = recorder.save(args.out, fps=8)
    print(f"wrote {len(recorder.frames)} frames to {path}")


if __name__ == "__main__":
    main()
