"""MANER's inference time (IT): growth with objects and robots (paper Fig. 3), the 3 x 16 target
and the per-decision breakdown, on one thread.

IT is what the harness records (``maner bench``'s ``inference_time_s``): the process CPU time
of ``policy.reset`` plus every ``policy.act`` of an episode, with torch and the BLAS/OpenMP pools
on one thread (the paper's "1 CPU"). Each configuration runs ``--episodes`` full seeded episodes
(certified scenes, as the bench suites; ``--uncertified`` for the plain generator).

Printed:

1. **Fig. 3, objects**: IT per episode for objects 8 -> 32 with the robots fixed (3), and
   **Fig. 3, robots**: for robots 2 -> 6 with the objects fixed (16). Per configuration: the
   median IT over the solved episodes (the paper computes IT on successful rearrangements
   only) and over all episodes, decisions per episode, CPU ms per decision and the success
   rate. Then the growth exponent ``b`` of ``IT ~ n^b`` (least squares of log IT on log n,
   medians of the solved episodes) against the targets: ``b <= 1.2`` in objects, ``<= 1.5`` in
   robots (the paper: "almost linear"). The env caps scenes at 32 objects and 6 robots
   (``maner_env.config.MAX_OBJECTS``, ``MAX_AGENTS``: one ID colour per robot), so the paper's
   48 objects and 8 robots cannot be run.
2. **Target**: IT per 3 x 16 episode (median of solved episodes) against 1 s.
3. **Breakdown** at 3 x 16: CPU ms per decision in perception (Z_t, the perceived scene, its
   planning geometry), the networks (input encoding and the three networks), k-means, σ (region
   combinations and planner calls) and the rest (object selection, place-point validity,
   snapping), measured around those steps with the thread CPU clock; then the network
   samples per decision (Φ_pick, Φ_feas, Φ_qual inputs evaluated).

Networks: the shipped weights when present, else freshly initialised ``cpu``-preset networks
(same architecture, hence the same cost); ``--oracle`` uses the label functions instead.

Usage::

    python benchmarks/maner_policy.py --quick     # a few minutes: 2 episodes, 3 sizes a sweep
    python benchmarks/maner_policy.py             # 5 episodes, objects 8/16/24/32, robots 2..6
    python benchmarks/maner_policy.py --episodes 10 --objects 8 16 --robots 2 3
    python benchmarks/maner_policy.py --weights runs/recipe-0/weights   # other weights
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import maner_env  # noqa: E402
from maner_agents.maner import build_network, preset  # noqa: E402
from maner_agents.maner.checkpoint import CheckpointNotFoundError  # noqa: E402
from maner_agents.maner.policy import ManerOraclePolicy, ManerPolicy  # noqa: E402

PARTS: tuple[str, ...] = ("perception", "networks", "kmeans", "sigma", "other")

#: Targets of issue 12 (item 3).
TARGET_IT_S = 1.0
TARGET_EXPONENT = {"objects": 1.2, "robots": 1.5}


def _factory(oracle: bool, weights: str | None = None
             ) -> tuple[Callable[[], ManerPolicy], str]:
    if oracle:
        return ManerOraclePolicy, "oracle (label functions)"
    if weights is not None:
        ManerPolicy.from_pretrained(weights)  # fails here, naming the folder
        return (lambda: ManerPolicy.from_pretrained(weights)), f"weights {weights}"
    try:
        ManerPolicy.from_pretrained()
        return (lambda: ManerPolicy.from_pretrained()), "shipped weights"
    except CheckpointNotFoundError:
        cfg = preset("cpu").net
        nets = {n: build_network(n, cfg, seed=i).eval()
                for i, n in enumerate(("pick", "feas", "qual"))}
        return (lambda: ManerPolicy(nets)), "fresh cpu-preset networks (no shipped weights)"


@dataclass
class Episode:
    """One episode's IT (CPU s), decisions, success and per-part CPU seconds."""

    it: float
    decisions: int
    solved: bool
    parts: dict[str, float] = field(default_factory=dict)
    samples: dict[str, int] = field(default_factory=dict)


