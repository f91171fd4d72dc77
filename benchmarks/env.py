"""Environment speed: reset, rendering and macro-step (σ + physics) timings.

Prints, for the default 480 x 480 images (paper IV-A):

* reset ms (scene generation + renderer + first observations),
* render ms of the current image ``Z_t`` (every step) and of the target image ``Z_T``. ``Z_T`` is
  rendered once per episode, in the :class:`~maner_env.render.SceneRenderer` constructor, and
  ``renderer.target()`` only returns that cached array, so timing ``target()`` would measure
  nothing: the script times the constructor (static floor+obstacle layer, supersampled, plus
  the target discs), an upper bound on rendering ``Z_T`` from scratch, and sums that with
  ``Z_t`` for the "both renders" figure,
* macro-step ms (whole ``env.step``; and its σ and physics parts) for 2/3/4 robots x 8/16/24
  objects, driven by a privileged scripted policy that gives every robot a valid pick-place
  (nearest free object to a free same-colour target, else to a free random spot).

Targets on one core: reset <= 20 ms, both renders <= 1 ms, macro-step median <= 50 ms for
3 robots / 16 objects. Timings are medians over the samples of the process's CPU time
(``time.process_time``: on a shared machine wall-clock time also counts other processes; the
wall-clock step median is printed beside it). BLAS/OpenMP pools are pinned to one thread
(``OMP_NUM_THREADS`` etc. are set before numpy is imported, OpenCV via ``cv2.setNumThreads``):
without that, reset timings on a 2-core machine depend on the pool size.

Usage: ``python benchmarks/env.py [--episodes 4] [--steps 6] [--image-size 480] [--quick]``
"""

from __future__ import annotations

import os

# Pin BLAS/OpenMP pools to one thread *before* numpy (and anything importing it) is loaded.
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS",
             "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from collections import defaultdict  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

import maner_env  # noqa: E402
import maner_env.parallel as par  # noqa: E402
import maner_env.planning as planning  # noqa: E402
from maner_env.actions import pick_place_action, wait_action  # noqa: E402
from maner_env.matching import match_targets  # noqa: E402
from maner_env.render import SceneRenderer  # noqa: E402

cv2.setNumThreads(1)


def scripted_actions(env, rng: np.random.Generator) -> dict:
    """Privileged scripted policy: a valid pick-place for every robot (benchmark only)."""
    base = env.unwrapped
    scene, cam = base.scene, base.camera
    ro = scene.robot.object_radius
    match = match_targets(scene, tolerance=base.config.success_tol)
    used_obj: set[int] = set()
    used_pts: list[np.ndarray] = []
    actions = {}

    def free(p: np.ndarray, j: int) -> bool:
        d = np.linalg.norm(np.delete(scene.object_positions, j, axis=0) - p, axis=1)
        ok = d.size == 0 or d.min() >= 2 * ro + 0.02
        return ok and all(np.linalg.norm(p - q) >= 2 * ro + 0.02 for q in used_pts)

    for i, agent in enumerate(env.agents):
        actions[agent] = wait_action()
        pos = scene.robot_poses[i, :2]
        for j in np.argsort(np.linalg.norm(scene.object_positions - pos, axis=1)):
            j = int(j)
            if match.object_target[j] >= 0 or j in used_obj:
                continue
            place = None
            for t in np.flatnonzero(scene.target_colors == scene.object_colors[j]):
                if match.target_object[t] < 0 and free(scene.target_positions[t], j):
                    place = scene.target_positions[t]
                    break
            for _ in range(200):
                if place is not None:
                    break
                p = rng.uniform(0.3, scene.arena_size - 0.3, 2)
                cell = np.floor(p / scene.cell_size).astype(int)
                if not scene.occupancy[min(cell[1], scene.occupancy.shape[0] - 1),
                                       min(cell[0], scene.occupancy.shape[1] - 1)] and free(p, j):
                    place = p
            if place is None:
                continue
            used_obj.add(j)
            used_pts.append(np.asarray(place))
            actions[agent] = pick_place_action(cam.world_to_pixel(scene.object_positions[j]),
                                               cam.world_to_pixel(place))
            break
    return actions


def median_ms(samples: list[float]) -> float:
    return 1e3 * statistics.median(samples) if samples else float("nan")


