"""Benchmark of the multi-robot planner σ (AA-SIPP(m), ``maner_env.planning.plan``).

Arena instances look like the env's macro-steps: a 5 m square arena with random box obstacles,
robots of radius 0.2 m (TurtleBot3-class speed and pick/place durations from
:class:`maner_env.robot.RobotSpec`), and for every robot a pick leg and a place leg whose goals
are *reach regions* (free cells within ``reach`` of the object / place point) with the pick and
place durations as dwell. Instances are statically solvable: every start and goal lies in one
connected component, starts and place points are well separated.

Default run (paired, one process, the same instances):

* **arena**, 100 x 100 cells, 3 and 4 robots: every instance is planned by the pure-Python
  path (``MANER_NUMBA=0``, "old") and by the numba kernels ("new"), in alternating order, *grid
  preparation included* as the env pays it every macro-step (a new ``GridMap`` from the blocked
  cells, so its clearance / inflation, graph, components and goal distance maps are built
  inside the timed ``plan`` call; the goals are the reach-region masks). Prints CPU medians /
  p95 of both, the median per-instance speed-up and how many plans differ (paths, goal times,
  costs).
* **empty 32 x 32 grid, 32 agents** of radius 0.5 cell, point goals (MAPF-style), paired too.
* **heuristic weights** 1, 1.5, 2, 8 on both instance sets (new path): flowtime (sum of arrival
  times) relative to weight 1 and median runtime.

Other modes::

    python benchmarks/planner.py --quick          # a few instances per cell
    python benchmarks/planner.py --table          # the per-size table (50/100/200 cells,
                                                  #   2/3/4/8 robots, grid built before timing)
    python benchmarks/planner.py --map F.map --scen F.scen --agents 20   # MovingAI scenario

Times are process CPU time (``time.process_time``): the machine may be shared, and wall time
then includes waiting for a core; run with ``OMP_NUM_THREADS=1``.
"""

from __future__ import annotations

import argparse
import inspect
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from maner_env.planning import (
    GridMap,
    plan,
    prepare,
    read_movingai_map,
    read_movingai_scen,
    validate_paths,
)
from maner_env.planning.sipp import warm_up
from maner_env.robot import DEFAULT_ROBOT

ARENA = 5.0
DEFAULT_WEIGHT = float(inspect.signature(plan).parameters["heuristic_weight"].default)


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


@dataclass(frozen=True)
class Problem:
    """A planning problem as raw inputs, so that a timed run can include building the grid."""

    blocked: np.ndarray
    cell_size: float
    starts: list[tuple[float, float]]
    goals: list[list[object]]  # per robot: goal points or region masks
    radius: float
    speed: float
    dwell: list[list[float]]


def arena_problem(inst: Instance) -> Problem:
    """The arena instance as raw inputs (its reach-region masks as goals)."""
    spec = DEFAULT_ROBOT
    return Problem(np.array(inst.grid.blocked), inst.grid.cell_size, inst.starts,
                   [list(gl) for gl in inst.goals], spec.radius,
                   spec.max_speed, [[spec.pick_duration, spec.place_duration]] * len(inst.starts))