class _PartClock:
    """Thread CPU time spent inside some methods of a policy (wrapped on the instance)."""

    def __init__(self, policy: Any) -> None:
        self.spent: dict[str, float] = dict.fromkeys(PARTS, 0.0)
        self._wrap(policy, "_perceive", "perception")
        # pick, feas and qual: the policy asks for Φ_feas / Φ_qual one by one where it needs
        # them (``place`` calls both, through these wrappers when it is used).
        for name in ("pick", "feas", "qual"):
            self._wrap(policy._source, name, "networks")
        self._wrap(policy, "_choose", "sigma")
        self.samples: dict[str, int] = {"pick": 0, "feas": 0, "qual": 0}
        run = getattr(policy._source, "_run", None)  # networks only (not the label functions)
        if run is not None:
            def counted(name: str, imgs: Any, maps: Any) -> Any:
                self.samples[name] += len(maps)
                return run(name, imgs, maps)

            policy._source._run = counted

    def _wrap(self, obj: Any, name: str, part: str) -> None:
        inner = getattr(obj, name)

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = time.thread_time()
            try:
                return inner(*args, **kwargs)
            finally:
                self.spent[part] += time.thread_time() - t0

        setattr(obj, name, timed)


def _kmeans_clock(spent: dict[str, float]) -> Callable[[], None]:
    """Count scikit-learn's ``KMeans.fit_predict`` CPU time into ``spent['kmeans']``; returns
    the function that restores it."""
    from sklearn.cluster import KMeans

    inner = KMeans.fit_predict

    def timed(self: Any, *args: Any, **kwargs: Any) -> Any:
        t0 = time.thread_time()
        try:
            return inner(self, *args, **kwargs)
        finally:
            spent["kmeans"] += time.thread_time() - t0

    KMeans.fit_predict = timed  # type: ignore[method-assign]

    def restore() -> None:
        KMeans.fit_predict = inner  # type: ignore[method-assign]

    return restore


def run_episode(make: Callable[[], ManerPolicy], m: int, n: int, seed: int,
                env_kwargs: dict[str, Any]) -> Episode:
    """One full episode; IT = process CPU time of ``reset`` + every ``act`` (the harness's)."""
    from maner_env.matching import placed_count

    env = maner_env.parallel_env(n_agents=m, n_objects=n, **env_kwargs)
    obs, infos = env.reset(seed=seed)
    policy = make()
    clock = _PartClock(policy)
    restore = _kmeans_clock(clock.spent)
    try:
        t0 = time.process_time()
        policy.reset(infos, seed=seed)
        it = time.process_time() - t0
        decisions, act_cpu = 0, 0.0
        while env.agents:
            if policy.requires_privileged_scene:
                policy.set_scene(env.unwrapped.scene.copy())
            t0, t1 = time.process_time(), time.thread_time()
            actions = policy.act(obs)
            it += time.process_time() - t0
            act_cpu += time.thread_time() - t1
            decisions += 1
            obs, _r, terms, truncs, _i = env.step(actions)
            if (terms and all(terms.values())) or (truncs and all(truncs.values())):
                break
    finally:
        restore()
    scene = env.unwrapped.scene
    solved = placed_count(scene, env.unwrapped.config.success_tol) == len(scene.target_positions)
    parts = dict(clock.spent)
    parts["other"] = max(act_cpu - sum(parts[p] for p in PARTS[:4]), 0.0)
    return Episode(it, decisions, bool(solved), parts, dict(clock.samples))


@dataclass
class Row:
    """The episodes of one configuration."""

    m: int
    n: int
    episodes: list[Episode]

    @property
    def solved(self) -> list[Episode]:
        return [e for e in self.episodes if e.solved]

    def it(self, solved_only: bool = True) -> float:
        eps = self.solved if solved_only else self.episodes
        return statistics.median(e.it for e in eps) if eps else math.nan

    def ms_per_decision(self) -> float:
        d = sum(e.decisions for e in self.episodes)
        return 1000 * sum(e.it for e in self.episodes) / d if d else math.nan


