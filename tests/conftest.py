"""Shared scene and config fixtures of the test suite.

Scene builders
    ``make_scene(arena, robots, objects, colors=None, targets=None, target_colors=None,
    obstacles=(), cell_size=0.05, ...)`` builds a :class:`~maner_env.scene.Scene` by hand, with
    the static occupancy rasterised by the env's own rule
    (:func:`maner_env.generator.rasterize`: a cell is blocked iff an obstacle covers its
    centre). ``obstacles`` holds :class:`~maner_env.scene.Obstacle` parts or ``(x0, y0, x1,
    y1)`` boxes (``box`` builds one). Robots are ``(x, y)`` or ``(x, y, theta)``.
``random_scene(seed, **config)``
    A generated scene (:func:`maner_env.generator.generate_scene`) of a small
    :class:`~maner_env.config.EnvConfig` (3 robots x 8 objects unless overridden).
``small_config``
    The small env keywords most tests run with (``image_size=96``, 2 robots x 4 objects).

Each fixture returns a plain function, so a test calls it as often as it needs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pytest

from maner_env.config import EnvConfig
from maner_env.generator import generate_scene, rasterize
from maner_env.palette import OBJECT_CLASS_RGB
from maner_env.scene import Obstacle, Scene

SMALL_ENV: dict[str, Any] = {"image_size": 96, "n_agents": 2, "n_objects": 4}


def _box(x0: float, y0: float, x1: float, y1: float) -> Obstacle:
    """An axis-aligned box obstacle (metres, counter-clockwise corners)."""
    return Obstacle("box", (np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float),))


def _build_scene(arena: float, robots: Sequence[Sequence[float]],
                 objects: Sequence[Sequence[float]], colors: Sequence[int] | None = None,
                 targets: Sequence[Sequence[float]] | None = None,
                 target_colors: Sequence[int] | None = None,
                 obstacles: Sequence[Obstacle | Sequence[float]] = (), cell_size: float = 0.05,
                 floor_gray: int = 190, task: str = "random", **extra: Any) -> Scene:
    obs = tuple(o if isinstance(o, Obstacle) else _box(*o) for o in obstacles)
    n = int(np.floor(arena / cell_size + 1e-9))
    rob = np.asarray(robots, dtype=float).reshape(len(robots), -1)
    if rob.shape[1] == 2:
        rob = np.column_stack([rob, np.zeros(len(rob))])
    obj = np.asarray(objects, dtype=float).reshape(-1, 2)
    col = (np.zeros(len(obj), np.int64) if colors is None
           else np.asarray(colors, dtype=np.int64).reshape(-1))
    tgt = obj.copy() if targets is None else np.asarray(targets, dtype=float).reshape(-1, 2)
    tcol = col.copy() if target_colors is None else np.asarray(target_colors, np.int64)
    return Scene(
        arena_size=float(arena), robot_poses=rob, object_positions=obj, object_colors=col,
        object_rgb=np.asarray(OBJECT_CLASS_RGB, np.uint8)[col],
        target_positions=tgt, target_colors=tcol.reshape(-1), obstacles=obs,
        occupancy=rasterize(obs, (n, n), cell_size), cell_size=float(cell_size),
        floor_gray=int(floor_gray), task=task, **extra,
    )


def _random_scene(seed: int, **config: Any) -> Scene:
    kw = {"n_agents": 3, "n_objects": 8, **config}
    return generate_scene(EnvConfig(**kw), np.random.default_rng(seed))


@pytest.fixture
def box() -> Callable[..., Obstacle]:
    """``box(x0, y0, x1, y1) -> Obstacle``."""
    return _box


@pytest.fixture
def make_scene() -> Callable[..., Scene]:
    """Hand-made scene builder (see the module docstring)."""
    return _build_scene


@pytest.fixture
def random_scene() -> Callable[..., Scene]:
    """``random_scene(seed, **EnvConfig keywords) -> Scene`` (generated, 3 x 8 by default)."""
    return _random_scene


@pytest.fixture
def small_config() -> dict[str, Any]:
    """Small env keywords (a fresh dict per test)."""
    return dict(SMALL_ENV)
