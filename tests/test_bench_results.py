"""Results files (atomic writes, torn lines, run spec checks) and suite definitions/seeds."""

from __future__ import annotations

import json
import os

import pytest

from maner_agents.bench.results import (
    ResultsDir,
    SpecMismatchError,
    atomic_write_json,
    dedupe,
    read_jsonl,
)
from maner_agents.bench.suites import (
    SUITES,
    Suite,
    config_key,
    episode_seed,
    get_suite,
    parse_env_overrides,
)


def rec(policy: str, seed: int, **extra: object) -> dict:
    return {"policy": policy, "config_key": "c", "seed": seed, "placed": 1, **extra}


def test_append_and_load_round_trip(tmp_path) -> None:
    rd = ResultsDir(tmp_path / "out")
    rd.append(rec("a", 1, distance_m=float("nan"), arr=[1, 2]))
    rd.append(rec("a", 2))
    recs = rd.load_records()
    assert [r["seed"] for r in recs] == [1, 2]
    assert recs[0]["distance_m"] is None  # NaN stored as strict-JSON null
    text = rd.episodes_path.read_text()
    assert text.endswith("\n") and text.count("\n") == 2
    assert rd.finished_keys() == {("a", "c", 1), ("a", "c", 2)}


def test_torn_last_line_is_ignored_and_repaired(tmp_path) -> None:
    rd = ResultsDir(tmp_path)
    rd.append(rec("a", 1))
    rd.append(rec("a", 2))
    good_size = rd.episodes_path.stat().st_size
    with open(rd.episodes_path, "a") as fh:
        fh.write('{"policy": "a", "config_key": "c", "se')  # killed mid-write
    assert [r["seed"] for r in rd.load_records()] == [1, 2]
    removed = rd.repair()
    assert removed > 0 and rd.episodes_path.stat().st_size == good_size
    rd.append(rec("a", 3))
    assert [r["seed"] for r in rd.load_records()] == [1, 2, 3]
    assert rd.repair() == 0


def test_garbage_line_in_the_middle_warns_and_is_skipped(tmp_path) -> None:
    path = tmp_path / "episodes.jsonl"
    path.write_text(json.dumps(rec("a", 1)) + "\nnot json\n" + json.dumps(rec("a", 2)) + "\n")
    with pytest.warns(RuntimeWarning, match="unparseable"):
        records, good = read_jsonl(path)
    assert [r["seed"] for r in records] == [1, 2] and good == path.stat().st_size


def test_dedupe_last_record_wins_in_first_seen_position() -> None:
    out = dedupe([rec("a", 1, placed=0), rec("b", 1), rec("a", 1, placed=5)])
    assert [(r["policy"], r["placed"]) for r in out] == [("a", 5), ("b", 1)]


def test_atomic_write_replaces_and_leaves_no_temp_files(tmp_path) -> None:
    target = tmp_path / "summary.json"
    atomic_write_json(target, {"x": 1})
    atomic_write_json(target, {"x": 2})
    assert json.loads(target.read_text()) == {"x": 2}
    with pytest.raises(TypeError):
        atomic_write_json(target, {"x": object()})  # fails before replacing: old file intact
    assert json.loads(target.read_text()) == {"x": 2}
    assert os.listdir(tmp_path) == ["summary.json"]


def test_atomic_write_gives_readable_files_and_keeps_an_existing_mode(tmp_path) -> None:
    target = tmp_path / "report.html"
    atomic_write_json(target, {"x": 1})
    assert target.stat().st_mode & 0o777 == 0o644  # mkstemp alone gives 0o600
    target.chmod(0o640)
    atomic_write_json(target, {"x": 2})
    assert target.stat().st_mode & 0o777 == 0o640


def test_run_spec_mismatch_is_reported_and_extend_accepts(tmp_path) -> None:
    rd = ResultsDir(tmp_path)
    spec = {"suite": {"episodes": 3, "seed": 0}, "policies": {"a": {}}, "version": "0.1.0"}
    rd.check_spec(spec)
    rd.check_spec({**spec, "version": "9.9.9"})  # version changes are not a new spec
    changed = {**spec, "suite": {"episodes": 5, "seed": 0}}
    with pytest.raises(SpecMismatchError) as err:
        rd.check_spec(changed)
    assert "suite" in str(err.value) and "--extend" in str(err.value)
    rd.check_spec(changed, extend=True)
    assert rd.load_spec()["suite"]["episodes"] == 5


