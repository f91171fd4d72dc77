"""Certified scenes: generation cost, witness replay success and paper IV-A statistics.

For every configuration (robots x objects) and seed the script resets the env twice on the
same seed: ``certified=False`` (today's scene, "before") and ``certified=True`` ("after", the
first draw that a witness solves, :mod:`maner_env.certify`), then replays the witness in the
certified env with the ``witness`` policy's logic and checks ``placed == n_targets``.

Printed per configuration and overall:

* witness replay success (target: 100 %), scenes drawn per certified scene, witness length;
* generation cost per scene: process CPU time (``time.process_time``, robust to a shared
  machine; wall time beside it) of the certified reset, and the same for the uncertified one,
  with the ratio (target: certified reset <= 1 s at 3 x 16);
* the witness's DT against both DT lower bounds (:mod:`maner_agents.bench.lower_bound`): no
  witness may beat the tour bound;
* IV-A statistics before / after: task shares (shuffle/sort/random), arena side, obstacles,
  occupancy (share of the arena covered by obstacles), free floor per object, mean object
  start -> target distance under the optimal same-colour assignment, mean nearest-neighbour
  distance between objects, share of objects already on a target at the start.

Every scene is written as one JSON line to ``--out`` (default ``/tmp/maner_scenes.jsonl``) as
it finishes, so a long run can be summarised while it goes (``--summarize``).

Usage::

    python benchmarks/scenes.py --agents 3 --objects 16 --seeds 10
    python benchmarks/scenes.py --agents 2 3 4 5 --objects 8 12 16 24 --seeds 13 --image-size 64
    python benchmarks/scenes.py --summarize --out /tmp/maner_scenes.jsonl
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS",
             "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS"):
    os.environ[_var] = "1"
os.environ.pop("MANER_CERTIFY_CACHE", None)  # time the certification, not the on-disk cache

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from collections import defaultdict  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from scipy.optimize import linear_sum_assignment  # noqa: E402


def scene_stats(scene: Any, tol: float) -> dict[str, Any]:
    """IV-A statistics of one scene (start and target layout, clutter)."""
    obj = np.asarray(scene.object_positions)
    tgt = np.asarray(scene.target_positions)
    oc = np.asarray(scene.object_colors)
    tc = np.asarray(scene.target_colors)
    dist = []
    for c in np.unique(tc):
        a, b = obj[oc == c], tgt[tc == c]
        d = np.linalg.norm(a[:, None] - b[None], axis=-1)
        r, k = linear_sum_assignment(d)
        dist.extend(d[r, k].tolist())
    nn = np.linalg.norm(obj[:, None] - obj[None], axis=-1)
    np.fill_diagonal(nn, np.inf)
    occ = float(np.asarray(scene.occupancy).mean())
    area = float(scene.arena_size) ** 2
    return {
        "task": scene.task,
        "arena_size": float(scene.arena_size),
        "n_obstacles": len(scene.obstacles),
        "occupancy": occ,
        "free_m2_per_object": area * (1 - occ) / max(scene.n_objects, 1),
        "start_target_m": float(np.mean(dist)) if dist else 0.0,
        "nearest_object_m": float(nn.min(axis=1).mean()) if len(obj) > 1 else 0.0,
        "on_target_share": float(np.mean(np.asarray(dist) <= tol)) if dist else 0.0,
    }


def run_one(m: int, n: int, seed: int, image_size: int) -> dict[str, Any]:
    import maner_env

    base = {"n_agents": m, "n_objects": n, "image_size": image_size}
    plain = maner_env.parallel_env(**base)
    t0c, t0w = time.process_time(), time.perf_counter()
    plain.reset(seed=seed)
    plain_cpu, plain_wall = time.process_time() - t0c, time.perf_counter() - t0w
    tol = plain.unwrapped.config.success_tol
    before = scene_stats(plain.unwrapped.scene, tol)
    env = maner_env.parallel_env(certified=True, **base)
    t0c, t0w = time.process_time(), time.perf_counter()
    try:
        env.reset(seed=seed)
    except RuntimeError as exc:
        return {"n_agents": m, "n_objects": n, "seed": seed, "error": str(exc)[:300],
                "before": before, "plain_cpu_s": plain_cpu}
    cert_cpu, cert_wall = time.process_time() - t0c, time.perf_counter() - t0w
    scene = env.unwrapped.scene
    witness = scene.witness
    after = scene_stats(scene, tol)
    from maner_agents.bench.lower_bound import dt_tour_bound

    bound = dt_tour_bound(scene, tol)
    k = 0
    info: dict[str, Any] = {}
    while env.agents:
        actions = witness.actions(k, env.possible_agents) if k < len(witness) else {}
        _, _, _, _, infos = env.step(actions)
        info = next(iter(infos.values()))
        k += 1
    return {
        "n_agents": m, "n_objects": n, "seed": seed, "before": before, "after": after,
        "plain_cpu_s": plain_cpu, "plain_wall_s": plain_wall,
        "certified_cpu_s": cert_cpu, "certified_wall_s": cert_wall,
        "scenes_drawn": witness.scenes_drawn, "trials": witness.trials,
        "witness_steps": len(witness), "witness_dt_m": witness.distance_m,
        "replay_success": bool(info.get("success")), "replay_placed": info.get("placed"),
        "replay_dt_m": info.get("distance_m"),
        "carry_bound_m": bound.carry, "tour_bound_m": bound.value,
    }


def _mean(xs: list[float]) -> float:
    return float(statistics.fmean(xs)) if xs else float("nan")


def summarize(rows: list[dict[str, Any]]) -> None:
    groups: dict[tuple[int, int], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        groups[(r["n_agents"], r["n_objects"])].append(r)
    print(f"{'config':>7} {'scenes':>6} {'replay':>7} {'drawn':>6} {'steps':>6} "
          f"{'cert cpu s':>10} {'median':>7} {'plain cpu s':>11} {'ratio':>6} {'errors':>6}")
    for key in sorted(groups) + [None]:
        rs = rows if key is None else groups[key]
        ok = [r for r in rs if "error" not in r]
        label = "all" if key is None else f"{key[0]}x{key[1]}"
        cert = [r["certified_cpu_s"] for r in ok]
        plain = [r["plain_cpu_s"] for r in ok]
        replay = 100.0 * _mean([float(r["replay_success"]) for r in ok])
        drawn = _mean([r["scenes_drawn"] for r in ok])
        print(f"{label:>7} {len(rs):>6} {replay:>6.1f}% {drawn:>6.2f}"
              f" {_mean([r['witness_steps'] for r in ok]):>6.1f} {_mean(cert):>10.2f}"
              f" {statistics.median(cert) if cert else float('nan'):>7.2f} {_mean(plain):>11.3f}"
              f" {_mean(cert) / max(_mean(plain), 1e-9):>6.0f} {len(rs) - len(ok):>6}")
    ok = [r for r in rows if "error" not in r]
    print("\nIV-A statistics, before (certified=False) / after (certified=True), "
          f"{len(ok)} scenes:")
    for phase in ("before", "after"):
        tasks = [r[phase]["task"] for r in ok]
        shares = {t: 100.0 * tasks.count(t) / max(len(tasks), 1)
                  for t in ("shuffle", "sort", "random")}
        line = " ".join(f"{t} {v:.0f}%" for t, v in shares.items())
        vals = {k: _mean([r[phase][k] for r in ok]) for k in (
            "arena_size", "n_obstacles", "occupancy", "free_m2_per_object", "start_target_m",
            "nearest_object_m", "on_target_share")}
        print(f"  {phase:>6}: {line} | arena {vals['arena_size']:.2f} m, obstacles "
              f"{vals['n_obstacles']:.1f}, occupancy {100 * vals['occupancy']:.1f}%, free floor "
              f"{vals['free_m2_per_object']:.2f} m2/object, start->target "
              f"{vals['start_target_m']:.2f} m, nearest object {vals['nearest_object_m']:.2f} m, "
              f"on target at start {100 * vals['on_target_share']:.1f}%")
    dts = [(r["witness_dt_m"], r["replay_dt_m"]) for r in ok if r.get("replay_dt_m") is not None]
    if dts:
        same = sum(abs(a - b) < 1e-9 for a, b in dts)
        print(f"\nwitness DT recorded at generation == DT of the replay in the real env: "
              f"{same}/{len(dts)}")
    bounded = [r for r in ok if r.get("tour_bound_m") and r.get("replay_dt_m") is not None]
    if bounded:
        holds = sum(r["replay_dt_m"] >= r["tour_bound_m"] for r in bounded)
        ratio = _mean([r["replay_dt_m"] / r["tour_bound_m"] for r in bounded])
        carry = _mean([r["replay_dt_m"] / r["carry_bound_m"] for r in bounded])
        print(f"witness DT >= tour bound: {holds}/{len(bounded)}; witness DT / tour bound "
              f"{ratio:.2f}, / carry bound {carry:.2f} (means)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--agents", type=int, nargs="+", default=[3])
    ap.add_argument("--objects", type=int, nargs="+", default=[16])
    ap.add_argument("--seeds", type=int, default=10, help="seeds per configuration")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--image-size", type=int, default=64)
    ap.add_argument("--out", default="/tmp/maner_scenes.jsonl")
    ap.add_argument("--summarize", action="store_true", help="only summarise --out")
    args = ap.parse_args()
    if not args.summarize:
        with open(args.out, "w") as fh:
            for m in args.agents:
                for n in args.objects:
                    for seed in range(args.first_seed, args.first_seed + args.seeds):
                        row = run_one(m, n, seed, args.image_size)
                        fh.write(json.dumps(row) + "\n")
                        fh.flush()
                        print(f"{m}x{n} seed {seed}: replay {row.get('replay_success')} "
                              f"drawn {row.get('scenes_drawn')} cpu "
                              f"{row.get('certified_cpu_s', float('nan')):.2f} s", flush=True)
    with open(args.out) as fh:
        rows = [json.loads(line) for line in fh if line.strip()]
    summarize(rows)


if __name__ == "__main__":
    main()
