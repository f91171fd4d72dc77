"""Summary statistics, tables and plots on hand-made episode records."""

from __future__ import annotations

import csv
import io
import json
import math

import numpy as np
import pytest

from maner_agents.bench.results import ResultsDir
from maner_agents.bench.summary import (
    bootstrap_mean_ci,
    bootstrap_ratio_ci,
    group_stats,
    paired_stats,
    summarize,
    summarize_file,
    wilson_ci,
)
from maner_agents.bench.tables import build_tables, write_tables


def rec(policy: str, seed: int, placed: int, n: int = 8, *, agents: int = 2, dt: float = 10.0,
        ct: float = 50.0, it: float = 1.0, lb: float | None = 5.0,
        reason: str | None = None) -> dict:
    success = placed == n and reason is None
    return {
        "policy": policy, "n_agents": agents, "n_objects": n, "task": "mixed", "seed": seed,
        "episode_index": seed, "config_key": f"a{agents}o{n}", "placed": placed,
        "n_targets": n, "success": success, "distance_m": dt, "completion_time_s": ct,
        "inference_time_s": it, "inference_wall_s": it * 1.1, "env_step_wall_s": 0.5,
        "steps": 5, "dt_lower_bound": lb,
        "failure_reason": None if success else (reason or "max_cycles"),
    }


def find(summary: dict, policy: str, config: str) -> dict:
    (g,) = [g for g in summary["groups"] if g["policy"] == policy and g["config_key"] == config]
    return g


def test_sr_over_all_episodes_dt_ct_it_over_successful_only() -> None:
    records = [
        rec("a", 1, 8, dt=10.0, ct=40.0, it=1.0, lb=5.0),
        rec("a", 2, 6, dt=1000.0, ct=9000.0, it=99.0),  # failed: excluded from DT/CT/IT
        rec("a", 3, 8, dt=20.0, ct=60.0, it=3.0, lb=10.0),
        rec("a", 4, 0, reason="policy_error: boom"),
    ]
    g = group_stats(records, identity="t")
    assert g["n_episodes"] == 4 and g["n_success"] == 2
    assert g["sr"]["mean"] == pytest.approx(100 * (1 + 0.75 + 1 + 0) / 4)
    assert g["episode_success_rate"]["mean"] == pytest.approx(50.0)
    assert g["dt"]["mean"] == pytest.approx(15.0) and g["dt"]["n"] == 2
    assert g["ct"]["mean"] == pytest.approx(50.0)
    assert g["it"]["mean"] == pytest.approx(2.0)
    assert g["optimality_gap"]["ratio"] == pytest.approx(30.0 / 15.0)
    assert g["failure_reasons"] == {"max_cycles": 1, "policy_error": 1}
    for key in ("sr", "dt", "ct", "it"):
        assert g[key]["ci_low"] <= g[key]["mean"] <= g[key]["ci_high"]


def test_no_successes_gives_none_metrics() -> None:
    g = group_stats([rec("a", 1, 3), rec("a", 2, 0)], identity="t")
    assert g["dt"]["mean"] is None and g["dt"]["n"] == 0
    assert g["sr"]["mean"] == pytest.approx(100 * 3 / 16)
    assert g["optimality_gap"]["ratio"] is None