def test_episode_seeds_are_deterministic_and_config_dependent() -> None:
    a = {"n_agents": 2, "n_objects": 8, "task": "mixed"}
    b = {"n_agents": 3, "n_objects": 8, "task": "mixed"}
    assert episode_seed(0, a, 0) == episode_seed(0, dict(reversed(list(a.items()))), 0)
    seeds = [episode_seed(0, a, i) for i in range(50)]
    assert len(set(seeds)) == 50 and all(0 <= s < 2**31 for s in seeds)
    assert episode_seed(0, a, 0) != episode_seed(0, b, 0)
    assert episode_seed(0, a, 0) != episode_seed(1, a, 0)
    assert episode_seed(0, a, 0) == episode_seed(0, json.loads(config_key(a)), 0)
    # pinned values: seeds must not change between versions/machines (paired, resumable runs)
    assert episode_seed(0, a, 0) == 279543770
    assert episode_seed(7, a, 3) == 158398389
    with pytest.raises(ValueError, match="seed"):
        episode_seed(-1, a, 0)


def test_builtin_suites_match_the_paper() -> None:
    t12 = get_suite("table1-2")
    assert (t12.agents, t12.objects, t12.episodes) == ((2, 3), (8, 12, 16), 50)
    assert t12.env_dict["task"] == "mixed" and set(t12.policies) == {"random", "greedy", "maner"}
    assert get_suite("table3").agents == (4,) and get_suite("table3").objects == (8, 12, 16, 24)
    abl = get_suite("ablation")
    assert (abl.agents, abl.objects) == ((3,), (12,))
    assert abl.policies == ("maner", "maner-k1", "maner-no-pick", "maner-no-place")
    quick = get_suite("quick")
    assert set(quick.policies) == {"maner", "greedy", "random"} and quick.n_episodes() <= 30
    assert set(SUITES) == {"quick", "standard", "table1-2", "table3", "ablation"}
    standard = get_suite("standard")
    assert standard.configs() == quick.configs() and standard.episodes > quick.episodes
    with pytest.raises(ValueError, match="unknown suite 'nope'"):
        get_suite("nope")


def test_suite_configs_override_and_validation() -> None:
    s = Suite("t", policies=("a", "b"), agents=(2, 3), objects=(4,), episodes=2)
    assert s.configs() == [{"n_agents": 2, "n_objects": 4, "task": "mixed"},
                           {"n_agents": 3, "n_objects": 4, "task": "mixed"}]
    s2 = s.override(env={"task": "sort", "arena_size": 6.0}, episodes=None, agents=[4])
    assert s2.agents == (4,) and s2.episodes == 2
    assert s2.configs() == [{"n_agents": 4, "n_objects": 4, "arena_size": 6.0, "task": "sort"}]
    assert s.seeds(s.configs()[0]) == s.override(policies=("c",)).seeds(s.configs()[0])
    assert s.reference_policy == "a" and s.override(reference="b").reference_policy == "b"
    for kwargs, match in (({"episodes": 0}, "episodes"), ({"agents": ()}, "agents"),
                          ({"policies": ("a", "a")}, "distinct"), ({"objects": (0,)}, "objects"),
                          ({"time_limit_s": 0}, "time_limit_s"), ({"tables": ("V",)}, "tables"),
                          ({"env": (("n_agents", 2),)}, "n_agents")):
        with pytest.raises(ValueError, match=match):
            Suite("bad", **kwargs)


def test_parse_env_overrides() -> None:
    got = parse_env_overrides(["arena_size=6.0", "task=sort", "n_obstacles=[3, 5]",
                               "image_noise=2", "render_mode=None", "flag=true",
                               "span=(4.5, 5.5)"])
    assert got == {"arena_size": 6.0, "task": "sort", "n_obstacles": [3, 5], "image_noise": 2,
                   "render_mode": None, "flag": True, "span": [4.5, 5.5]}
    for bad in ("novalue", "=3", "1x=2"):
        with pytest.raises(ValueError, match="--env"):
            parse_env_overrides([bad])
