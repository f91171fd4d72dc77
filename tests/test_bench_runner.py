"""Runner, backends and resume on the real env, with tiny test policies and the oracle."""

from __future__ import annotations

import json
import time
from typing import Any

import pytest

from maner_agents.bench import ResultsDir, RunSpec, SpecMismatchError, Suite, run_benchmark
from maner_agents.bench.backends import run_tasks
from maner_agents.bench.runner import TIMING_FIELDS, EpisodeTask, run_episode
from maner_agents.bench.summary import summarize
from maner_agents.policy import BasePolicy
from maner_agents.registry import PolicySpec, resolve

#: Small, few-obstacle scenes: every episode is solvable by the oracle within max_cycles.
ENV = {"task": "mixed", "n_obstacles": [0, 3], "arena_size": 5.5, "image_size": 96}


def strip(record: dict) -> dict:
    return {k: v for k, v in record.items() if k not in TIMING_FIELDS}


class RaisingPolicy(BasePolicy):
    """Waits once, then raises."""

    def act(self, observations: dict) -> dict:
        if getattr(self, "_called", False):
            raise RuntimeError("boom in act")
        self._called = True
        return {a: None for a in observations}


class BadActionPolicy(BasePolicy):
    """Returns NaN pick/place points."""

    def act(self, observations: dict) -> dict:
        return {a: [float("nan")] * 4 for a in observations}


class SleepyPolicy(BasePolicy):
    """Sleeps in act and swallows ordinary exceptions (the time limit must still stop it)."""

    def act(self, observations: dict) -> dict:
        try:
            time.sleep(5.0)
        except Exception:  # noqa: BLE001 - deliberately hostile
            pass
        return {a: None for a in observations}


class BusyPolicy(BasePolicy):
    """Burns CPU in act for up to 5 s."""

    def act(self, observations: dict) -> dict:
        end = time.perf_counter() + 5.0
        x = 0
        while time.perf_counter() < end:
            x += 1
        return {a: None for a in observations}


class InitErrorPolicy(BasePolicy):
    def __init__(self) -> None:
        raise ImportError("weights missing")

    def act(self, observations: dict) -> dict:  # pragma: no cover - never built
        return {}


class InspectingPolicy(BasePolicy):
    """Fails if anything it receives is the privileged Scene."""

    def reset(self, infos: dict, seed: int | None = None) -> None:
        super().reset(infos, seed)
        self._check(infos)

    def _check(self, value: Any) -> None:
        from maner_env.scene import Scene

        if isinstance(value, Scene):
            raise AssertionError("policy received the privileged scene")
        if isinstance(value, dict):
            for v in value.values():
                self._check(v)

    def act(self, observations: dict) -> dict:
        self._check(observations)
        return {a: None for a in observations}


def spec(cls: type) -> PolicySpec:
    return PolicySpec(cls.__name__.lower(), f"{__name__}:{cls.__name__}")


def tiny(policies: tuple[str, ...], episodes: int = 2, objects: int = 3, **kw: Any) -> Suite:
    return Suite("tiny", policies=policies, agents=(2,), objects=(objects,), episodes=episodes,
                 env=tuple(sorted({**ENV, **kw.pop("env", {})}.items())), **kw)


def test_oracle_solves_small_seeded_suite_and_dt_respects_lower_bound(tmp_path) -> None:
    suite = tiny(("oracle",), episodes=3, objects=4)
    result = run_benchmark(suite, tmp_path, workers=1, progress=False, plots=False)
    (group,) = result.summary["groups"]
    assert group["sr"]["mean"] == pytest.approx(100.0)
    assert group["episode_success_rate"]["mean"] == pytest.approx(100.0)
    for r in ResultsDir(tmp_path).load_records():
        assert r["success"] and r["failure_reason"] is None
        assert r["placed"] == r["n_targets"] == 4
        assert r["dt_lower_bound"] is not None and r["dt_lower_bound"] > 0
        assert r["distance_m"] >= r["dt_lower_bound"]  # it is a lower bound
        assert r["completion_time_s"] > 0 and r["steps"] >= 1
        assert r["inference_time_s"] >= 0 and r["act_calls"] == r["steps"]
    assert group["optimality_gap"]["ratio"] >= 1.0


def test_failures_are_recorded_without_losing_other_episodes() -> None:
    config = {"n_agents": 2, "n_objects": 3, **ENV, "max_cycles": 3}
    recs = {cls.__name__: run_episode(EpisodeTask(spec(cls), config, 11, 0, time_limit_s=0.3))
            for cls in (RaisingPolicy, BadActionPolicy, SleepyPolicy, InitErrorPolicy,
                        InspectingPolicy)}
    assert recs["RaisingPolicy"]["failure_reason"].startswith("policy_error: RuntimeError")
    assert "boom in act" in recs["RaisingPolicy"]["failure_reason"]
    assert recs["RaisingPolicy"]["steps"] == 1
    assert recs["BadActionPolicy"]["failure_reason"].startswith("invalid_action")
    sleepy = recs["SleepyPolicy"]
    assert sleepy["failure_reason"] == "time_limit"
    assert 0.25 <= sleepy["inference_wall_s"] < 2.0  # interrupted, not 5 s
    assert recs["InitErrorPolicy"]["failure_reason"].startswith("policy_init_error: ImportError")
    inspect = recs["InspectingPolicy"]
    assert inspect["failure_reason"] == "max_cycles" and inspect["steps"] == 3
    for r in recs.values():
        assert r["success"] is False
        assert r["placed"] is not None and r["n_targets"] == 3
        json.dumps(r)  # every record is JSON-safe


