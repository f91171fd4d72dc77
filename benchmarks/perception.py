"""Benchmark of the classical perception on randomized rendered scenes.

Draws scenes with :func:`maner_env.generator.generate_scene` (all tasks, 8-24 objects, 2-4
robots), renders ``Z_t`` and ``Z_T`` with :class:`maner_env.render.SceneRenderer`, runs
:func:`maner_agents.perception.perceive` / :func:`~maner_agents.perception.perceive_target` and
compares with the ground truth:

* object recall / precision by colour: an estimate matches a true object of the *same colour*
  within one object radius (one-to-one, Hungarian on distance);
* centroid error of matched objects in pixels (median, p99);
* robot identification accuracy (ring colour found, within half a robot radius of the truth)
  and the median heading error;
* milliseconds per 480x480 image (OpenCV on one thread).

Rows: default settings (current and target images), a ``contact`` row where objects are pushed
against each other, against obstacles and against robots (as happens mid-episode), and each
image-side noise knob at a few levels (see :class:`maner_env.render.ImageNoise`).

Run ``python benchmarks/perception.py`` (``--n 100`` for a quick run).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.ndimage import distance_transform_edt
from scipy.optimize import linear_sum_assignment

from maner_agents.perception import SceneEstimate, perceive, perceive_target
from maner_env.camera import Camera
from maner_env.config import EnvConfig
from maner_env.generator import generate_scene
from maner_env.palette import COLOR_NAMES
from maner_env.render import ImageNoise, SceneRenderer, apply_image_noise
from maner_env.scene import Scene


@dataclass
class Tally:
    """Accumulated match statistics over many images."""

    tp: np.ndarray = field(default_factory=lambda: np.zeros(3, np.int64))
    n_true: np.ndarray = field(default_factory=lambda: np.zeros(3, np.int64))
    n_est: np.ndarray = field(default_factory=lambda: np.zeros(3, np.int64))
    errors_px: list[float] = field(default_factory=list)
    robots_ok: int = 0
    robots_total: int = 0
    heading_err: list[float] = field(default_factory=list)
    ms: list[float] = field(default_factory=list)
    cpu_ms: list[float] = field(default_factory=list)
    obstacle_iou: list[float] = field(default_factory=list)
    images: int = 0

    def add_objects(self, est: SceneEstimate, pos: np.ndarray, cols: np.ndarray,
                    cam: Camera, tol_m: float) -> None:
        for c in range(3):
            t = pos[cols == c]
            e = est.object_positions[est.object_colors == c]
            self.n_true[c] += len(t)
            self.n_est[c] += len(e)
            if len(t) == 0 or len(e) == 0:
                continue
            d = np.linalg.norm(t[:, None] - e[None], axis=2)
            ri, ci = linear_sum_assignment(d)
            ok = d[ri, ci] <= tol_m
            self.tp[c] += int(ok.sum())
            tp_px = cam.world_to_pixel(t[ri[ok]])
            ep_px = cam.world_to_pixel(e[ci[ok]])
            self.errors_px.extend(np.linalg.norm(tp_px - ep_px, axis=1).tolist())

    def add_robots(self, est: SceneEstimate, poses: np.ndarray, tol_m: float) -> None:
        for i, p in enumerate(poses):
            self.robots_total += 1
            if i < est.n_robots and est.robot_found[i] and np.hypot(
                *(est.robot_positions[i] - p[:2])
            ) <= tol_m:
                self.robots_ok += 1
                if np.isfinite(est.robot_headings[i]):
                    dh = np.angle(np.exp(1j * (est.robot_headings[i] - p[2])))
                    self.heading_err.append(abs(float(dh)))

    def row(self, name: str) -> str:
        rec = self.tp / np.maximum(self.n_true, 1)
        prec = self.tp / np.maximum(self.n_est, 1)
        tot_r = self.tp.sum() / max(self.n_true.sum(), 1)
        tot_p = self.tp.sum() / max(self.n_est.sum(), 1)
        err = np.asarray(self.errors_px) if self.errors_px else np.array([np.nan])
        rob = self.robots_ok / self.robots_total if self.robots_total else float("nan")
        head = np.degrees(np.median(self.heading_err)) if self.heading_err else float("nan")
        per = " ".join(f"{100 * r:6.2f}/{100 * p:6.2f}" for r, p in zip(rec, prec, strict=True))
        iou = np.median(self.obstacle_iou) if self.obstacle_iou else float("nan")
        return (f"{name:<16} {self.images:5d} {100 * tot_r:7.2f} {100 * tot_p:7.2f}  {per}  "
                f"{np.median(err):5.2f} {np.percentile(err, 99):5.2f}  "
                f"{100 * rob:7.2f} {head:5.1f}  {iou:6.3f}  "
                f"{np.median(self.ms):5.2f} {np.median(self.cpu_ms):5.2f} "
                f"{np.percentile(self.cpu_ms, 99):6.2f}")


HEADER = (f"{'setting':<16} {'imgs':>5} {'recall':>7} {'prec':>7}  "
          + " ".join(f"{n + ' R/P':>13}" for n in COLOR_NAMES)
          + f"  {'med':>5} {'p99':>5}  {'robotID':>7} {'hdg°':>5}  {'obsIoU':>6}  "
          + f"{'ms':>5} {'cpu':>5} {'cpu99':>6}")


def obstacle_truth(scene: Scene, cam: Camera, k: int = 8) -> np.ndarray:
    """Pixels at least half covered by an obstacle polygon (bool ``(S, S)``).

    Rasterised at ``k`` times the resolution (pixel-centre rule) and area-averaged.
    """
    big = np.zeros((cam.image_size * k, cam.image_size * k), np.uint8)
    for ob in scene.obstacles:
        for part in ob.parts:
            uv = cam.world_to_pixel(np.asarray(part, float)) * k - 0.5
            cv2.fillPoly(big, [np.rint(uv * 16).astype(np.int32)], 255, cv2.LINE_8, 4)
    small = cv2.resize(big, (cam.image_size, cam.image_size), interpolation=cv2.INTER_AREA)
    return small >= 128


def draw_config(rng: np.random.Generator) -> EnvConfig:
    """A random benchmark config: 2-4 robots, 8-24 objects, mixed tasks."""
    return EnvConfig(n_agents=int(rng.integers(2, 5)), n_objects=int(rng.integers(8, 25)),
                     task="mixed")


def push_into_contact(scene: Scene, rng: np.random.Generator) -> Scene:
    """Move objects against another object, an obstacle or a robot (episode-like states).

    Every object in turn (random order) is moved towards its nearest object (1/2 of the
    objects), its nearest robot (1/4) or in a random direction (1/4) until it touches (within
    0.5 mm) another object or a robot body, or comes within about a cell of an obstacle (the
    occupancy grid's distance transform), keeping all discs non-overlapping; objects that
    reach the arena border first stay where they stopped.
    """
    s = scene.copy()
    r = s.robot.object_radius
    rr = s.robot.radius
    cs = s.cell_size
    clearance = distance_transform_edt(~s.occupancy) * cs  # cell centre -> blocked centre
    steps = np.arange(0.0005, 2.0, 0.0005)
    for i in rng.permutation(s.n_objects):
        start = s.object_positions[i].copy()
        others = np.delete(s.object_positions, i, axis=0)
        u = rng.random()
        if u < 0.5 and len(others):
            d = others[np.argmin(np.linalg.norm(others - start, axis=1))] - start
        elif u < 0.75:
            d = s.robot_poses[np.argmin(np.linalg.norm(s.robot_poses[:, :2] - start, axis=1)),
                              :2] - start
        else:
            ang = rng.uniform(0, 2 * np.pi)
            d = np.array([np.cos(ang), np.sin(ang)])
        d = d / max(float(np.linalg.norm(d)), 1e-12)
        p = start + steps[:, None] * d
        bad = np.any(p < r, axis=1) | np.any(p > s.arena_size - r, axis=1)
        if len(others):
            bad |= np.linalg.norm(p[:, None] - others[None], axis=2).min(1) < 2 * r + 1e-4
        bad |= (np.linalg.norm(p[:, None] - s.robot_poses[None, :, :2], axis=2).min(1)
                < rr + r + 1e-4)
        cell = np.clip(np.floor(p / cs).astype(int), 0, np.array(s.occupancy.shape[::-1]) - 1)
        bad |= clearance[cell[:, 1], cell[:, 0]] < r + cs
        first = int(np.argmax(bad)) if bad.any() else len(steps)
        if first > 0:
            s.object_positions[i] = p[first - 1]
    return s


def run(n: int, n_noise: int, seed: int) -> None:
    cv2.setNumThreads(1)
    rng = np.random.default_rng(seed)
    scenes: list[tuple[Scene, Camera, SceneRenderer, np.ndarray]] = []
    t0 = time.perf_counter()
    build_ms, render_ms = [], []
    for _ in range(n):
        cfg = draw_config(rng)
        sc = generate_scene(cfg, rng)
        cam = Camera.for_arena(sc.arena_size, cfg.image_size)
        c = time.process_time()
        ren = SceneRenderer(sc, cam)
        build_ms.append(1000 * (time.process_time() - c))
        reps = 20
        c = time.process_time()
        for _ in range(reps):
            ren.current(sc)
            ren.target()
        render_ms.append(1000 * (time.process_time() - c) / reps)
        scenes.append((sc, cam, ren, obstacle_truth(sc, cam)))
    print(f"generated and cached {n} scenes in {time.perf_counter() - t0:.1f} s")
    print(f"renderer (CPU time, 480x480): SceneRenderer build median {np.median(build_ms):.2f} ms;"
          f" current() + target() median {np.median(render_ms):.3f} ms,"
          f" p99 {np.percentile(render_ms, 99):.3f} ms")
    crng = np.random.default_rng(seed + 1)
    touch = [0, 0, 0]
    total = 0
    for sc, *_ in scenes[:n_noise]:
        s2 = push_into_contact(sc, crng)
        p = s2.object_positions
        d = np.linalg.norm(p[:, None] - p[None], axis=2)
        np.fill_diagonal(d, np.inf)
        touch[0] += int((d.min(1) < 2 * s2.robot.object_radius + 2e-3).sum())
        dr = np.linalg.norm(p[:, None] - s2.robot_poses[None, :, :2], axis=2).min(1)
        touch[1] += int((dr < s2.robot.radius + s2.robot.object_radius + 2e-3).sum())
        total += len(p)
    print(f"contact rows: {100 * touch[0] / total:.0f} % of objects touch another object, "
          f"{100 * touch[1] / total:.0f} % touch a robot (the rest stopped at an obstacle or "
          "the border)")
    print(HEADER)

    def evaluate(name: str, subset, noise: ImageNoise | None, contact: bool = False,
                 target: bool = False) -> None:
        tally = Tally()
        nrng = np.random.default_rng(seed + 1)
        for sc, cam, ren, truth in subset:
            if contact:
                sc = push_into_contact(sc, nrng)
            img = ren.target() if target else ren.current(sc)
            if noise is not None and noise.active:
                img = apply_image_noise(img, noise, nrng)
            t, c = time.perf_counter(), time.process_time()
            if target:
                est = perceive_target(img, cam, robot=sc.robot)
            else:
                est = perceive(img, cam, n_robots=sc.n_robots, robot=sc.robot)
            tally.ms.append(1000 * (time.perf_counter() - t))
            tally.cpu_ms.append(1000 * (time.process_time() - c))
            tally.images += 1
            union = (truth | est.obstacle_mask).sum()
            if union:
                tally.obstacle_iou.append(float((truth & est.obstacle_mask).sum() / union))
            tol = sc.robot.object_radius
            if target:
                tally.add_objects(est, sc.target_positions, sc.target_colors, cam, tol)
            else:
                tally.add_objects(est, sc.object_positions, sc.object_colors, cam, tol)
                tally.add_robots(est, sc.robot_poses, sc.robot.radius / 2)
        print(tally.row(name), flush=True)

    evaluate("default Z_t", scenes, None)
    evaluate("default Z_T", scenes, None, target=True)
    sub = scenes[:n_noise]
    evaluate("contact Z_t", sub, None, contact=True)
    for std in (2.0, 5.0, 10.0, 20.0, 40.0, 60.0):
        evaluate(f"noise {std:g}", sub, ImageNoise(noise_std=std))
    for b in (0.5, 1.0, 1.5, 2.5, 4.0, 6.0):
        evaluate(f"blur {b:g}", sub, ImageNoise(blur=b))
    for a in (0.1, 0.2, 0.4, 0.7, 1.0):
        evaluate(f"lighting {a:g}", sub, ImageNoise(lighting=a))
    evaluate("all 5/1/0.2", sub, ImageNoise(noise_std=5.0, blur=1.0, lighting=0.2))
    evaluate("contact+all", sub, ImageNoise(noise_std=5.0, blur=1.0, lighting=0.2),
             contact=True)
    evaluate("stress 20/2.5/.7", sub, ImageNoise(noise_std=20.0, blur=2.5, lighting=0.7))
    evaluate("contact+stress", sub, ImageNoise(noise_std=20.0, blur=2.5, lighting=0.7),
             contact=True)
    print("recall/prec in %, per colour R/P (same colour, within one object radius);"
          " med/p99 = centroid error in px;\nrobotID in % (right ring, within half a robot"
          " radius); hdg = median heading error in degrees;\nobsIoU = median IoU of the"
          " obstacle mask with the pixels >= 50 % covered by obstacle polygons;\nms = median wall"
          " time per image, cpu/cpu99 = median/p99 process CPU time per image (1 OpenCV"
          " thread).")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=1000, help="scenes at default settings")
    ap.add_argument("--n-noise", type=int, default=None,
                    help="scenes per noise/contact row (default min(n, 200))")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.n < 1:
        raise ValueError(f"--n must be >= 1, got {args.n}")
    run(args.n, args.n_noise if args.n_noise is not None else min(args.n, 200), args.seed)


if __name__ == "__main__":
    main()
