"""Per-decision time breakdown of MANER (Algorithm 1) for 2/3/4 robots x 8/16/24 objects.

For every configuration the script runs the first ``--steps`` decisions of ``--seeds`` seeded
episodes (480 px images, the env's defaults otherwise) and prints the median seconds per
decision spent in perception (including the perceived scene and its distance maps), the
networks, k-means and σ (region-combination ranking and planner calls), "other" (object
selection, place-point validity and snapping), the total and the σ calls made, so the growth
of IT with objects and robots is visible. One torch thread (the paper's "1 CPU").

Networks: the shipped weights when present, else freshly initialised ``cpu``-preset networks
(same architecture, hence the same cost); ``--oracle`` uses the label functions instead.

Usage::

    python benchmarks/maner_policy.py                 # full grid, 3 seeds, 1 decision each
    python benchmarks/maner_policy.py --robots 2 3 --objects 8 --seeds 2 --steps 2
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import maner_env  # noqa: E402
from maner_agents.maner import build_network, preset  # noqa: E402
from maner_agents.maner.checkpoint import CheckpointNotFoundError  # noqa: E402
from maner_agents.maner.policy import ManerOraclePolicy, ManerPolicy  # noqa: E402

PARTS = ("perception", "networks", "kmeans", "sigma", "other", "total")


def _factory(oracle: bool):
    if oracle:
        return ManerOraclePolicy, "oracle (label functions)"
    try:
        ManerPolicy.from_pretrained()
        return (lambda: ManerPolicy.from_pretrained()), "shipped weights"
    except CheckpointNotFoundError:
        cfg = preset("cpu").net
        nets = {n: build_network(n, cfg, seed=i).eval()
                for i, n in enumerate(("pick", "feas", "qual"))}
        return (lambda: ManerPolicy(nets)), "fresh cpu-preset networks (no shipped weights)"


def run(robots: list[int], objects: list[int], seeds: int, steps: int, oracle: bool) -> None:
    make, label = _factory(oracle)
    print(f"MANER per-decision time (s, medians over {seeds} seeds x {steps} decisions); "
          f"networks: {label}; load: {os.getloadavg()[0]:.2f} (1-min load average)")
    head = f"{'robots':>6} {'objects':>7} " + " ".join(f"{p:>10}" for p in PARTS)
    print(head + f" {'σ calls':>8} {'n':>3}")
    for m in robots:
        for n in objects:
            rows: dict[str, list[float]] = {p: [] for p in PARTS}
            calls: list[int] = []
            for seed in range(seeds):
                env = maner_env.parallel_env(n_agents=m, n_objects=n)
                obs, infos = env.reset(seed=seed)
                pol = make()
                pol.reset(infos, seed=seed)
                for _ in range(steps):
                    if pol.requires_privileged_scene:
                        pol.set_scene(env.unwrapped.scene.copy())
                    actions = pol.act(obs)
                    d = pol.last_decision
                    t = dict(d.timings)
                    t["other"] = t["total"] - sum(t[p] for p in PARTS[:4])
                    for p in PARTS:
                        rows[p].append(t[p])
                    calls.append(d.plan_calls)
                    if not env.agents:
                        break
                    obs, *_ = env.step(actions)
                    if not env.agents:
                        break
            med = " ".join(f"{statistics.median(rows[p]):>10.3f}" for p in PARTS)
            print(f"{m:>6} {n:>7} {med} {statistics.median(calls):>8.1f} {len(calls):>3}",
                  flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[2, 3, 4])
    ap.add_argument("--objects", type=int, nargs="+", default=[8, 16, 24])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=1)
    ap.add_argument("--oracle", action="store_true", help="label functions instead of networks")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    np.seterr(all="ignore")
    t0 = time.perf_counter()
    run(args.robots, args.objects, args.seeds, args.steps, args.oracle)
    print(f"wall time {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