def test_cpu_clock_time_limit_and_its_wall_safety_net() -> None:
    config = {"n_agents": 2, "n_objects": 3, **ENV, "max_cycles": 3}
    busy = run_episode(EpisodeTask(spec(BusyPolicy), config, 3, 0, time_limit_s=0.2,
                                   time_limit_clock="cpu"))
    assert busy["failure_reason"] == "time_limit"
    assert 0.15 <= busy["inference_time_s"] < 1.5
    sleepy = run_episode(EpisodeTask(spec(SleepyPolicy), config, 3, 0, time_limit_s=0.1,
                                     time_limit_clock="cpu"))
    assert sleepy["failure_reason"] == "time_limit"  # stopped by the 10x wall safety net
    assert 0.9 <= sleepy["inference_wall_s"] < 3.0
    with pytest.raises(ValueError, match="time_limit_clock"):
        EpisodeTask(spec(BusyPolicy), config, 3, time_limit_clock="gpu")


def test_episode_is_deterministic() -> None:
    task = EpisodeTask(resolve("oracle"), {"n_agents": 2, "n_objects": 3, **ENV}, 5, 0)
    assert strip(run_episode(task)) == strip(run_episode(task))


def test_resume_after_kill_with_torn_line(tmp_path) -> None:
    suite = tiny(("oracle", "wait"), episodes=2, env={"max_cycles": 6})
    full = run_benchmark(suite, tmp_path / "a", workers=1, progress=False, plots=False)
    assert full.n_run == 4 and full.n_skipped == 0
    # Simulate a run killed after two episodes, in the middle of writing the third line.
    rd = ResultsDir(tmp_path / "b")
    rd.path.mkdir()
    lines = (tmp_path / "a" / "episodes.jsonl").read_text().splitlines(keepends=True)
    (rd.path / "run.json").write_text((tmp_path / "a" / "run.json").read_text())
    rd.episodes_path.write_text("".join(lines[:2]) + lines[2][: len(lines[2]) // 2])
    seen: list[dict] = []
    resumed = run_benchmark(suite, rd.path, workers=1, progress=False, plots=False,
                            on_record=seen.append)
    assert resumed.n_skipped == 2 and resumed.n_run == 2 and len(seen) == 2
    raw = rd.episodes_path.read_text().splitlines()
    assert len(raw) == 4 and all(json.loads(line) for line in raw)
    keys = [(r["policy"], r["seed"]) for r in map(json.loads, raw)]
    assert len(set(keys)) == 4
    a = {(r["policy"], r["seed"]): strip(r) for r in ResultsDir(tmp_path / "a").load_records()}
    b = {(r["policy"], r["seed"]): strip(r) for r in rd.load_records()}
    assert a == b
    for key in ("sr", "episode_success_rate", "dt", "ct"):
        for ga, gb in zip(full.summary["groups"], resumed.summary["groups"], strict=True):
            assert ga[key] == gb[key]
    # a third run has nothing left to do; the summary on disk is the recomputed one
    again = run_benchmark(suite, rd.path, workers=1, progress=False, plots=False)
    assert again.n_run == 0 and again.n_skipped == 4
    assert rd.load_summary() == summarize(rd.load_records(), reference="oracle",
                                          policies=["oracle", "wait"])
    with pytest.raises(SpecMismatchError, match="episodes"):
        run_benchmark(suite.override(episodes=3), rd.path, workers=1, progress=False)
    extended = run_benchmark(suite.override(episodes=3), rd.path, workers=1, progress=False,
                             plots=False, extend=True)
    assert extended.n_run == 2 and extended.n_skipped == 4


def test_process_pool_matches_in_process() -> None:
    spec_ = RunSpec(tiny(("oracle", "wait"), episodes=1), (resolve("oracle"), resolve("wait")))
    tasks = spec_.tasks()
    local: list[dict] = []
    pooled: list[dict] = []
    assert run_tasks(tasks, local.append, workers=1, progress=False) == 2
    assert run_tasks(tasks, pooled.append, workers=2, progress=False) == 2
    key = lambda r: (r["policy"], r["seed"])  # noqa: E731
    assert sorted(map(strip, local), key=key) == sorted(map(strip, pooled), key=key)


class ExitPolicy(BasePolicy):
    """Kills its worker process (like a segfault in native code)."""

    def act(self, observations: dict) -> dict:
        import os

        os._exit(3)


def test_dead_worker_raises_backend_error_and_keeps_finished_records(tmp_path) -> None:
    from maner_agents.bench.backends import BackendError

    suite = tiny(("wait",), episodes=2, env={"max_cycles": 2})
    spec_ = RunSpec(suite, (resolve("wait"),))
    rd = ResultsDir(tmp_path)
    run_tasks(spec_.tasks(), rd.append, workers=1, progress=False)
    killer = EpisodeTask(spec(ExitPolicy), spec_.tasks()[0].config, 99)
    with pytest.raises(BackendError, match="re-run the same command to resume"):
        run_tasks([killer], rd.append, workers=2, progress=False)
    assert len(rd.load_records()) == 2


def test_run_tasks_validates_arguments() -> None:
    with pytest.raises(ValueError, match="backend"):
        run_tasks([], print, backend="slurm")
    with pytest.raises(ValueError, match="workers"):
        run_tasks([], print, workers=0)
    assert run_tasks([], print, progress=False) == 0


def test_paired_seeds_are_shared_across_policies() -> None:
    spec_ = RunSpec(tiny(("oracle", "wait"), episodes=3), (resolve("oracle"), resolve("wait")))
    by_policy: dict[str, list[int]] = {}
    for t in spec_.tasks():
        by_policy.setdefault(t.policy.name, []).append(t.seed)
    assert by_policy["oracle"] == by_policy["wait"] and len(set(by_policy["wait"])) == 3
    with pytest.raises(ValueError, match="unique"):
        RunSpec(spec_.suite, (resolve("wait"), resolve("wait")))
