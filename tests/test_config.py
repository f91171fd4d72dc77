"""EnvConfig: defaults, validation of every keyword, round trips and per-episode sampling."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from maner_env.config import MIXED_TASK_PROBS, TASKS, EnvConfig, EpisodeSpec
from maner_env.robot import RobotSpec


def test_defaults_follow_the_paper() -> None:
    c = EnvConfig()
    assert c.n_agents == 3 and c.n_objects == 12
    assert c.n_obstacles_range == (5, 14)
    assert c.arena_size_range == (4.5, 5.5)
    assert c.task == "mixed" and c.image_size == 480
    assert c.max_cycles == 4 * c.n_objects
    assert c.render_mode is None
    for knob in ("image_noise", "blur", "lighting", "camera_error", "odometry_drift",
                 "execution_noise"):
        assert getattr(c, knob) == 0.0
    assert c.robot == RobotSpec()
    assert c.cell_size == 0.05 and c.success_tol == 0.1 and c.planner_budget > 0


def test_max_cycles_rule_and_explicit_value() -> None:
    assert EnvConfig(n_objects=7).max_cycles == 28
    assert EnvConfig(n_objects=7, max_cycles=5).max_cycles == 5


def test_frozen() -> None:
    c = EnvConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.n_agents = 2  # type: ignore[misc]


def test_to_dict_is_json_and_round_trips() -> None:
    c = EnvConfig(n_agents=2, n_obstacles=7, arena_size=(3.0, 4.0), task="sort", blur=1.5,
                  robot=RobotSpec(reach=0.5))
    d = json.loads(json.dumps(c.to_dict()))
    assert EnvConfig.from_kwargs(**d) == c
    assert set(d) == set(EnvConfig.keywords())


def test_numpy_scalars_and_lists_are_accepted() -> None:
    c = EnvConfig.from_kwargs(n_agents=np.int64(2), arena_size=[4.0, np.float64(5.0)],
                              n_obstacles=[3, 4], blur=np.float32(0.5))
    assert c.n_agents == 2 and isinstance(c.n_agents, int)
    assert c.arena_size == (4.0, 5.0) and c.n_obstacles == (3, 4)
    assert isinstance(c.blur, float)


NAN = float("nan")
BAD = [
    ("n_agents", 0), ("n_agents", 7), ("n_agents", 2.0), ("n_agents", True), ("n_agents", "3"),
    ("n_objects", 0), ("n_objects", 33), ("n_objects", 1.5), ("n_objects", None),
    ("n_obstacles", -1), ("n_obstacles", 21), ("n_obstacles", (6, 5)), ("n_obstacles", (1, 2, 3)),
    ("n_obstacles", (1.0, 2)), ("n_obstacles", "5"),
    ("arena_size", 1.9), ("arena_size", 10.5), ("arena_size", NAN), ("arena_size", math.inf),
    ("arena_size", (5.5, 4.5)), ("arena_size", (4.0, NAN)), ("arena_size", "5"),
    ("task", "stack"), ("task", None), ("task", 1),
    ("image_size", 63), ("image_size", 1025), ("image_size", 480.0),
    ("max_cycles", 0), ("max_cycles", 10**6), ("max_cycles", 2.5),
    ("render_mode", "human_ansi"), ("render_mode", 1),
    ("image_noise", -0.1), ("image_noise", NAN), ("blur", -1), ("blur", "x"),
    ("lighting", 1.5), ("lighting", -0.1), ("camera_error", -1e-3), ("camera_error", math.inf),
    ("odometry_drift", -1.0), ("odometry_drift", NAN), ("execution_noise", -0.5),
    ("planner_budget", 0), ("planner_budget", 1.5), ("planner_budget", 10**9),
    ("success_tol", 0.0), ("success_tol", 1.5), ("success_tol", NAN),
    ("cell_size", 0.0), ("cell_size", 0.5), ("cell_size", NAN),
    ("robot", {"radius": 0.2, "wheels": 2}), ("robot", "turtlebot"), ("robot", {"radius": -1.0}),
    ("certified", 1), ("certified", "yes"), ("certified", None),
]


@pytest.mark.parametrize(("name", "value"), BAD)
def test_bad_values_raise_naming_the_keyword(name: str, value: object) -> None:
    with pytest.raises(ValueError, match=name):
        EnvConfig.from_kwargs(**{name: value})


def test_every_keyword_has_a_bad_case() -> None:
    assert {name for name, _ in BAD} == set(EnvConfig.keywords())


@pytest.mark.parametrize(("name", "value"), [("n_agents", 9), ("arena_size", (3.0, 2.5)),
                                             ("lighting", 2.0)])
def test_direct_construction_validates_too(name: str, value: object) -> None:
    with pytest.raises(ValueError, match=name):
        EnvConfig(**{name: value})  # type: ignore[arg-type]


def test_error_names_the_allowed_range() -> None:
    with pytest.raises(ValueError, match=r"\[1, 6\]"):
        EnvConfig.from_kwargs(n_agents=9)
    with pytest.raises(ValueError, match=r"lo <= hi"):
        EnvConfig.from_kwargs(arena_size=(5.0, 4.0))


def test_unknown_keyword() -> None:
    with pytest.raises(ValueError, match="n_robots"):
        EnvConfig.from_kwargs(n_robots=3)


def test_sample_stays_within_ranges() -> None:
    c = EnvConfig(n_obstacles=(2, 4), arena_size=(3.0, 3.5), task="mixed")
    rng = np.random.default_rng(0)
    specs = [c.sample(rng) for _ in range(400)]
    assert all(isinstance(s, EpisodeSpec) for s in specs)
    obs = np.array([s.n_obstacles for s in specs])
    arena = np.array([s.arena_size for s in specs])
    assert obs.min() == 2 and obs.max() == 4  # inclusive ends are hit
    assert arena.min() >= 3.0 and arena.max() <= 3.5 and arena.std() > 0.1
    assert {s.task for s in specs} == set(TASKS)
    freq = np.array([sum(s.task == t for s in specs) for t in TASKS]) / len(specs)
    assert np.all(np.abs(freq - np.array(MIXED_TASK_PROBS)) < 0.08)
    assert all(s.n_agents == 3 and s.n_objects == 12 for s in specs)


def test_sample_fixed_values_and_determinism() -> None:
    c = EnvConfig(n_obstacles=6, arena_size=5.0, task="sort")
    s = c.sample(np.random.default_rng(1))
    assert (s.n_obstacles, s.arena_size, s.task) == (6, 5.0, "sort")
    a = EnvConfig().sample(np.random.default_rng(7))
    b = EnvConfig().sample(np.random.default_rng(7))
    assert a == b
    assert json.loads(json.dumps(a.to_dict()))["task"] == a.task


def test_sample_needs_a_generator() -> None:
    with pytest.raises(ValueError, match="rng"):
        EnvConfig().sample(np.random.RandomState(0))  # type: ignore[arg-type]
