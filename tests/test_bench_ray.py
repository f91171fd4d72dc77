"""The Ray backend gives the same episode records as the local backend."""

from __future__ import annotations

import pytest

from maner_agents.bench.backends import run_tasks
from maner_agents.bench.runner import MOVE_FIELDS, TIMING_FIELDS, RunSpec
from maner_agents.bench.suites import Suite
from maner_agents.registry import resolve

ray = pytest.importorskip("ray", reason="the optional 'ray' extra is not installed")



def test_ray_backend_matches_local_on_two_episodes() -> None:
    suite = Suite("ray2", policies=("oracle",), agents=(2,), objects=(3,), episodes=2,
                  env=(("arena_size", 5.5), ("image_size", 96), ("n_obstacles", [0, 3]),
                       ("task", "mixed")))
    tasks = RunSpec(suite, (resolve("oracle"),)).tasks()
    local: list[dict] = []
    run_tasks(tasks, local.append, workers=1, progress=False)
    remote: list[dict] = []
    try:
        run_tasks(tasks, remote.append, backend="ray", workers=1, progress=False)
    except Exception as exc:  # pragma: no cover - depends on the machine
        if "could not start or connect to Ray" in str(exc):
            pytest.skip(f"Ray cannot start here: {exc}")
        raise
    assert not ray.is_initialized()  # the backend shuts down the instance it started

    def strip(r: dict) -> dict:
        return {k: v for k, v in r.items() if k not in TIMING_FIELDS}

    key = lambda r: r["seed"]  # noqa: E731
    assert sorted(map(strip, local), key=key) == sorted(map(strip, remote), key=key)
    assert all(r["success"] for r in remote)
    for r in remote:  # the env's move accounting passes through Ray like every other field
        assert set(MOVE_FIELDS) <= set(r) and len(r["moves_by_robot"]) == 2
        assert r["moves_to_target"] > 0