def growth_exponent(sizes: Sequence[float], its: Sequence[float]) -> float:
    """Least-squares slope of ``log IT`` on ``log n`` (NaN with fewer than 2 finite points)."""
    pts = [(math.log(s), math.log(v)) for s, v in zip(sizes, its, strict=True)
           if v > 0 and math.isfinite(v)]
    if len(pts) < 2:
        return math.nan
    x, y = np.array(pts).T
    return float(np.polyfit(x, y, 1)[0])


def _print_sweep(title: str, axis: str, rows: list[Row]) -> float:
    print(f"\n{title}")
    print(f"{'robots':>6} {'objects':>7} {'IT solved s':>11} {'IT all s':>9} {'decisions':>9} "
          f"{'ms/dec':>7} {'SR':>7}")
    for r in rows:
        dec = statistics.median(e.decisions for e in r.episodes)
        sr = f"{len(r.solved)}/{len(r.episodes)}"
        print(f"{r.m:>6} {r.n:>7} {r.it():>11.3f} {r.it(False):>9.3f} {dec:>9.1f} "
              f"{r.ms_per_decision():>7.1f} {sr:>7}", flush=True)
    sizes = [r.n if axis == "objects" else r.m for r in rows]
    b = growth_exponent(sizes, [r.it() for r in rows])
    b_all = growth_exponent(sizes, [r.it(False) for r in rows])
    b_dec = growth_exponent(sizes, [r.ms_per_decision() for r in rows])
    target = TARGET_EXPONENT[axis]
    verdict = "n/a" if not math.isfinite(b) else ("met" if b <= target else
                                                   f"MISSED by {b - target:.2f}")
    print(f"growth exponent in {axis}: IT (solved) ~ n^{b:.2f}  [target <= {target}: {verdict}];"
          f" IT (all episodes) ~ n^{b_all:.2f}; CPU per decision ~ n^{b_dec:.2f}")
    return b


def _sweep(make: Callable[[], ManerPolicy], configs: list[tuple[int, int]], episodes: int,
           seed0: int, env_kwargs: dict[str, Any], cache: dict[tuple[int, int], Row]) -> list[Row]:
    rows = []
    for m, n in configs:
        if (m, n) not in cache:
            cache[(m, n)] = Row(m, n, [run_episode(make, m, n, seed0 + s, env_kwargs)
                                       for s in range(episodes)])
        rows.append(cache[(m, n)])
    return rows


