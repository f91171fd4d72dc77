"""One configuration object for every environment constructor.

:class:`EnvConfig` holds the keywords that ``maner_env.parallel_env(**kw)``, ``maner_env.env(**kw)``
and the Gymnasium central view accept. Some keywords are *ranges*: each episode draws concrete
values from them with :meth:`EnvConfig.sample`, which returns an :class:`EpisodeSpec`.

Defaults follow the paper's domain randomization (section IV-A):

==================  ===================  ========================================================
keyword             default              allowed
==================  ===================  ========================================================
``n_agents``        3                    int in [1, 6] (the palette has 6 robot ID colours)
``n_objects``       12                   int in [1, 32]
``n_obstacles``     (5, 14)              int or (lo, hi) ints in [0, 20], lo <= hi
``arena_size``      (4.5, 5.5)           float or (lo, hi) metres in [2, 10], lo <= hi
``task``            "mixed"              "shuffle", "sort", "random" or "mixed" (40/30/30)
``image_size``      480                  int in [64, 1024]
``max_cycles``      None -> 4 * n_objs   int in [1, 100000]; None = 4 * ``n_objects``
``render_mode``     None                 None, "rgb_array" or "human"
``image_noise``     0.0                  float in [0, 255]: std of additive Gaussian pixel noise
                                         (grey levels, 0-255 scale)
``blur``            0.0                  float in [0, 10]: Gaussian blur sigma in pixels
``lighting``        0.0                  float in [0, 1]: amplitude of the random illumination
                                         change (0.2 = gain/gradient of up to +-20 %)
``camera_error``    0.0                  float in [0, 0.2]: calibration error handed to policies:
                                         relative scale std, rotation std (rad) and offset std
                                         as a fraction of the image side (the scale error is
                                         clipped to +-50 %)
``odometry_drift``  0.0                  float in [0, 1]: std of the pose error accumulated per
                                         metre driven (m/m; heading rad/m)
``execution_noise`` 0.0                  float in [0, 0.1]: std in metres of the controller's
                                         tracking and placement error
``planner_budget``  200000               int in [1, 10**8]: node expansions per macro-step
``success_tol``     0.1                  float in (0, 1] metres: an object counts as placed when
                                         it lies within this distance of a same-coloured target
``cell_size``       0.05                 float in [0.01, 0.2] metres: occupancy-grid cell side
``robot``           RobotSpec()          a :class:`~maner_env.robot.RobotSpec`
``certified``       False                bool: every reset draws a scene that comes with a checked
                                         witness solution (:mod:`maner_env.certify`); False =
                                         the uncertified scenes of earlier releases, bit-identical
==================  ===================  ========================================================

``max_cycles`` rule: a macro-step lets every robot move one object, so ``n_objects`` macro-steps
suffice for one robot without clutter; relocating blockers at most triples that, hence the
default ``4 * n_objects`` leaves a reasonable policy room to finish with any number of robots.

All noise knobs are 0 (off) by default. Their *meaning* is defined here; the renderer
(:func:`maner_env.render.apply_image_noise`) and the physics/env modules apply them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from numbers import Integral, Real
from typing import Any

import numpy as np

from maner_env.palette import ROBOT_ID_RGB
from maner_env.robot import RobotSpec

#: Concrete task families a scene can have.
TASKS: tuple[str, ...] = ("shuffle", "sort", "random")

#: Everything the ``task`` keyword accepts.
TASK_CHOICES: tuple[str, ...] = (*TASKS, "mixed")

#: Probabilities with which ``task="mixed"`` draws ``TASKS`` (paper IV-B: 40/30/30).
MIXED_TASK_PROBS: tuple[float, ...] = (0.4, 0.3, 0.3)

#: Accepted ``render_mode`` values.
RENDER_MODES: tuple[str | None, ...] = (None, "rgb_array", "human")

MAX_AGENTS: int = len(ROBOT_ID_RGB)
MAX_OBJECTS: int = 32
MAX_OBSTACLES: int = 20
ARENA_RANGE: tuple[float, float] = (2.0, 10.0)
IMAGE_RANGE: tuple[int, int] = (64, 1024)
MAX_CYCLES_RANGE: tuple[int, int] = (1, 100_000)
PLANNER_BUDGET_RANGE: tuple[int, int] = (1, 10**8)
CELL_SIZE_RANGE: tuple[float, float] = (0.01, 0.2)
SUCCESS_TOL_RANGE: tuple[float, float] = (0.0, 1.0)

#: Allowed ``[0, hi]`` range of each noise knob. Beyond these a knob stops modelling a sensor or
#: an actuator (blur 10 px already merges every object with its neighbours, 10 cm of tracking
#: error is half a robot radius) and only costs time or produces non-finite values.
NOISE_RANGES: dict[str, tuple[float, float]] = {
    "image_noise": (0.0, 255.0),
    "blur": (0.0, 10.0),
    "lighting": (0.0, 1.0),
    "camera_error": (0.0, 0.2),
    "odometry_drift": (0.0, 1.0),
    "execution_noise": (0.0, 0.1),
}

_NOISE_KNOBS: tuple[str, ...] = tuple(NOISE_RANGES)


def _is_int(value: Any) -> bool:
    return isinstance(value, Integral) and not isinstance(value, bool)


def _is_real(value: Any) -> bool:
    return isinstance(value, Real) and not isinstance(value, bool)


def _check_int(name: str, value: Any, lo: int, hi: int) -> int:
    if not _is_int(value) or not (lo <= int(value) <= hi):
        raise ValueError(f"{name} must be an int in [{lo}, {hi}], got {value!r}")
    return int(value)


def _check_real(name: str, value: Any, lo: float, hi: float, *, lo_open: bool = False) -> float:
    if math.isfinite(hi):
        rng_txt = f"in {'(' if lo_open else '['}{lo:g}, {hi:g}]"
    else:
        rng_txt = f"{'>' if lo_open else '>='} {lo:g}"
    if not _is_real(value) or not math.isfinite(float(value)):
        raise ValueError(f"{name} must be a finite float {rng_txt}, got {value!r}")
    v = float(value)
    if (v <= lo if lo_open else v < lo) or v > hi:
        raise ValueError(f"{name} must be a float {rng_txt}, got {value!r}")
    return v


def _check_int_range(name: str, value: Any, lo: int, hi: int) -> int | tuple[int, int]:
    """Validate an int or an ``(lo, hi)`` pair of ints within ``[lo, hi]``."""
    if _is_int(value):
        return _check_int(name, value, lo, hi)
    if isinstance(value, (tuple, list)) and len(value) == 2:
        a = _check_int(f"{name}[0]", value[0], lo, hi)
        b = _check_int(f"{name}[1]", value[1], lo, hi)
        if a > b:
            raise ValueError(
                f"{name} must be (lo, hi) with lo <= hi in [{lo}, {hi}], got {value!r}"
            )
        return (a, b)
    raise ValueError(
        f"{name} must be an int or an (lo, hi) pair of ints in [{lo}, {hi}], got {value!r}"
    )


def _check_real_range(name: str, value: Any, lo: float, hi: float) -> float | tuple[float, float]:
    """Validate a float or an ``(lo, hi)`` pair of floats within ``[lo, hi]``."""
    if _is_real(value):
        return _check_real(name, value, lo, hi)
    if isinstance(value, (tuple, list)) and len(value) == 2:
        a = _check_real(f"{name}[0]", value[0], lo, hi)
        b = _check_real(f"{name}[1]", value[1], lo, hi)
        if a > b:
            raise ValueError(
                f"{name} must be (lo, hi) with lo <= hi in [{lo:g}, {hi:g}], got {value!r}"
            )
        return (a, b)
    raise ValueError(
        f"{name} must be a float or an (lo, hi) pair of floats in [{lo:g}, {hi:g}], got {value!r}"
    )


@dataclass(frozen=True)
class EpisodeSpec:
    """Concrete per-episode values drawn from an :class:`EnvConfig`'s ranges.

    Attributes
    ----------
    n_agents : int
        Number of robots.
    n_objects : int
        Number of objects (and of targets).
    n_obstacles : int
        Number of static obstacles.
    arena_size : float
        Side of the square arena in metres.
    task : str
        One of :data:`TASKS` (``"mixed"`` already resolved).
    """

    n_agents: int
    n_objects: int
    n_obstacles: int
    arena_size: float
    task: str

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python (JSON-safe) form."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class EnvConfig:
    """Validated configuration of the rearrangement environment (see the module docstring).

    Construct it directly or with :meth:`from_kwargs`; both validate every field and raise a
    ``ValueError`` that names the keyword and its allowed range. Range keywords keep the form
    they were given in (an int/float or a ``(lo, hi)`` tuple); use :attr:`n_obstacles_range`
    and :attr:`arena_size_range` for the normalised ``(lo, hi)`` form. ``max_cycles=None``
    resolves to ``4 * n_objects`` at construction (so ``dataclasses.replace`` keeps the resolved
    value; pass ``max_cycles=None`` again to re-derive it).
    """

    n_agents: int = 3
    n_objects: int = 12
    n_obstacles: int | tuple[int, int] = (5, 14)
    arena_size: float | tuple[float, float] = (4.5, 5.5)
    task: str = "mixed"
    image_size: int = 480
    max_cycles: int | None = None
    render_mode: str | None = None
    image_noise: float = 0.0
    blur: float = 0.0
    lighting: float = 0.0
    camera_error: float = 0.0
    odometry_drift: float = 0.0
    execution_noise: float = 0.0
    planner_budget: int = 200_000
    success_tol: float = 0.1
    cell_size: float = 0.05
    robot: RobotSpec = field(default_factory=RobotSpec)
    certified: bool = False

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        put("n_agents", _check_int("n_agents", self.n_agents, 1, MAX_AGENTS))
        put("n_objects", _check_int("n_objects", self.n_objects, 1, MAX_OBJECTS))
        put("n_obstacles", _check_int_range("n_obstacles", self.n_obstacles, 0, MAX_OBSTACLES))
        put("arena_size", _check_real_range("arena_size", self.arena_size, *ARENA_RANGE))
        if not isinstance(self.task, str) or self.task not in TASK_CHOICES:
            raise ValueError(f"task must be one of {TASK_CHOICES}, got {self.task!r}")
        put("image_size", _check_int("image_size", self.image_size, *IMAGE_RANGE))
        if self.max_cycles is None:
            put("max_cycles", 4 * self.n_objects)
        else:
            put("max_cycles", _check_int("max_cycles", self.max_cycles, *MAX_CYCLES_RANGE))
        if self.render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES}, got {self.render_mode!r}")
        for name in _NOISE_KNOBS:
            put(name, _check_real(name, getattr(self, name), *NOISE_RANGES[name]))
        put("planner_budget",
            _check_int("planner_budget", self.planner_budget, *PLANNER_BUDGET_RANGE))
        put("success_tol",
            _check_real("success_tol", self.success_tol, *SUCCESS_TOL_RANGE, lo_open=True))
        put("cell_size", _check_real("cell_size", self.cell_size, *CELL_SIZE_RANGE))
        if not isinstance(self.robot, RobotSpec):
            raise ValueError(f"robot must be a RobotSpec, got {type(self.robot).__name__}")
        if not isinstance(self.certified, (bool, np.bool_)):
            raise ValueError(f"certified must be a bool, got {self.certified!r}")
        put("certified", bool(self.certified))

    # ------------------------------------------------------------------ construction
    @classmethod
    def keywords(cls) -> tuple[str, ...]:
        """Names of every accepted keyword."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_kwargs(cls, **kw: Any) -> EnvConfig:
        """Build a config from keyword arguments (unknown keywords raise ``ValueError``).

        ``robot`` may also be given as a dict of :class:`RobotSpec` fields (the
        :meth:`to_dict` form), so ``EnvConfig.from_kwargs(**cfg.to_dict()) == cfg``.
        """
        known = cls.keywords()
        unknown = sorted(set(kw) - set(known))
        if unknown:
            raise ValueError(f"unknown keyword(s) {unknown}; allowed keywords are {list(known)}")
        robot = kw.get("robot")
        if isinstance(robot, dict):
            robot_fields = {f.name for f in fields(RobotSpec)}
            bad = sorted(set(robot) - robot_fields)
            if bad:
                raise ValueError(f"robot: unknown RobotSpec field(s) {bad}; allowed "
                                 f"{sorted(robot_fields)}")
            try:
                spec = RobotSpec(**robot)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"robot: {exc}") from exc
            kw = {**kw, "robot": spec}
        for name in ("n_obstacles", "arena_size"):
            if isinstance(kw.get(name), list):
                kw = {**kw, name: tuple(kw[name])}
        return cls(**kw)

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python (JSON-safe) form for results files; inverse of :meth:`from_kwargs`."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, RobotSpec):
                v = {rf.name: getattr(v, rf.name) for rf in fields(RobotSpec)}
            elif isinstance(v, tuple):
                v = list(v)
            out[f.name] = v
        return out

    # ------------------------------------------------------------------ ranges
    @property
    def n_obstacles_range(self) -> tuple[int, int]:
        """``(lo, hi)`` inclusive range of the number of obstacles."""
        v = self.n_obstacles
        return (v, v) if isinstance(v, int) else (int(v[0]), int(v[1]))

    @property
    def arena_size_range(self) -> tuple[float, float]:
        """``(lo, hi)`` range of the arena side in metres."""
        v = self.arena_size
        return (v, v) if isinstance(v, float) else (float(v[0]), float(v[1]))

    @property
    def max_arena_size(self) -> float:
        """Largest arena side this config can produce (e.g. to size fixed spaces)."""
        return self.arena_size_range[1]

    def sample(self, rng: np.random.Generator) -> EpisodeSpec:
        """Draw the concrete values of one episode.

        Parameters
        ----------
        rng : np.random.Generator
            Source of randomness (the episode's generator).

        Returns
        -------
        EpisodeSpec
            ``n_obstacles`` uniform over the inclusive int range, ``arena_size`` uniform over
            the float range, ``task`` resolved (``"mixed"`` draws 40/30/30).
        """
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        olo, ohi = self.n_obstacles_range
        alo, ahi = self.arena_size_range
        n_obstacles = int(rng.integers(olo, ohi + 1))
        arena = float(rng.uniform(alo, ahi)) if ahi > alo else alo
        if self.task == "mixed":
            task = TASKS[int(rng.choice(len(TASKS), p=MIXED_TASK_PROBS))]
        else:
            task = self.task
        return EpisodeSpec(self.n_agents, self.n_objects, n_obstacles, arena, task)