def empty_problem(rng: np.random.Generator, side: int, agents: int) -> Problem:
    """Empty ``side`` x ``side`` grid (cell 1), agents of radius 0.5 at distinct random cell
    centres with distinct random point goals."""
    cells = rng.choice(side * side, 2 * agents, replace=False)
    pts = [((c % side) + 0.5, (c // side) + 0.5) for c in cells.tolist()]
    return Problem(np.zeros((side, side), dtype=bool), 1.0, pts[:agents],
                   [[p] for p in pts[agents:]], 0.5, 1.0, [[0.0]] * agents)


def solve(pb: Problem, jit: bool, **kw: object) -> tuple[float, float, object]:
    """Build the grid and plan (timed together); returns (CPU s, wall s, PlanResult)."""
    os.environ["MANER_NUMBA"] = "1" if jit else "0"
    t = time.perf_counter()
    c = time.process_time()
    grid = GridMap(pb.blocked, pb.cell_size)  # fresh: inflation, graph, distance maps timed
    res = plan(grid, pb.starts, pb.goals, pb.radius, pb.speed, dwell=pb.dwell,
               **kw)  # type: ignore[arg-type]
    return time.process_time() - c, time.perf_counter() - t, res


def same_plan(a: object, b: object) -> bool:
    """Same success, goal times, costs and bit-identical paths."""
    return (a.success == b.success and a.goal_times == b.goal_times and a.cost == b.cost
            and len(a.paths) == len(b.paths)
            and all(np.array_equal(p, q) for p, q in zip(a.paths, b.paths, strict=True)))


def paired(name: str, problems: list[Problem], kw: dict, targets: str) -> dict[str, float]:
    """Old (pure Python) vs new (numba) on the same problems, alternating the order."""
    old, new, ratio, diffs, succ = [], [], [], 0, 0
    for i, pb in enumerate(problems):
        order = (False, True) if i % 2 == 0 else (True, False)
        out = {}
        for jit in order:
            cpu, _wall, res = solve(pb, jit, **kw)
            out[jit] = (cpu, res)
        old.append(out[False][0] * 1e3)
        new.append(out[True][0] * 1e3)
        ratio.append(out[False][0] / max(out[True][0], 1e-9))
        succ += bool(out[True][1].success)
        if not same_plan(out[False][1], out[True][1]):
            diffs += 1
            ra, rb = out[False][1], out[True][1]
            print(f"  {name} #{i}: plans differ: old success {ra.success} cost {ra.cost:.6f}, "
                  f"new success {rb.success} cost {rb.cost:.6f}")
    o, n = np.asarray(old), np.asarray(new)
    print(f"{name:<30} n={len(problems):>3}  old median {np.median(o):7.1f} p95 "
          f"{np.percentile(o, 95):7.1f} | new median {np.median(n):6.1f} p95 "
          f"{np.percentile(n, 95):6.1f} ms | speed-up median x{np.median(ratio):.2f} "
          f"(of the medians x{np.median(o) / np.median(n):.2f}) | solved {succ}/{len(problems)}"
          f" | plans differing {diffs}   [{targets}]")
    return {"new_median": float(np.median(n)), "ratio": float(np.median(ratio))}


def weights(name: str, problems: list[Problem], kw: dict, ws: tuple[float, ...]) -> None:
    """Flowtime (sum of arrival times) and runtime per heuristic weight (new path)."""
    rows = {w: [solve(pb, True, **dict(kw, heuristic_weight=w)) for pb in problems] for w in ws}
    both = [i for i in range(len(problems)) if all(rows[w][i][2].success for w in ws)]
    ref = sum(rows[ws[0]][i][2].cost for i in both)
    for w in ws:
        ft = sum(rows[w][i][2].cost for i in both)
        print(f"  {name:<26} w={w:<4g} flowtime x{ft / max(ref, 1e-9):.4f} of w={ws[0]:g} "
              f"({len(both)}/{len(problems)} solved by all)  median cpu "
              f"{1e3 * np.median([r[0] for r in rows[w]]):7.1f} ms  success "
              f"{np.mean([r[2].success for r in rows[w]]):.0%}")


def movingai(map_path: str, scen_path: str, agents: int, radius: float, kw: dict) -> None:
    """Plan the first ``agents`` rows of a MovingAI scenario; print success/flowtime/runtime."""
    grid = read_movingai_map(map_path)
    rows = read_movingai_scen(scen_path)
    if agents < 1 or agents > len(rows):
        raise ValueError(f"--agents must be in [1, {len(rows)}] for {scen_path}, got {agents}")
    starts = [s for s, _g in rows[:agents]]
    goals = [[g] for _s, g in rows[:agents]]
    warm_up()
    t = time.perf_counter()
    c = time.process_time()
    res = plan(grid, starts, goals, radius, 1.0, **kw)  # type: ignore[arg-type]
    cpu = time.process_time() - c
    wall = time.perf_counter() - t
    valid = ""
    if res.success:
        errs = validate_paths(grid, res.paths, radius, 1.0, starts, goals)
        valid = "valid" if not errs else f"INVALID: {errs[:2]}"
    print(f"movingai {Path(map_path).name} {Path(scen_path).name} agents {agents} radius "
          f"{radius:g}: success {res.success} flowtime {res.cost:.3f} makespan "
          f"{res.makespan:.3f} runtime cpu {cpu * 1e3:.1f} ms wall {wall * 1e3:.1f} ms "
          f"expansions {res.expansions} {valid}{'' if res.success else ' ' + res.reason}")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="few instances per cell")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-expansions", type=int, default=200_000)
    ap.add_argument("--weight", type=float, default=None,
                    help="heuristic weight (default: plan()'s default)")
    ap.add_argument("--table", action="store_true",
                    help="the per-size table instead of the paired run")
    ap.add_argument("--time-limit", type=float, default=1.0, help="--table/--map only")
    ap.add_argument("--cells", type=int, nargs="+", default=[50, 100, 200],
                    help="--table: grid sides (default 50 100 200)")
    ap.add_argument("--robots", type=int, nargs="+", default=[2, 3, 4, 8],
                    help="--table: robot counts (default 2 3 4 8)")
    ap.add_argument("--map", help="MovingAI .map file (with --scen and --agents)")
    ap.add_argument("--scen", help="MovingAI .scen file")
    ap.add_argument("--agents", type=int, default=0, help="agents from the .scen (first K)")
    ap.add_argument("--radius", type=float, default=0.5, help="--map: agent radius in cells")
    args = ap.parse_args(argv)
    kw: dict = dict(max_expansions=args.max_expansions)
    if args.weight is not None:
        kw["heuristic_weight"] = args.weight
    if args.map or args.scen:
        if not (args.map and args.scen and args.agents):
            ap.error("--map needs --scen and --agents")
        movingai(args.map, args.scen, args.agents, args.radius,
                 dict(kw, time_limit=args.time_limit))
        return
    if args.table:
        table(args, dict(kw, time_limit=args.time_limit))
        return
    rng = np.random.default_rng(args.seed)
    n_arena = 6 if args.quick else 30
    n_empty = 4 if args.quick else 20
    # Deterministic budget, no wall-clock limit: both paths do the same work, so the plans can
    # be compared bit for bit.
    pkw = dict(kw, time_limit=None)
    warm_up()
    print(f"paired σ benchmark (old = pure Python, MANER_NUMBA=0; new = numba), grid "
          f"preparation included, CPU ms, max_expansions {args.max_expansions}, no time limit, "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    arena = {k: [arena_problem(make_instance(rng, 100, k)) for _ in range(n_arena)]
             for k in (3, 4)}
    for k in (3, 4):
        paired(f"arena 100x100, {k} robots", arena[k], pkw,
               "targets: new median <= 20, p95 <= 100 ms, speed-up >= 3")
    empty = [empty_problem(rng, 32, 32) for _ in range(n_empty)]
    paired("empty 32x32, 32 agents r=0.5", empty, pkw, "target: new median <= 25 ms")
    print("heuristic weight (new path; flowtime = sum of arrival times):")
    ws = (1.0, 1.5, 2.0, 8.0)
    weights("arena 100x100, 3-4 robots", arena[3][: n_arena // 2] + arena[4][: n_arena // 2],
            pkw, ws)
    weights("empty 32x32, 32 agents", empty, pkw, ws)


def table(args: argparse.Namespace, kw: dict) -> None:
    """The per-size table (current path; the grid is built before timing, as in a re-plan)."""
    rng = np.random.default_rng(args.seed)
    warm_up()
    args.weight = kw.get("heuristic_weight", DEFAULT_WEIGHT)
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