def main(argv: Sequence[str] | None = None) -> None:
    """Command-line entry (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="2 episodes, objects 8/16/32, robots 2/4/6, episodes capped at "
                         "2 x objects macro-steps")
    ap.add_argument("--objects", type=int, nargs="+", default=None,
                    help="objects of the objects sweep (default 8 16 24 32)")
    ap.add_argument("--robots", type=int, nargs="+", default=None,
                    help="robots of the robots sweep (default 2 3 4 5 6)")
    ap.add_argument("--fixed-robots", type=int, default=3)
    ap.add_argument("--fixed-objects", type=int, default=16)
    ap.add_argument("--target-config", type=int, nargs=2, default=(3, 16),
                    metavar=("ROBOTS", "OBJECTS"),
                    help="configuration of the IT target and the breakdown (default 3 16)")
    ap.add_argument("--episodes", type=int, default=None, help="episodes per configuration")
    ap.add_argument("--seed", type=int, default=1000, help="first episode seed")
    ap.add_argument("--image-size", type=int, default=None, help="env image_size (default 480)")
    ap.add_argument("--max-cycles-factor", type=int, default=None,
                    help="cap episodes at this many macro-steps per object (env default 4)")
    ap.add_argument("--uncertified", action="store_true", help="plain (uncertified) scenes")
    ap.add_argument("--oracle", action="store_true", help="label functions instead of networks")
    ap.add_argument("--weights", metavar="DIR", default=None,
                    help="weights folder (default: the shipped weights)")
    args = ap.parse_args(argv)
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    np.seterr(all="ignore")
    objects = args.objects or ([8, 16, 32] if args.quick else [8, 16, 24, 32])
    robots = args.robots or ([2, 4, 6] if args.quick else [2, 3, 4, 5, 6])
    episodes = args.episodes or (2 if args.quick else 5)
    factor = args.max_cycles_factor or (2 if args.quick else None)
    env_kwargs: dict[str, Any] = {"certified": not args.uncertified}
    if args.image_size:
        env_kwargs["image_size"] = args.image_size
    make, label = _factory(args.oracle, args.weights)
    t0 = time.perf_counter()
    print(f"MANER IT per episode (CPU s of policy.reset + act, one thread); networks: {label}; "
          f"{episodes} episodes per configuration, seeds {args.seed}..; "
          f"{'certified' if not args.uncertified else 'uncertified'} scenes"
          + (f"; episodes capped at {factor} x objects macro-steps" if factor else "")
          + f"; load average {os.getloadavg()[0]:.2f}")
    cache: dict[tuple[int, int], Row] = {}
    with threadpool_limits(limits=1):
        # Warm-up (numba kernels, first calls), as a harness worker has before its episodes.
        run_episode(make, 2, 2, 0, {**env_kwargs, "certified": False, "max_cycles": 1})
        def kwargs_for(n: int) -> dict[str, Any]:
            return {**env_kwargs, **({"max_cycles": factor * n} if factor else {})}

        def sweep(configs: list[tuple[int, int]]) -> list[Row]:
            out = []
            for m, n in configs:
                out += _sweep(make, [(m, n)], episodes, args.seed, kwargs_for(n), cache)
            return out

        obj_rows = sweep([(args.fixed_robots, n) for n in objects])
        b_obj = _print_sweep(f"Fig. 3, objects (robots = {args.fixed_robots})", "objects",
                             obj_rows)
        rob_rows = sweep([(m, args.fixed_objects) for m in robots])
        b_rob = _print_sweep(f"Fig. 3, robots (objects = {args.fixed_objects})", "robots",
                             rob_rows)
        tm, tn = args.target_config
        ref = sweep([(tm, tn)])[0]
    it = ref.it()
    name = f"{tm} x {tn}"
    verdict = "n/a (no solved episode)" if not math.isfinite(it) else (
        "met" if it <= TARGET_IT_S else f"MISSED by {it - TARGET_IT_S:.2f} s")
    print(f"\ntarget: IT per {name} episode (median of {len(ref.solved)} solved) = {it:.3f} s "
          f"[target <= {TARGET_IT_S} s: {verdict}]; all {len(ref.episodes)} episodes: "
          f"{ref.it(False):.3f} s")
    dec = sum(e.decisions for e in ref.episodes)
    print(f"breakdown at {name}, CPU ms per decision over {dec} decisions: " + ", ".join(
        f"{p} {1000 * sum(e.parts[p] for e in ref.episodes) / max(dec, 1):.1f}" for p in PARTS)
        + f"; total {ref.ms_per_decision():.1f}")
    samples = {n: sum(e.samples.get(n, 0) for e in ref.episodes) / max(dec, 1)
               for n in ("pick", "feas", "qual")}
    if any(samples.values()):
        print("network samples per decision: " + ", ".join(f"{n} {v:.2f}"
                                                          for n, v in samples.items())
              + f"; total {sum(samples.values()):.2f}")
    print(f"summary: exponent objects {b_obj:.2f} (<= {TARGET_EXPONENT['objects']}), robots "
          f"{b_rob:.2f} (<= {TARGET_EXPONENT['robots']}), IT {name} {it:.3f} s "
          f"(<= {TARGET_IT_S})")
    print(f"wall time {time.perf_counter() - t0:.1f} s; load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
