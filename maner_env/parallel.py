"""Multi-robot object rearrangement as a native PettingZoo ``ParallelEnv``.

``M`` disc robots rearrange ``N`` coloured objects in a cluttered square arena seen from above
(paper MANER, section IV-A). Each macro-step every robot either waits or picks one object and
places it somewhere; the multi-agent planner σ plans all robots jointly, pymunk executes the
plans, and the step lasts until the slowest robot is done. The episode is solved when every
target holds an object of its colour (same-coloured objects are interchangeable).

Agents
    ``possible_agents = ["robot_0", ..., "robot_{M-1}"]``; all act every step; all leave
    ``agents`` together when the episode terminates or is truncated.

Observation space (per agent, the same object on every call)
    ``Dict({"current": Box(0, 255, (S, S, 3), uint8), "target": Box(0, 255, (S, S, 3), uint8),
    "pose": Box(-inf, inf, (3,), float32)})``: the top-down RGB image of the current scene
    ``Z_t`` (robots drawn with ID-ring colours, see :mod:`maner_env.render`), the target image
    ``Z_T`` (objects at their targets, no robots), and the robot's own odometry ``(x, y, theta)``
    in metres/radians. Every agent gets its own copy of the (shared) images. With the image
    knobs (``image_noise``, ``blur``, ``lighting``) both images are degraded: the lighting field
    is drawn once per episode, the target image is noised once at reset, the current image at
    every step. With ``odometry_drift`` = sigma each robot's pose error is a seeded random walk:
    a macro-step in which the robot drove ``d`` metres adds ``N(0, (sigma d)^2)`` per axis (m)
    and in heading (rad), i.e. sigma metres (radians) of error per metre driven.

Action space (per agent, the same object on every call)
    ``Dict({"mode": Discrete(2), "pick": Box(0, S, (2,), float32),
    "place": Box(0, S, (2,), float32)})``: ``mode`` 0 = wait, 1 = pick-place; points in image
    pixels ``(u, v)`` = (column, row). Also accepted: a length-4 array ``(pick_u, pick_v,
    place_u, place_v)``, ``None`` or :func:`maner_env.actions.wait_action` ``()`` for wait;
    agents missing from the action dict wait. Malformed actions (wrong type/shape, NaN/inf,
    out of ``[0, S]``, unknown agent) raise ``ValueError`` before anything changes.

Macro-step semantics (per robot, in robot-index order; the outcome is
``infos[agent]["action_status"]``, with ``"plan_reason"``, ``"step_distance_m"`` and
``"step_duration_s"`` beside it)
    1. ``"wait"``: the robot asked to wait.
    2. Pixel points are converted to metres with the episode's **true** camera. The pick point
       selects the floor object whose centre is nearest, if within ``object_radius + 2 px``;
       otherwise ``"no_object"``. An object already claimed by a lower-index robot:
       ``"object_taken"``.
    3. A place point whose object disc would overlap a static obstacle, leave the arena, overlap
       another floor object (the robot's own object excepted) or another robot's accepted place
       point, or that lies under a robot (closer than ``radius + object_radius + PLAN_MARGIN``
       to any robot's centre, the placing robot included): ``"place_blocked"``.
    4. One σ call (:func:`maner_env.planning.plan`) plans every active robot jointly: goals
       ``[reach region of the object, reach region of the place point]`` (free cells between
       ``radius + object_radius`` and ``RobotSpec.reach`` from the point), dwell
       ``[pick_duration, place_duration]``; waiting robots have no goals and are avoided.
       Grid, radii, goals and the place rule come from :mod:`maner_env.rules` (public: agents
       that predict σ call the same functions).
       Planning grid: static occupancy ∪ footprints of all floor objects ∪ footprints of all
       accepted place points (robots cannot drive over objects), inflated by the robot radius
       plus :data:`PLAN_MARGIN` (the margin is dropped for a robot it would wall in; a robot's
       own object is left out when it walls that robot in, since it leaves the floor at the
       pick). σ runs with the deterministic expansion budget ``planner_budget``, no wall-clock
       limit, ``partial=True``: a robot it cannot plan waits with ``"plan_failed"``
       (``infos[agent]["plan_reason"]`` says why). Robots whose goals are walled off by robots
       that wait this step fail the same way without a search.
    5. pymunk executes the plans (:mod:`maner_env.physics`): a pick happens at the end of the
       pick dwell if the robot really is within reach (else ``"pick_missed"``), the place at the
       end of the place dwell: ``"placed"``, or ``"placed_nearby"`` when the robot ended out of
       reach of the place point or the spot was taken (the object goes to the nearest free
       spot within reach).
    The step lasts until the slowest robot finishes (completion time CT adds this duration);
    distance driven DT is the robots' physical path length.

Rewards (per agent, Python floats)
    ``r_i = (placed_after - placed_before) - 0.01 * d_i``: the *team* change in matched targets
    (+1 per target newly matched, -1 per target that lost its match, one-to-one same-colour
    matching within ``success_tol``, :mod:`maner_env.matching`) minus :data:`DISTANCE_PENALTY`
    per metre driven by robot ``i`` in the step.

Termination and truncation
    Terminated when every target is matched; truncated after ``max_cycles`` macro-steps.
    Episode-end ``infos[agent]`` (only then, never wall-clock time): ``placed``, ``n_targets``,
    ``success``, ``distance_m`` (all robots), ``completion_time_s``, ``collisions`` (robot-robot,
    robot-object and robot-obstacle contacts started; ``collisions_by_kind`` splits them),
    ``plan_failures`` (robot-steps that
    ended ``"plan_failed"``), ``steps``, and the move accounting below.

Move accounting (episode-end ``infos[agent]``; :func:`maner_env.actions.move_outcome`)
    A *pick-place attempt* is a robot-step whose action was not a wait. Each attempt adds one
    to exactly one of the robot's counters:

    ``moves_to_target``
        The object was picked and put down (``"placed"`` or ``"placed_nearby"``) and at the end
        of the macro-step satisfies a target of its colour: the env's one-to-one matching within
        ``success_tol`` (:func:`~maner_env.matching.match_targets`, the rule behind ``placed``)
        pairs it with a target. An object within ``success_tol`` of a target that the matching
        gives to another object of its colour does not count.
    ``moves_elsewhere``
        The object was picked and put down but ends matched to no target: parking, relocation,
        a ``"placed_nearby"`` that missed its target.
    ``moves_failed``
        Nothing was moved: no pick (``"no_object"``, ``"object_taken"``, ``"plan_failed"``,
        ``"pick_missed"``) or no placement (``"place_blocked"``). A picked object is always put
        down within its step, so a pick without a placement does not occur.

    Two counters split these by where the object was at the start of the step:
    ``moves_off_target`` is the part of ``moves_elsewhere`` whose object satisfied a target
    then (a move that took an already-placed object off its target, a regress of ``placed``
    unless another object takes that target in the same step); ``moves_retarget`` is the part
    of ``moves_to_target`` whose object satisfied a target then (an already-placed object moved
    onto another target or back onto its own: on a target, but no progress). So
    ``moves_to_target - moves_retarget`` counts the moves that put an object onto a target it
    did not satisfy before. "At the end of the macro-step" means after every robot of the step is
    done: an object that another robot's body pushes later in the step counts where it ends;
    objects pushed without being picked are not moves. So per robot
    ``moves_to_target + moves_elsewhere + moves_failed`` = its pick-place attempts =
    ``steps - action_status_counts["wait"]``, where ``action_status_counts`` maps each of
    :data:`ACTION_STATUSES` (zeros included) to the robot's number of macro-steps with that
    status (summing to ``steps``).

    These keys are the agent's own counts. The team totals, the same in every agent's info and
    in :meth:`RearrangeParallelEnv.episode_metrics`, are ``team_moves_to_target``,
    ``team_moves_elsewhere``, ``team_moves_failed``, ``team_moves_off_target``,
    ``team_moves_retarget`` (sums over the robots) and ``team_action_status_counts`` (summing
    to ``steps * n_agents``).
    :meth:`RearrangeParallelEnv.move_counts` reads them at any time.

Reset
    ``reset(seed, options)``: ``options={"scene": scene}`` starts from a copy of a given
    :class:`~maner_env.scene.Scene` instead of a generated one, after
    :func:`~maner_env.scene.validate_scene` (finite positions, bodies inside the arena and out
    of the obstacles, matching colours; ``ValueError`` otherwise). Other ``options`` keys raise
    ``ValueError`` (except ``"options"``, PettingZoo's API-test probe, which is ignored).
    ``infos[agent]`` holds
    ``"camera"`` (the :class:`~maner_env.camera.Camera`; with ``camera_error`` a seeded
    perturbed estimate of the true one), ``"agent_index"``, ``"robot"`` (the
    :class:`~maner_env.robot.RobotSpec`) and ``"config"`` (the config dict).

Privileged ground truth
    ``env.unwrapped.scene`` is the true :class:`~maner_env.scene.Scene` (robots, objects,
    targets, obstacles in metres). Policies under evaluation must not read it; only explicit
    oracles (e.g. ``examples/quickstart.py``) do.

Determinism
    Same seed + same actions -> identical observations, rewards and infos, in any process and
    across a pickle round-trip: every random draw comes from ``np.random.Generator`` streams
    spawned from the reset seed, and the physics world is rebuilt from the scene every step.

Arguments
    The :class:`~maner_env.config.EnvConfig` keywords (``n_agents``, ``n_objects``,
    ``n_obstacles``, ``arena_size``, ``task``, ``image_size``, ``max_cycles``, ``render_mode``,
    the noise knobs, ``planner_budget``, ...), or ``config=EnvConfig(...)``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from maner_env.actions import MOVE_KINDS, MacroAction, make_action_space, move_outcome, parse_action
from maner_env.camera import Camera
from maner_env.config import EnvConfig
from maner_env.generator import generate_scene
from maner_env.matching import MatchResult, match_targets
from maner_env.physics import COLLISION_KINDS, PhysicsWorld, PickPlace
from maner_env.planning import GridMap
from maner_env.render import SceneRenderer, apply_image_noise, lighting_field
from maner_env.rules import (  # noqa: F401  (re-exported: public names of this module)
    OBJECT_FOOTPRINT_PAD,
    PICK_TOLERANCE_PX,
    PLAN_MARGIN,
    START_SHRINK_MAX,
    PlaceRule,
    connected,
    disc_cells,
    disc_centre_cells,
    discs_hit_blocked,
    goal_min_distance,
    pick_place_goals,
    pick_tolerance_px,
    planning_blocked,
    planning_grid,
    reach_region,
    robot_reason,
    scene_planning_blocked,
    scene_planning_grid,
    select_pick_object,
    start_clearance,
    start_pinned,
    step_goals,
    under_robot_distance,
)
from maner_env.scene import Scene, validate_scene

DISTANCE_PENALTY = 0.01
"""Reward per metre driven by a robot (subtracted)."""

ACTION_STATUSES: tuple[str, ...] = (
    "wait", "no_object", "object_taken", "place_blocked", "plan_failed", "pick_missed",
    "placed", "placed_nearby",
)
"""Every value ``infos[agent]["action_status"]`` can take."""

RESET_OPTIONS: tuple[str, ...] = ("scene",)
"""Keys ``reset(options=...)`` accepts (any other key raises ``ValueError``, except the
``"options"`` key with which PettingZoo's API tests probe the signature: it is ignored)."""

_API_TEST_PROBE = "options"  # pettingzoo.test.{parallel,api}_test: reset(options={"options": 1})

_STREAMS = ("scene", "physics", "image", "odometry", "camera", "planner")


@dataclass
class _Claim:
    """An accepted pick-place request of one robot during a step."""

    robot: int
    obj: int
    place_xy: np.ndarray


class RearrangeParallelEnv(ParallelEnv):
    """Multi-robot rearrangement, PettingZoo parallel API (see the module docstring).

    Parameters
    ----------
    config : EnvConfig, optional
        A ready config; mutually exclusive with keyword arguments.
    **kwargs
        :class:`~maner_env.config.EnvConfig` keywords.
    """

    metadata: dict[str, Any] = {
        "name": "maner_rearrange_v0",
        "render_modes": ["rgb_array"],
        "render_fps": 2,
        "is_parallelizable": True,
    }

    def __init__(self, config: EnvConfig | None = None, **kwargs: Any) -> None:
        if config is not None:
            if kwargs:
                raise ValueError("pass either config=EnvConfig(...) or keywords, not both")
            if not isinstance(config, EnvConfig):
                raise ValueError(f"config must be an EnvConfig, got {type(config).__name__}")
            self.config = config
        else:
            self.config = EnvConfig.from_kwargs(**kwargs)
        cfg = self.config
        self.render_mode: str | None = cfg.render_mode
        self.possible_agents: list[str] = [f"robot_{i}" for i in range(cfg.n_agents)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        s = cfg.image_size
        self._observation_spaces = {a: make_observation_space(s) for a in self.possible_agents}
        self._action_spaces = {a: make_action_space(s) for a in self.possible_agents}
        m, n = cfg.n_agents, cfg.n_objects
        self.state_space = spaces.Box(-1.0, 1.0, (4 * m + 10 * n,), np.float32)
        self.scene: Scene | None = None
        self.camera: Camera | None = None
        self.estimated_camera: Camera | None = None
        self.renderer: SceneRenderer | None = None
        self._master: np.random.Generator | None = None
        self._rngs: dict[str, np.random.Generator] = {}
        self.frame_callback: Callable[[np.ndarray, float], None] | None = None
        """Optional ``f(frame, t)`` receiving side-by-side frames during execution (videos)."""
        self.frame_interval: float = 0.5
        """Simulated seconds between frames passed to :attr:`frame_callback`."""

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Dict:
        """The observation space of ``agent`` (the same object on every call)."""
        return self._observation_spaces[self._check_agent(agent)]

    def action_space(self, agent: str) -> spaces.Dict:
        """The action space of ``agent`` (the same object on every call)."""
        return self._action_spaces[self._check_agent(agent)]

    def _check_agent(self, agent: str) -> str:
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
        return agent

    # ------------------------------------------------------------------ reset
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, dict[str, Any]]]:
        """Start an episode; see the module docstring for ``options`` and the reset infos."""
        cfg = self.config
        scene_option = None
        if options is not None:
            if not isinstance(options, dict):
                raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
            unknown = sorted(map(str, set(options) - set(RESET_OPTIONS) - {_API_TEST_PROBE}))
            if unknown:
                raise ValueError(f"unknown reset option(s) {unknown}; allowed: "
                                 f"{list(RESET_OPTIONS)}")
            scene_option = options.get("scene")
            if scene_option is not None:
                self._check_scene(scene_option)
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ValueError(f"seed must be a non-negative int or None, got {seed!r}")
            self._master = np.random.default_rng(int(seed))
        elif self._master is None:
            self._master = np.random.default_rng()
        episode_seed = int(self._master.integers(2**63 - 1))
        children = np.random.SeedSequence(episode_seed).spawn(len(_STREAMS))
        self._rngs = {k: np.random.default_rng(c) for k, c in zip(_STREAMS, children, strict=True)}

        if scene_option is not None:
            scene = scene_option.copy()
        elif cfg.certified:  # redraw until a witness solves it in a copy (maner_env.certify)
            from maner_env.certify import certify_scene

            stream = self._rngs["scene"]
            scene = certify_scene(self, lambda: generate_scene(cfg, stream), stream)
        else:
            scene = generate_scene(cfg, self._rngs["scene"])
        self.scene = scene
        self.camera = Camera.for_arena(scene.arena_size, cfg.image_size)
        self.estimated_camera = self._perturbed_camera(self.camera)
        self.renderer = SceneRenderer(scene, self.camera)
        image_rng = self._rngs["image"]
        self._lighting = (lighting_field((cfg.image_size,) * 2, cfg.lighting, image_rng)
                          if cfg.lighting > 0 else None)
        self._target_obs = self._noisy(self.renderer.target())
        self._odometry = np.zeros((scene.n_robots, 3))
        self._match = match_targets(scene, tolerance=cfg.success_tol)
        self._placed = self._match.placed
        self._moves = np.zeros((scene.n_robots, len(MOVE_KINDS)), dtype=np.int64)
        self._status_counts = np.zeros((scene.n_robots, len(ACTION_STATUSES)), dtype=np.int64)
        self._steps = 0
        self._distance = np.zeros(scene.n_robots)
        self._time = 0.0
        self._collisions = dict.fromkeys(COLLISION_KINDS, 0)
        self._plan_failures = 0
        self.agents = self.possible_agents[:]
        base = {"camera": self.estimated_camera, "robot": scene.robot,
                "config": cfg.to_dict()}
        infos = {a: {**base, "agent_index": i} for i, a in enumerate(self.agents)}
        return self._observations(), infos

    def _check_scene(self, scene: Any) -> None:
        cfg = self.config
        if not isinstance(scene, Scene):
            raise ValueError(f"options['scene'] must be a Scene, got {type(scene).__name__}")
        if scene.n_robots != cfg.n_agents or scene.n_objects != cfg.n_objects:
            raise ValueError(
                f"options['scene'] has {scene.n_robots} robots and {scene.n_objects} objects; "
                f"this env is configured for n_agents={cfg.n_agents}, n_objects={cfg.n_objects}"
            )
        validate_scene(scene, name="options['scene']")  # finite, inside, out of obstacles

    def _perturbed_camera(self, camera: Camera) -> Camera:
        e = self.config.camera_error
        if e == 0:
            return camera
        rng = self._rngs["camera"]
        scale, rot = rng.normal(0.0, e, 2)
        scale = float(np.clip(scale, -0.5, 0.5))  # a camera scale stays in [0.5, 1.5] x true
        off = rng.normal(0.0, e * camera.image_size, 2)
        return Camera(
            camera.image_size,
            camera.pixels_per_meter * (1.0 + scale),
            (camera.offset[0] + float(off[0]), camera.offset[1] + float(off[1])),
            camera.theta + float(rot),
        )

    def _noisy(self, image: np.ndarray) -> np.ndarray:
        cfg = self.config
        if cfg.image_noise == 0 and cfg.blur == 0 and self._lighting is None:
            return np.array(image, copy=True)
        return apply_image_noise(image, rng=self._rngs["image"], noise_std=cfg.image_noise,
                                 blur=cfg.blur, lighting=0.0, field=self._lighting)

    def _observations(self) -> dict[str, dict[str, np.ndarray]]:
        assert self.scene is not None and self.renderer is not None
        current = self._noisy(self.renderer.current(self.scene))
        poses = self.scene.robot_poses + self._odometry
        poses[:, 2] = (poses[:, 2] + np.pi) % (2 * np.pi) - np.pi
        poses = poses.astype(np.float32)
        return {
            a: {"current": current.copy(), "target": self._target_obs.copy(),
                "pose": poses[self._index[a]].copy()}
            for a in self.agents
        }

    # ------------------------------------------------------------------ step
    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Execute one macro-step (see the module docstring)."""
        if self.scene is None or not self.agents:
            raise RuntimeError("call reset() before step() (the episode is over or not started)")
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict agent -> action, got "
                             f"{type(actions).__name__}")
        cfg = self.config
        size = cfg.image_size
        parsed: dict[int, MacroAction] = {}
        for agent, action in actions.items():
            if agent not in self._index:
                raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
            if agent not in self.agents:
                if action is None:
                    continue
                raise ValueError(f"agent {agent!r} is not active")
            act = parse_action(agent, action, size)
            if act is not None:
                parsed[self._index[agent]] = act

        scene = self.scene
        m = scene.n_robots
        status = ["wait"] * m
        reasons = [""] * m
        claims = self._claims(parsed, status)
        before = self._placed
        report = self._execute(claims, status, reasons)
        self._steps += 1
        duration = report.duration if report is not None else 0.0
        self._time += duration
        if report is None and self.frame_callback is not None and self.renderer is not None:
            self.frame_callback(self.renderer.side_by_side(scene), self._time)
        step_distance = report.distance if report is not None else np.zeros(m)
        self._distance += step_distance
        if report is not None:
            for k in COLLISION_KINDS:
                self._collisions[k] += report.collisions[k]
        self._plan_failures += status.count("plan_failed")
        self._update_odometry(step_distance)

        match = match_targets(scene, tolerance=cfg.success_tol)
        self._count_moves(claims, status, self._match, match)
        self._match = match
        placed = match.placed
        self._placed = placed
        terminated = placed == scene.n_objects
        truncated = (not terminated) and self._steps >= cfg.max_cycles
        agents = self.agents
        observations = self._observations()
        rewards = {a: float(placed - before) - DISTANCE_PENALTY * float(step_distance[i])
                   for i, a in enumerate(self.possible_agents) if a in agents}
        terminations = dict.fromkeys(agents, bool(terminated))
        truncations = dict.fromkeys(agents, bool(truncated))
        infos: dict[str, dict[str, Any]] = {}
        for i, a in enumerate(self.possible_agents):
            if a not in agents:
                continue
            infos[a] = {"action_status": status[i], "plan_reason": reasons[i],
                        "step_distance_m": float(step_distance[i]),
                        "step_duration_s": float(duration)}
            if terminated or truncated:
                infos[a].update(self.episode_metrics())
                infos[a].update(self.move_counts(i))
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    @property
    def placed(self) -> int:
        """Number of targets matched now."""
        return int(self._placed)

    def episode_metrics(self) -> dict[str, Any]:
        """The episode-end metrics (also put into the final ``infos``)."""
        assert self.scene is not None
        return {
            "placed": int(self._placed),
            "n_targets": int(self.scene.n_objects),
            "success": bool(self._placed == self.scene.n_objects),
            "distance_m": float(self._distance.sum()),
            "completion_time_s": float(self._time),
            "collisions": int(sum(self._collisions.values())),
            "collisions_by_kind": dict(self._collisions),
            "plan_failures": int(self._plan_failures),
            "steps": int(self._steps),
            **{f"team_{k}": v for k, v in self.move_counts().items()},
        }

    def move_counts(self, robot: int | None = None) -> dict[str, Any]:
        """Move accounting so far (module docstring, "Move accounting").

        Parameters
        ----------
        robot : int, optional
            Robot index; ``None`` gives the team totals.

        Returns
        -------
        dict
            ``moves_to_target``, ``moves_elsewhere``, ``moves_failed``, ``moves_off_target``,
            ``moves_retarget`` (ints) and ``action_status_counts`` (``{status: int}`` over
            :data:`ACTION_STATUSES`).
        """
        if self.scene is None:
            raise RuntimeError("call reset() before move_counts()")
        rows = slice(None) if robot is None else slice(int(robot), int(robot) + 1)
        moves = self._moves[rows].sum(axis=0)
        statuses = self._status_counts[rows].sum(axis=0)
        out: dict[str, Any] = {f"moves_{k}": int(v) for k, v in zip(MOVE_KINDS, moves,
                                                                    strict=True)}
        out["action_status_counts"] = {s: int(v) for s, v in zip(ACTION_STATUSES, statuses,
                                                                 strict=True)}
        return out

    def _count_moves(self, claims: list[_Claim], status: list[str], before: MatchResult,
                     after: MatchResult) -> None:
        """Add one macro-step to the move accounting (module docstring): ``before``/``after``
        are the env's matchings at the start and the end of the step."""
        moved = {c.robot: c.obj for c in claims}
        column = {k: i for i, k in enumerate(MOVE_KINDS)}
        for r, s in enumerate(status):
            self._status_counts[r, ACTION_STATUSES.index(s)] += 1
            j = moved.get(r, -1)
            hit = j >= 0
            for kind in move_outcome(s, hit and bool(before.object_target[j] >= 0),
                                     hit and bool(after.object_target[j] >= 0)):
                self._moves[r, column[kind]] += 1

    def _claims(self, parsed: dict[int, MacroAction], status: list[str]) -> list[_Claim]:
        """Resolve pick points to objects and check place points (steps 2-3 of the docstring)."""
        scene, camera = self.scene, self.camera
        assert scene is not None and camera is not None
        obj_uv = camera.world_to_pixel(scene.object_positions).reshape(-1, 2)
        tol_px = pick_tolerance_px(scene.robot, camera)
        rule = PlaceRule(scene)  # the env's place rule, margin 0 (maner_env.rules)
        taken: set[int] = set()
        claims: list[_Claim] = []
        for r in sorted(parsed):
            act = parsed[r]
            j = select_pick_object(obj_uv, act.pick, tol_px)
            if j < 0:
                status[r] = "no_object"
                continue
            if j in taken:
                status[r] = "object_taken"
                continue
            place = camera.pixel_to_world(np.asarray(act.place, dtype=np.float64))
            if not self._place_ok(rule, place, j, claims):
                status[r] = "place_blocked"
                continue
            taken.add(j)
            claims.append(_Claim(r, j, place))
        return claims

    @staticmethod
    def _place_ok(rule: PlaceRule, xy: np.ndarray, obj: int, claims: list[_Claim]) -> bool:
        """Step 3 of the module docstring: :meth:`maner_env.rules.PlaceRule.ok`."""
        claimed = np.array([c.place_xy for c in claims]).reshape(-1, 2)
        return bool(rule.ok(xy, obj, claimed)[0])

    def _execute(self, claims: list[_Claim], status: list[str], reasons: list[str]):
        """Plan the claims with σ and run them in physics (steps 4-5 of the docstring)."""
        scene = self.scene
        assert scene is not None
        cfg = self.config
        spec = scene.robot
        if not claims:
            return None
        starts = scene.robot_poses[:, :2].copy()
        query = step_goals(scene, starts, [(c.robot, c.obj, c.place_xy) for c in claims])
        for r, why in query.failed.items():
            status[r] = "plan_failed"
            reasons[r] = why
        grid, radii, goals, dwell = query.grid, query.radii, query.goals, query.dwell
        m = scene.n_robots
        planned = [c for c in claims if c.robot not in query.failed]
        if not planned:
            return None
        from maner_env.planning import plan  # σ (imported on first use; keeps import light)

        dwell_arr = np.empty(m, dtype=object)  # ragged per-robot lists, one entry per goal
        for i in range(m):
            dwell_arr[i] = dwell[i]
        try:
            result = plan(
                grid, starts, goals, [float(v) for v in radii], spec.max_speed, None,
                int(self._rngs["planner"].integers(2**31 - 1)),
                dwell=dwell_arr, max_expansions=cfg.planner_budget, partial=True,
            )
        except ValueError as exc:  # an input σ rejects: every robot of this step waits
            for c in planned:
                status[c.robot] = "plan_failed"
                reasons[c.robot] = f"planner rejected the query: {exc}"
            return None
        failed = set(int(r) for r in (result.failed_robots or ()))
        tasks: list[PickPlace] = []
        paths: list[np.ndarray | None] = [None] * m
        for c in planned:
            r = c.robot
            ok = (r not in failed and len(result.paths or ()) > r
                  and len(result.goal_times or ()) > r and len(result.goal_times[r]) >= 2)
            if not ok:
                status[r] = "plan_failed"
                reasons[r] = robot_reason(str(result.reason or "planner failed"), r)
                continue
            paths[r] = np.asarray(result.paths[r], dtype=np.float64)
            arrive_pick, arrive_place = (float(t) for t in result.goal_times[r][:2])
            tasks.append(PickPlace(r, c.obj, arrive_pick + spec.pick_duration,
                                   (float(c.place_xy[0]), float(c.place_xy[1])),
                                   arrive_place + spec.place_duration))
        if not tasks:
            return None
        world = PhysicsWorld(scene, self._rngs["physics"], cfg.execution_noise)
        duration = max(max(float(p[-1, 0]) for p in paths if p is not None),
                       max(t.place_time for t in tasks))
        on_frame = None
        if self.frame_callback is not None:
            sink, t0, renderer = self.frame_callback, self._time, self.renderer
            assert renderer is not None

            def on_frame(t: float) -> None:
                hidden = np.zeros(scene.n_objects, dtype=bool)
                carried = world.carried[world.carried >= 0]
                hidden[carried] = True
                sink(renderer.side_by_side(scene, hidden), t0 + t)

        report = world.execute(paths, tasks, duration, on_frame=on_frame,
                               frame_interval=self.frame_interval)
        for t in tasks:
            status[t.robot] = report.status.get(t.robot, "placed")
        return report

    def _planning_blocked(self, starts: np.ndarray, places: np.ndarray,
                          drop: set[int] | frozenset[int] = frozenset()) -> np.ndarray:
        """Blocked cells for σ this step (:func:`maner_env.rules.scene_planning_blocked`):
        static occupancy ∪ footprints of the floor objects not in ``drop`` and of the accepted
        place points, except object footprints a robot's planning disc already overlaps."""
        assert self.scene is not None
        return scene_planning_blocked(self.scene, places, sorted(drop), starts)

    def _planning_grid(self, starts: np.ndarray, places: np.ndarray,
                       drop: set[int] | frozenset[int] = frozenset()
                       ) -> tuple[GridMap, np.ndarray]:
        """Occupancy for σ this step and a planning radius per robot
        (:func:`maner_env.rules.scene_planning_grid`; ``drop`` as in :meth:`_planning_blocked`)."""
        assert self.scene is not None
        return scene_planning_grid(self.scene, places, sorted(drop), starts)

    def _update_odometry(self, distance: np.ndarray) -> None:
        sigma = self.config.odometry_drift
        if sigma == 0:
            return
        std = sigma * np.maximum(distance, 0.0)
        noise = self._rngs["odometry"].standard_normal(self._odometry.shape)
        self._odometry += noise * std[:, None]

    # ------------------------------------------------------------------ state / render
    def state(self) -> np.ndarray:
        """Global ground-truth state vector (for centralised critics), in ``state_space``.

        Layout (float32, all in [-1, 1], ``L`` the arena side): per robot
        ``(x/L, y/L, cos theta, sin theta)``, then per object ``(x/L, y/L, one-hot colour[3])``,
        then per target ``(x/L, y/L, one-hot colour[3])``: ``4 M + 10 N`` values.
        """
        scene = self.scene
        if scene is None:
            raise RuntimeError("call reset() before state()")
        size = scene.arena_size
        poses = scene.robot_poses
        robots = np.column_stack([poses[:, :2] / size, np.cos(poses[:, 2]), np.sin(poses[:, 2])])
        eye = np.eye(3)

        def block(pos: np.ndarray, col: np.ndarray) -> np.ndarray:
            return np.column_stack([np.clip(pos / size, 0.0, 1.0), eye[col]])

        out = np.concatenate([
            np.clip(robots, -1.0, 1.0).ravel(),
            block(scene.object_positions, scene.object_colors).ravel(),
            block(scene.target_positions, scene.target_colors).ravel(),
        ])
        return out.astype(np.float32)

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the clean side-by-side image ``Z_t | Z_T`` (uint8 ``(S, 2S + 4, 3)``)."""
        if self.scene is None or self.renderer is None:
            raise RuntimeError("call reset() before render()")
        if self.render_mode is None:
            return None
        frame = self.renderer.side_by_side(self.scene)
        if self.render_mode == "human":
            _show(frame)
            return None
        return frame

    def close(self) -> None:
        """Release the episode's resources."""
        self.renderer = None


def make_observation_space(image_size: int) -> spaces.Dict:
    """The per-robot observation space for ``image_size x image_size`` images."""
    s = int(image_size)
    return spaces.Dict(
        {
            "current": spaces.Box(0, 255, (s, s, 3), np.uint8),
            "target": spaces.Box(0, 255, (s, s, 3), np.uint8),
            "pose": spaces.Box(-np.inf, np.inf, (3,), np.float32),
        }
    )


def _show(frame: np.ndarray) -> None:
    """Display a frame with matplotlib (``render_mode="human"``; lazy import)."""
    import matplotlib.pyplot as plt

    plt.figure("maner_env")
    plt.clf()
    plt.imshow(frame)
    plt.axis("off")
    plt.pause(0.001)