def test_bootstrap_and_wilson_intervals() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(10.0, 2.0, size=200)
    ci = bootstrap_mean_ci(x, np.random.default_rng(1))
    assert ci["ci_low"] < 10.0 < ci["ci_high"]
    half = 1.96 * x.std(ddof=1) / math.sqrt(x.size)
    assert ci["ci_high"] - ci["ci_low"] == pytest.approx(2 * half, rel=0.15)
    assert bootstrap_mean_ci([4.0], np.random.default_rng(0)) == {
        "mean": 4.0, "ci_low": 4.0, "ci_high": 4.0, "std": 0.0, "n": 1}
    assert bootstrap_mean_ci([None, float("nan")], np.random.default_rng(0))["n"] == 0
    with pytest.raises(ValueError, match="n_boot"):
        bootstrap_mean_ci([1.0, 2.0], np.random.default_rng(0), n_boot=0)
    w = wilson_ci(8, 10)
    assert w["mean"] == pytest.approx(80.0)
    assert w["ci_low"] == pytest.approx(49.0, abs=0.1) and w["ci_high"] == pytest.approx(94.3,
                                                                                          abs=0.1)
    assert wilson_ci(10, 10)["ci_high"] == pytest.approx(100.0)
    with pytest.raises(ValueError, match="successes"):
        wilson_ci(3, 2)
    r = bootstrap_ratio_ci([2.0, 4.0, 6.0], [1.0, 2.0, 3.0], np.random.default_rng(0))
    assert r["ratio"] == pytest.approx(2.0) and r["ci_low"] == pytest.approx(2.0)
    assert r["ci_high"] == pytest.approx(2.0)


def test_paired_figures_use_only_jointly_solved_episodes() -> None:
    records = [
        rec("ref", 1, 8, dt=10.0, ct=100.0, it=2.0), rec("new", 1, 8, dt=5.0, ct=50.0, it=1.0),
        rec("ref", 2, 8, dt=20.0, ct=200.0, it=4.0), rec("new", 2, 8, dt=10.0, ct=100.0, it=2.0),
        # seed 3: only ref solves; seed 4: only new solves -> both excluded from paired figures
        rec("ref", 3, 8, dt=1.0, ct=1.0, it=1.0), rec("new", 3, 4, dt=999.0),
        rec("ref", 4, 2, dt=999.0), rec("new", 4, 8, dt=999.0, ct=999.0, it=999.0),
    ]
    p = paired_stats(records, "ref", identity="t")
    assert p["n_joint"] == 2 and p["joint_seeds"] == [1, 2]
    assert p["per_policy"]["new"]["dt"] == pytest.approx(7.5)
    assert p["per_policy"]["ref"]["dt"] == pytest.approx(15.0)
    assert p["per_policy"]["new"]["dt_ratio"]["ratio"] == pytest.approx(0.5)
    assert p["per_policy"]["new"]["ct_ratio"]["ratio"] == pytest.approx(0.5)
    assert p["per_policy"]["new"]["it_ratio"]["ratio"] == pytest.approx(0.5)
    assert p["per_policy"]["ref"]["dt_ratio"]["ratio"] == pytest.approx(1.0)
    # unpaired means include the singly-solved episodes
    s = summarize(records, reference="ref")
    assert find(s, "ref", "a2o8")["dt"]["mean"] == pytest.approx((10 + 20 + 1) / 3)


def test_summary_is_order_independent_and_dedupes_last_wins() -> None:
    records = [rec(p, s, 8 if (s + len(p)) % 3 else 5, agents=a, dt=float(s), lb=1.0)
               for p in ("x", "yy") for a in (2, 3) for s in range(6)]
    s1 = summarize(records, reference="x")
    s2 = summarize(list(reversed(records)), reference="x")
    assert json.dumps(s1, sort_keys=True) == json.dumps(s2, sort_keys=True)
    assert s1["policies"] == ["x", "yy"] and s1["reference"] == "x"
    assert [(g["n_agents"], g["policy"]) for g in s1["groups"]] == [
        (2, "x"), (2, "yy"), (3, "x"), (3, "yy")]
    retried = {**records[0], "placed": 0, "success": False, "failure_reason": "policy_error: x"}
    s3 = summarize(records + [retried], reference="x")
    assert s3["n_records"] == len(records)
    assert find(s3, "x", "a2o8")["n_success"] == find(s1, "x", "a2o8")["n_success"] - (
        1 if records[0]["success"] else 0)
    assert summarize(records)["reference"] == "x"  # default: first sorted name without maner
    assert summarize(records + [rec("maner", 0, 8)])["reference"] == "maner"