def p90_ms(samples: list[float]) -> float:
    return 1e3 * float(np.percentile(samples, 90)) if samples else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--image-size", type=int, default=480)
    ap.add_argument("--quick", action="store_true", help="only 3 robots x 16 objects")
    ap.add_argument("--resets", type=int, default=20, help="reset/render samples (seeds)")
    args = ap.parse_args()
    if args.resets < 1 or args.episodes < 1 or args.steps < 1:
        ap.error("--resets, --episodes and --steps must be >= 1")

    print(f"# maner_env speed benchmark (image {args.image_size}, "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)")
    # ---------------------------------------------------------------- reset / render
    env = maner_env.parallel_env(n_agents=3, n_objects=16, image_size=args.image_size)
    env.reset(seed=0)
    resets, cur, tgt, obs = [], [], [], []
    for seed in range(1, 1 + args.resets):
        t0 = time.process_time()
        env.reset(seed=seed)
        resets.append(time.process_time() - t0)
        base = env.unwrapped
        for _ in range(5):  # CPU time, like reset (wall time counts other processes too)
            t0 = time.process_time()
            base.renderer.current(base.scene)
            t1 = time.process_time()
            # Z_T from scratch: a new renderer draws the static layer and the target discs
            # (renderer.target() itself only returns the cached array).
            SceneRenderer(base.scene, base.camera)
            t2 = time.process_time()
            base._observations()
            t3 = time.process_time()
            cur.append(t1 - t0)
            tgt.append(t2 - t1)
            obs.append(t3 - t2)
    print(f"reset                 median {median_ms(resets):7.2f} ms  p90 {p90_ms(resets):7.2f} ms"
          "   (target <= 20)")
    print(f"render current Z_t    median {median_ms(cur):7.3f} ms   (every step)")
    print(f"render target Z_T     median {median_ms(tgt):7.3f} ms   (uncached: SceneRenderer "
          "build = static layer + target discs; once per episode)")
    print(f"both renders          median {median_ms(cur) + median_ms(tgt):7.3f} ms"
          "   (Z_t + uncached Z_T; target <= 1)")
    print(f"observations (3 agents, copies) median {median_ms(obs):7.3f} ms")

    # ---------------------------------------------------------------- macro-steps
    timings: dict[str, list[float]] = defaultdict(list)
    real_plan = planning.plan
    real_execute = par.PhysicsWorld.execute

    def timed_plan(*a, **k):
        t0 = time.process_time()
        try:
            return real_plan(*a, **k)
        finally:
            timings["plan"].append(time.process_time() - t0)

    def timed_execute(self, *a, **k):
        t0 = time.process_time()
        try:
            return real_execute(self, *a, **k)
        finally:
            timings["physics"].append(time.process_time() - t0)

    planning.plan = timed_plan
    par.PhysicsWorld.execute = timed_execute
    combos = [(3, 16)] if args.quick else [(m, n) for m in (2, 3, 4) for n in (8, 16, 24)]
    print()
    print("per executed macro-step, CPU ms (medians; p90 of the whole step; wall-clock median):")
    print("robots objects | step median  p90 |  sigma | physics | env rest |   wall | sim s/step "
          "| statuses")
    try:
        for m, n in combos:
            env = maner_env.parallel_env(n_agents=m, n_objects=n, image_size=args.image_size,
                                         task="random")
            rng = np.random.default_rng(0)
            steps: list[float] = []
            walls: list[float] = []
            sim: list[float] = []
            sig: list[float] = []
            phy: list[float] = []
            statuses: dict[str, int] = defaultdict(int)
            for ep in range(args.episodes):
                env.reset(seed=1000 + ep)
                for _ in range(args.steps):
                    if not env.agents:
                        break
                    actions = scripted_actions(env, rng)
                    timings.clear()
                    t0, c0 = time.perf_counter(), time.process_time()
                    _, _, _, _, infos = env.step(actions)
                    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
                    for info in infos.values():
                        statuses[info["action_status"]] += 1
                    if any(i["step_duration_s"] > 0 for i in infos.values()):
                        steps.append(cpu)
                        walls.append(dt)
                        sim.append(next(iter(infos.values()))["step_duration_s"])
                        sig.append(sum(timings["plan"]))
                        phy.append(sum(timings["physics"]))
            st = ", ".join(f"{k} {v}" for k, v in sorted(statuses.items()))
            rest = [a - b - c for a, b, c in zip(steps, sig, phy, strict=True)]
            print(f"{m:6d} {n:7d} | {median_ms(steps):7.1f} {p90_ms(steps):6.1f} | "
                  f"{median_ms(sig):6.1f} | {median_ms(phy):7.1f} | {median_ms(rest):8.1f} | "
                  f"{median_ms(walls):6.1f} | "
                  f"{statistics.median(sim) if sim else float('nan'):10.1f} | {st}")
    finally:
        planning.plan = real_plan
        par.PhysicsWorld.execute = real_execute
    print("\n(targets: macro-step median <= 50 ms for 3 robots / 16 objects)")


if __name__ == "__main__":
    main()
