"""Overhead of the benchmark harness itself, per episode and per results file.

    python benchmarks/harness.py [--episodes 5] [--records 900] [--repeats 3]

Prints medians over ``--repeats`` runs of:

* per episode (oracle, 2 robots x 8 objects, default arena): wall time split into env reset,
  the DT lower bound, ``policy.act``, ``env.step`` and the harness's own remainder
  (matching, metrics, privileged-scene copies, bookkeeping);
* per record: ``episodes.jsonl`` append with flush + fsync;
* per run of ``--records`` synthetic records (900 = the table1-2 suite): the summary with
  bootstrap CIs, the tables and the plots.

Targets: harness remainder < 5 % of the episode, lower bound < 50 ms, summary+tables of the
table1-2 suite < 5 s. The machine is shared, so run it twice and compare medians.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

import numpy as np

from maner_agents.bench.results import ResultsDir
from maner_agents.bench.runner import EpisodeTask, run_episode
from maner_agents.bench.summary import summarize
from maner_agents.bench.tables import build_tables
from maner_agents.registry import resolve


def episode_overhead(n: int) -> dict[str, float]:
    """Median per-episode timings of the oracle on 2 robots x 8 objects."""
    config = {"n_agents": 2, "n_objects": 8, "task": "mixed"}
    rows = []
    for seed in range(n):
        r = run_episode(EpisodeTask(resolve("oracle"), config, 1000 + seed, seed))
        rest = r["wall_s"] - r["reset_s"] - r["lower_bound_s"] - r["inference_wall_s"] - r[
            "env_step_wall_s"] - r["policy_init_s"]
        rows.append({"wall": r["wall_s"], "reset": r["reset_s"], "lower_bound": r["lower_bound_s"],
                     "act": r["inference_wall_s"], "step": r["env_step_wall_s"],
                     "harness": rest, "steps": r["steps"], "success": float(r["success"])})
    return {k: statistics.median(row[k] for row in rows) for k in rows[0]}


def synthetic_records(n: int, rng: np.random.Generator) -> list[dict]:
    policies = ("random", "greedy", "maner")
    configs = [(a, o) for a in (2, 3) for o in (8, 12, 16)]
    per = max(1, n // (len(policies) * len(configs)))
    out = []
    for p in policies:
        for a, o in configs:
            for s in range(per):
                placed = int(rng.integers(o - 3, o + 1))
                out.append({
                    "policy": p, "n_agents": a, "n_objects": o, "task": "mixed", "seed": s,
                    "config_key": f"{a}-{o}", "placed": placed, "n_targets": o,
                    "success": placed == o, "distance_m": float(rng.uniform(20, 80)),
                    "completion_time_s": float(rng.uniform(60, 300)),
                    "inference_time_s": float(rng.uniform(1, 30)), "inference_wall_s": 1.0,
                    "env_step_wall_s": 1.0, "dt_lower_bound": float(rng.uniform(5, 20)),
                    "steps": 10, "failure_reason": None if placed == o else "max_cycles",
                })
    return out


def file_and_report_costs(n_records: int) -> dict[str, float]:
    rng = np.random.default_rng(0)
    records = synthetic_records(n_records, rng)
    with tempfile.TemporaryDirectory() as tmp:
        rd = ResultsDir(tmp)
        t0 = time.perf_counter()
        for r in records:
            rd.append(r)
        append = (time.perf_counter() - t0) / len(records)
        t0 = time.perf_counter()
        loaded = rd.load_records()
        load = time.perf_counter() - t0
        t0 = time.perf_counter()
        summary = summarize(loaded, reference="maner", policies=["random", "greedy", "maner"])
        t_summary = time.perf_counter() - t0
        t0 = time.perf_counter()
        build_tables(loaded, ["random", "greedy", "maner"], summary, which=("I", "II", "III"))
        t_tables = time.perf_counter() - t0
        from maner_agents.bench.plots import write_plots

        t0 = time.perf_counter()
        write_plots(os.path.join(tmp, "plots"), loaded, ["random", "greedy", "maner"])
        t_plots = time.perf_counter() - t0
    return {"records": float(len(records)), "append_ms": 1e3 * append, "load_s": load,
            "summary_s": t_summary, "tables_s": t_tables, "plots_s": t_plots}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--records", type=int, default=900)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"load average: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    eps = [episode_overhead(args.episodes) for _ in range(args.repeats)]
    ep = {k: statistics.median(e[k] for e in eps) for k in eps[0]}
    print(f"episode (oracle, 2x8, median of {args.episodes} eps x {args.repeats} repeats): "
          f"wall {ep['wall']:.2f} s = reset {ep['reset']:.3f} + lower bound "
          f"{ep['lower_bound'] * 1e3:.0f} ms + act {ep['act']:.3f} + step {ep['step']:.2f} + "
          f"harness {ep['harness'] * 1e3:.1f} ms ({100 * ep['harness'] / ep['wall']:.1f} %), "
          f"{ep['steps']:.0f} steps, success {ep['success']:.0%}")
    costs = [file_and_report_costs(args.records) for _ in range(args.repeats)]
    c = {k: statistics.median(x[k] for x in costs) for k in costs[0]}
    print(f"results ({c['records']:.0f} records): append+fsync {c['append_ms']:.2f} ms/record, "
          f"load {c['load_s'] * 1e3:.0f} ms, summary {c['summary_s']:.2f} s, "
          f"tables {c['tables_s']:.2f} s, plots {c['plots_s']:.2f} s")
    print(f"targets: harness < 5 % -> {100 * ep['harness'] / ep['wall']:.1f} %; lower bound "
          f"< 50 ms -> {ep['lower_bound'] * 1e3:.0f} ms; summary+tables < 5 s -> "
          f"{c['summary_s'] + c['tables_s']:.2f} s")


if __name__ == "__main__":
    main()