def test_recomputed_summary_matches_written_file(tmp_path) -> None:
    rd = ResultsDir(tmp_path)
    records = [rec(p, s, 8 if s % 4 else 6, agents=a, dt=5.0 + s + len(p), lb=4.0)
               for p in ("maner", "greedy") for a in (2, 3) for s in range(5)]
    for r in records:
        rd.append(r)
    summary = summarize(rd.load_records(), reference="maner", policies=["greedy", "maner"])
    rd.write_summary(summary)
    again = summarize_file(str(rd.episodes_path), reference="maner", policies=["greedy", "maner"])
    assert again == rd.load_summary()


def test_tables_layout_paper_rows_and_csv(tmp_path) -> None:
    records = []
    for p in ("random", "maner"):
        for a in (2, 3):
            for o in (8, 12):
                for s in range(4):
                    placed = o if (s + a) % 2 or p == "maner" else o - 2
                    records.append(rec(p, s, placed, n=o, agents=a, dt=10.0 + o, lb=5.0))
    summary = summarize(records, reference="maner", policies=["random", "maner"])
    tables = build_tables(records, ["random", "maner"], summary, which=("I", "II", "III", "IV"))
    assert [t.key for t in tables] == ["results", "table1", "table2", "table3", "table4",
                                     "separation"]
    t1 = tables[1]
    assert t1.header == ["Algorithm", "8 objects", "12 objects"]
    labels = [r[0] for r in t1.rows]
    assert labels == ["random (Classical (Random))", "Classical (Random) (paper)",
                      "maner (MANER (Ours))", "MANER (Ours) (paper)"]
    assert t1.rows[1][1:] == ["76.25", "65.33"]
    # Table I value = mean over agents of per-config SR
    sr_random_8 = np.mean([np.mean([100 * r["placed"] / 8 for r in records
                                    if r["policy"] == "random" and r["n_agents"] == a
                                    and r["n_objects"] == 8]) for a in (2, 3)])
    assert t1.rows[0][1].startswith(f"{sr_random_8:.1f}")
    assert t1.rows[2][1].startswith("100.0")
    md = "\n".join(t.markdown() for t in tables)
    assert "Table II" in md and "24.6" in md and "(paper)" in md
    written = write_tables(tmp_path, records, ["random", "maner"], summary,
                           which=("I", "II", "III", "IV"))
    assert {p.name for p in written} == {"tables.md", "results.csv", "table1.csv",
                                         "table2.csv", "table3.csv", "table4.csv",
                                         "separation.csv"}
    rows = list(csv.DictReader(io.StringIO((tmp_path / "table2.csv").read_text())))
    ours = [r for r in rows if r["source"] == "ours" and r["policy"] == "maner"
            and r["metric"] == "dt" and r["n_agents"] == "2" and r["n_objects"] == "8"]
    assert float(ours[0]["value"]) == pytest.approx(18.0)
    paper = [r for r in rows if r["source"] == "paper" and r["policy"] == "maner"
             and r["metric"] == "ct" and r["n_agents"] == "3" and r["n_objects"] == "16"]
    assert paper == []  # 16 objects not in this run
    results_rows = list(csv.DictReader(io.StringIO((tmp_path / "results.csv").read_text())))
    gaps = [r for r in results_rows if r["metric"] == "optimality_gap" and r["policy"] == "maner"]
    assert gaps and all(float(r["value"]) > 1 for r in gaps)
    with pytest.raises(ValueError, match="which"):
        build_tables(records, which=("V",))


def test_plots_written(tmp_path) -> None:
    from maner_agents.bench.plots import write_plots

    records = [rec(p, s, 8, agents=a, n=o) for p in ("a", "b") for a in (2, 3) for o in (8,)
               for s in range(3)]
    paths = write_plots(tmp_path, records)
    assert {p.name for p in paths} == {"sr_vs_objects.png", "dt_ct_bars.png",
                                       "inference_time.png"}
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert write_plots(tmp_path, []) == []
