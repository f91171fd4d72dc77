"""Benchmark of the classical baselines: success rate and per-decision (``act``) time.

Runs Classical (Random) and Classical (Greedy) closed-loop in ``maner_env.parallel_env`` on
generated scenes (paired seeds: both policies see the same scenes) and prints, per policy and
config, the success rate, mean placed fraction, mean macro-steps and completion time of the
episodes, how many ended with the policy stalled (``policy.failure_reason``: every robot waited
on an unsolved scene), and the median / p90 / max wall time of one ``policy.act`` call
(perception + σ checks + clearing). Wall times depend on the machine's load; the actions do
not (σ runs under a deterministic expansion budget).

Run ``python benchmarks/classical_baselines.py`` (``--episodes 5 --image-size 240`` for a quick run;
``--agents 3 --objects 12`` for paper-like sizes).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import maner_env
from maner_agents.registry import make


def run(policy: str, seed: int, env_kw: dict) -> tuple[dict, list[float]]:
    """One episode; returns the episode-end infos of the first agent and the act() times."""
    env = maner_env.parallel_env(**env_kw)
    obs, infos = env.reset(seed=seed)
    pol = make(policy)
    pol.reset(infos, seed=seed)
    times: list[float] = []
    info: dict = {}
    while env.agents:
        t0 = time.perf_counter()
        actions = pol.act(obs)
        times.append(time.perf_counter() - t0)
        obs, _, _, _, info = env.step(actions)
    return {**next(iter(info.values())), "stalled": bool(pol.failure_reason)}, times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--agents", type=int, default=2)
    ap.add_argument("--objects", type=int, default=8)
    ap.add_argument("--image-size", type=int, default=240)
    ap.add_argument("--policies", default="random,greedy")
    args = ap.parse_args()
    env_kw = {"n_agents": args.agents, "n_objects": args.objects, "image_size": args.image_size}
    print(f"config {env_kw}, {args.episodes} paired episodes from seed {args.seed}")
    print(f"{'policy':8s} {'SR':>5s} {'placed':>7s} {'steps':>6s} {'CT s':>7s} "
          f"{'stalled':>7s} {'act med ms':>10s} {'p90 ms':>7s} {'max ms':>7s}")
    for name in args.policies.split(","):
        succ, frac, steps, ct, times, stalled = [], [], [], [], [], 0
        for k in range(args.episodes):
            info, t = run(name, args.seed + k, env_kw)
            succ.append(info["success"])
            frac.append(info["placed"] / info["n_targets"])
            steps.append(info["steps"])
            stalled += int(info["stalled"])
            if info["success"]:
                ct.append(info["completion_time_s"])
            times.extend(t)
        ms = np.asarray(times) * 1000
        ct_s = f"{np.mean(ct):7.1f}" if ct else f"{'-':>7s}"
        print(f"{name:8s} {np.mean(succ):5.2f} {np.mean(frac):7.2f} {np.mean(steps):6.1f} "
              f"{ct_s} {stalled:7d} {np.median(ms):10.0f} {np.percentile(ms, 90):7.0f} "
              f"{ms.max():7.0f}")


if __name__ == "__main__":
    main()
