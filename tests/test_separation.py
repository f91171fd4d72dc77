"""maner_agents.bench.separation: paired SR differences and DT ratios per pair of policies."""

from __future__ import annotations

import numpy as np

from maner_agents.bench.separation import pairwise_separation, verdict
from maner_agents.bench.tables import build_tables


def _records(policy: str, placed: list[int], dt: list[float], n: int = 8) -> list[dict]:
    return [{"policy": policy, "n_agents": 2, "n_objects": n, "config_key": "c", "seed": s,
             "placed": p, "n_targets": n, "success": p == n, "distance_m": d,
             "completion_time_s": 10.0, "inference_time_s": 0.1,
             "failure_reason": None if p == n else "max_cycles"}
            for s, (p, d) in enumerate(zip(placed, dt, strict=True))]


def test_clear_sr_gap_is_separated_and_identical_policies_are_not() -> None:
    rng = np.random.default_rng(0)
    good = _records("good", [8] * 20, list(rng.uniform(30, 40, 20)))
    bad = _records("bad", [4] * 20, [None] * 20)
    same = [{**r, "policy": "same"} for r in good]
    seps = pairwise_separation(good + bad + same, ["good", "bad", "same"], n_boot=500)
    by_pair = {(s["a"], s["b"]): s for s in seps}
    gb = by_pair[("good", "bad")]
    assert gb["n_episodes"] == 20 and gb["separated_sr"] and gb["separated"]
    assert gb["sr_diff"]["mean"] == 50.0 and gb["sr_diff"]["ci_low"] > 0
    assert gb["dt_ratio"]["n"] == 0 and not gb["separated_dt"]  # "bad" solved nothing
    gs = by_pair[("good", "same")]
    assert not gs["separated"] and gs["sr_diff"]["mean"] == 0.0 and gs["dt_ratio"]["ratio"] == 1.0
    text = verdict(seps)
    assert text.startswith("INDICATIVE ONLY") and "good vs same" in text
    assert "good vs bad" not in text and "bad vs same" not in text


def test_dt_ratio_separates_when_sr_ties() -> None:
    rng = np.random.default_rng(1)
    base = rng.uniform(30, 40, 25)
    short = _records("short", [8] * 25, list(base))
    long_ = _records("long", [8] * 25, list(base * 1.3 + rng.normal(0, 1, 25)))
    (sep,) = pairwise_separation(short + long_, ["short", "long"], n_boot=500)
    assert not sep["separated_sr"] and sep["separated_dt"]
    assert 1 / 1.4 < sep["dt_ratio"]["ratio"] < 1 / 1.2 and sep["dt_ratio"]["ci_high"] < 1
    assert verdict([sep]).startswith("Every pair")


def test_too_few_episodes_are_indicative_and_tables_say_so() -> None:
    recs = _records("a", [8, 8], [30.0, 31.0]) + _records("b", [6, 8], [None, 35.0])
    tables = build_tables(recs, ["a", "b"], which=("I",), n_boot=200)
    sep = next(t for t in tables if t.key == "separation")
    assert sep.rows[0][0] == "a vs b" and sep.rows[0][-1] == "no"
    assert sep.notes[-1].startswith("INDICATIVE ONLY")
