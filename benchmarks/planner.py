"""Benchmark of the multi-robot planner σ (AA-SIPP(m), ``maner_env.planning.plan``).

Instances look like the env's macro-steps: a 5 m square arena with random box obstacles,
robots of radius 0.2 m (TurtleBot3-class speed and pick/place durations from
:class:`maner_env.robot.RobotSpec`), and for every robot a pick leg and a place leg whose goals
are *reach regions* (free cells within ``reach`` of the object / place point) with the pick and
place durations as dwell. Instances are statically solvable: every start and goal lies in one
connected component, starts and place points are well separated.

The occupancy grid (and its per-radius cache) is built once per instance *before* timing, as
the env does once per episode; its build time is printed separately.

Usage::

    python benchmarks/planner.py            # full table (a few minutes on one idle core)
    python benchmarks/planner.py --quick    # a few instances per cell
    python benchmarks/planner.py --cells 100 --robots 3 4   # the target cells only (30 each)
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import numpy as np

from maner_env.planning import GridMap, plan, prepare, validate_paths
from maner_env.robot import DEFAULT_ROBOT

ARENA = 5.0


@dataclass(frozen=True)
class Instance:
    grid: GridMap
    starts: list[tuple[float, float]]
    goals: list[list[np.ndarray]]
    build_s: float


def make_instance(rng: np.random.Generator, n_cells: int, n_robots: int) -> Instance:
    """One random solvable pick+place instance on an ``n_cells`` x ``n_cells`` grid."""
    spec = DEFAULT_ROBOT
    r = spec.radius
    cs = ARENA / n_cells
    while True:
        blocked = np.zeros((n_cells, n_cells), dtype=bool)
        yy, xx = (np.mgrid[0:n_cells, 0:n_cells] + 0.5) * cs
        for _ in range(int(rng.integers(5, 15))):
            w, h = rng.uniform(0.15, 0.8, 2)
            x, y = rng.uniform(0.3, ARENA - 0.3, 2)
            blocked |= (np.abs(xx - x) <= w / 2) & (np.abs(yy - y) <= h / 2)
        t = time.perf_counter()
        g = GridMap(blocked, cs)
        prepare(g, r)
        comps = g.components(r)
        build = time.perf_counter() - t
        if comps.max() == 0:
            continue
        main = int(np.bincount(comps.ravel())[1:].argmax() + 1)
        cells = np.argwhere(comps == main)
        if len(cells) < 0.3 * n_cells * n_cells:
            continue
        ok = True
        starts: list[np.ndarray] = []
        picks: list[np.ndarray] = []
        places: list[np.ndarray] = []
        for _ in range(n_robots):
            for lst, sep, jitter in ((starts, 2 * r + 0.1, True), (picks, 0.3, False),
                                     (places, 1.0, False)):
                for _try in range(200):
                    p = g.cell_to_point(cells[rng.integers(len(cells))])[0]
                    if jitter:
                        p = p + rng.uniform(-0.4, 0.4, 2) * cs
                        if not g.segment_clear(p, p, r):
                            continue
                    if all(np.hypot(*(p - q)) >= sep for q in lst):
                        lst.append(p)
                        break
                else:
                    ok = False
        if not ok:
            continue
        goals = []
        for a, b in zip(picks, places, strict=True):
            ra = g.reach_region(a, spec.reach, r) & (comps == main)
            rb = g.reach_region(b, spec.reach, r) & (comps == main)
            if not ra.any() or not rb.any():
                ok = False
                break
            goals.append([ra, rb])
        if ok:
            return Instance(g, [(float(p[0]), float(p[1])) for p in starts], goals, build)


def run(inst: Instance, check: bool, **kw: object) -> tuple[float, float, object]:
    """Plan one instance; return (wall seconds, CPU seconds of this process, PlanResult)."""
    spec = DEFAULT_ROBOT
    dwell = [[spec.pick_duration, spec.place_duration]] * len(inst.starts)
    t = time.perf_counter()
    c = time.process_time()
    res = plan(inst.grid, inst.starts, inst.goals, spec.radius, spec.max_speed,
               dwell=dwell, **kw)  # type: ignore[arg-type]
    took = time.perf_counter() - t
    cpu = time.process_time() - c
    if check and res.success:
        errs = validate_paths(inst.grid, res.paths, spec.radius, spec.max_speed, inst.starts,
                              inst.goals, dwell=dwell)
        if errs:
            raise AssertionError(f"invalid plan: {errs[:3]}")
    return took, cpu, res


def path_length(res: object) -> float:
    return float(sum(np.hypot(np.diff(p[:, 1]), np.diff(p[:, 2])).sum() for p in res.paths))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="few instances per cell")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time-limit", type=float, default=1.0)
    ap.add_argument("--max-expansions", type=int, default=200_000)
    ap.add_argument("--weight", type=float, default=8.0, help="heuristic weight")
    ap.add_argument("--cells", type=int, nargs="+", default=[50, 100, 200],
                    help="grid sides to run (default 50 100 200)")
    ap.add_argument("--robots", type=int, nargs="+", default=[2, 3, 4, 8],
                    help="robot counts to run (default 2 3 4 8)")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    kw = dict(time_limit=args.time_limit, max_expansions=args.max_expansions,
              heuristic_weight=args.weight)
    robots = tuple(args.robots)
    sizes = tuple(args.cells)

    def count(n: int, k: int) -> int:
        if args.quick:
            return 4
        if n == 100 and k in (3, 4):
            return 30
        if n == 200 and k == 8:
            return 4
        return 6 if (n == 200 or k == 8) else 10

    print(f"planner benchmark: {ARENA} m arena, robot radius {DEFAULT_ROBOT.radius} m, "
          f"speed {DEFAULT_ROBOT.max_speed} m/s, pick+place legs (reach {DEFAULT_ROBOT.reach} m, "
          f"dwell {DEFAULT_ROBOT.pick_duration}+{DEFAULT_ROBOT.place_duration} s), "
          f"w={args.weight}, any-angle, time limit {args.time_limit} s, "
          f"max_expansions {args.max_expansions}")
    print("plan times in ms; 'cpu' = CPU time of this process (the machine is shared, so wall"
          " time includes waiting for a core)")
    print(f"{'grid':>5} {'robots':>6} {'n':>3} {'success':>8} {'cpu mean':>8} {'median':>8} "
          f"{'p95':>8} {'max':>8} {'wall med':>8} {'wall p95':>8} {'SoC s':>8} {'exp':>7} "
          f"{'build':>7}")
    medians: dict[tuple[int, int], float] = {}
    kept: dict[tuple[int, int], list[Instance]] = {}
    for n in sizes:
        for k in robots:
            times, walls, socs, exps, builds, succ = [], [], [], [], [], 0
            insts = [make_instance(rng, n, k) for _ in range(count(n, k))]
            kept[(n, k)] = insts
            for inst in insts:
                took, cpu, res = run(inst, check=True, **kw)
                times.append(cpu * 1000)
                walls.append(took * 1000)
                builds.append(inst.build_s * 1000)
                exps.append(res.expansions)
                if res.success:
                    succ += 1
                    socs.append(res.cost)
            t = np.asarray(times)
            medians[(n, k)] = float(np.median(t))
            wl = np.asarray(walls)
            print(f"{n:>5} {k:>6} {len(t):>3} {succ / len(t):>8.1%} {t.mean():>8.1f} "
                  f"{np.median(t):>8.1f} {np.percentile(t, 95):>8.1f} {t.max():>8.1f} "
                  f"{np.median(wl):>8.1f} {np.percentile(wl, 95):>8.1f} "
                  f"{(np.mean(socs) if socs else float('nan')):>8.1f} {np.mean(exps):>7.0f} "
                  f"{np.median(builds):>7.1f}")
    print("growth of the median CPU plan time:")
    for k in robots:
        steps = [f"x{medians[(b, k)] / medians[(a, k)]:.1f} for grid {a}->{b}"
                 for a, b in zip(sizes[:-1], sizes[1:], strict=True)]
        if steps:
            print(f"  {k} robots: " + ", ".join(steps))
    for n in sizes:
        base = medians[(n, robots[0])]
        print(f"  grid {n}: robots {'->'.join(map(str, robots))}: " +
              " ".join(f"x{medians[(n, k)] / base:.1f}" for k in robots))
    # Re-planning the same goals on the same grid (as the env does after a failed step): the
    # goal distance maps come from the grid's LRU instead of new Dijkstras.
    for k in (3, 4):
        if (100, k) not in kept:
            continue
        warm = []
        for inst in kept[(100, k)]:
            _took, cpu, _res = run(inst, check=False, **kw)  # the table's call filled the LRU
            warm.append(cpu * 1000)
        w = np.asarray(warm)
        print(f"re-plan of the same goals, grid 100 x {k} robots (goal maps cached): median cpu "
              f"{np.median(w):.1f} ms, p95 {np.percentile(w, 95):.1f} ms (first call: median "
              f"{medians[(100, k)]:.1f} ms)")
    # Effect of any-angle and of the heuristic weight on the 100-cell, 4-robot instances.
    if (100, 4) not in kept:
        return
    insts = kept[(100, 4)][: (4 if args.quick else 12)]
    variants = {
        f"w={args.weight:g} any-angle": kw,
        f"w={args.weight:g} grid-only": dict(kw, any_angle=False),
        "w=1 any-angle": dict(kw, heuristic_weight=1.0),
        "w=2 any-angle": dict(kw, heuristic_weight=2.0),
        "w=3 any-angle": dict(kw, heuristic_weight=3.0),
        "w=5 any-angle": dict(kw, heuristic_weight=5.0),
    }
    out: dict[str, list[tuple[float, float, float, bool]]] = {}
    for name, opt in variants.items():
        rows = []
        for inst in insts:
            _took, cpu, res = run(inst, check=False, **opt)
            rows.append((cpu * 1000, res.cost, path_length(res) if res.success else 0.0,
                         res.success))
        out[name] = rows
    both = [i for i in range(len(insts)) if all(out[v][i][3] for v in out)]
    ref = f"w={args.weight:g} any-angle"
    print(f"variants on grid 100 x 4 robots ({len(both)}/{len(insts)} instances solved by all; "
          "goal maps cached, so times exclude the Dijkstras):")
    for name, rows in out.items():
        med = np.median([r[0] for r in rows])
        soc = np.sum([rows[i][1] for i in both]) / max(np.sum([out[ref][i][1] for i in both]),
                                                       1e-9)
        plen = np.sum([rows[i][2] for i in both]) / max(np.sum([out[ref][i][2] for i in both]),
                                                        1e-9)
        print(f"  {name:<18} median cpu {med:7.1f} ms  SoC x{soc:.3f}  path length x{plen:.3f}  "
              f"success {np.mean([r[3] for r in rows]):.0%}")


if __name__ == "__main__":
    main()
