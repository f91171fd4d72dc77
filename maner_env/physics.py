"""Physical execution of one macro-step: a pymunk world, a path-tracking controller, pick/place.

The world is top-down (no gravity). It holds

* static obstacles as static convex polygons (``Obstacle.parts``) and the arena border as four
  thick static segments whose inner faces lie on ``0`` and ``arena_size``;
* objects as light dynamic discs (radius ``RobotSpec.object_radius``) tied to the floor by a
  pivot joint with ``max_bias = 0`` and a bounded force: Coulomb floor friction, so a pushed
  object slides a little and stops (the standard pymunk top-down-friction construction, all in C);
* robots as heavy dynamic discs with infinite moment, driven by a low-level controller that
  tracks the planner's timed paths: ``v = v_ff(t) + k_p (p_ref(t) - p)``, clipped to the robot's
  hardware speed.

Execution noise (the config's ``execution_noise`` = sigma, metres of tracking and placement
error): wheel slip, i.e. seeded noise proportional to the commanded speed,
``v <- v + |v| * s * n`` with ``n ~ N(0, I_2)`` per robot and physics step, with ``s`` calibrated
so that the steady-state per-axis tracking error of a robot cruising at ``max_speed`` has standard
deviation sigma (``s = sigma * sqrt(1 - (1 - k_p dt)^2) / (max_speed * dt)``); and a placed object
lands at ``N(place point, sigma^2 I)`` instead of the exact place point. Slip can command more
than the hardware speed: such control periods are split into pymunk sub-steps of at most
``PhysicsParams.max_step_move`` metres, and after every period a body past the arena wall is
put back (``PhysicsParams.wall_tolerance``), so no noise lets a body through a wall.

A :class:`PhysicsWorld` is built from a :class:`~maner_env.scene.Scene` at the start of every
macro-step (a fresh ``pymunk.Space`` each time: pymunk keeps hidden contact caches, so a space
that lives across steps would make a pickled or re-created env diverge). Between macro-steps the
state of the world is exactly the scene: object velocities are zeroed when a step ends (floor
friction stops a pushed 0.1 m object within ~0.05 s anyway).

Metrics: distance driven (DT) is the summed length of the robot bodies' displacements, integrated
at every physics step; collisions are counted from pymunk's ``begin`` callbacks (a contact that
starts) for the pairs robot-robot, robot-object and robot-obstacle (walls included); a contact of
the same pair that restarts within ``collision_debounce`` seconds of separating is the same
collision.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pymunk

from maner_env.scene import Scene

ROBOT_TYPE = 1
"""pymunk collision type of robot shapes."""
OBJECT_TYPE = 2
"""pymunk collision type of (floor) object shapes."""
OBSTACLE_TYPE = 3
"""pymunk collision type of static obstacles and the arena walls."""

COLLISION_KINDS: tuple[str, ...] = ("robot_robot", "robot_object", "robot_obstacle")
"""Keys of :attr:`ExecutionReport.collisions`."""

_WALL_THICKNESS = 0.1

MAX_EXECUTION_NOISE = 1.0
"""Largest ``execution_noise`` (m) a :class:`PhysicsWorld` accepts (the env config allows less,
:data:`maner_env.config.NOISE_RANGES`); the sub-stepping keeps bodies out of walls up to it."""


@dataclass(frozen=True)
class PhysicsParams:
    """Numerical and controller constants of the physics execution.

    Attributes
    ----------
    dt : float
        Physics and control period in seconds (the controller runs once per physics step).
    position_gain : float
        Proportional gain ``k_p`` (1/s) on the position error ``p_ref(t) - p``.
    speed_headroom : float
        The commanded speed is clipped to ``speed_headroom * RobotSpec.max_speed``: the planner
        plans at the cruise speed (0.22 m/s) and the controller may use the TurtleBot3's
        hardware maximum (0.26 m/s, ratio ~1.18) to catch up with its reference.
    reach_tolerance : float
        Extra metres beyond ``RobotSpec.reach`` still accepted when a pick or place is checked
        against the robot's real position (tracking error of the controller).
    robot_mass, object_mass : float
        Masses in kg (a robot is ~50 times heavier than an object, so pushing an object barely
        deflects the robot).
    floor_friction : float
        Coulomb friction coefficient between objects and the floor (force ``mu * m * g``).
    contact_friction : float
        Friction between touching shapes.
    iterations : int
        pymunk solver iterations per step.
    collision_debounce : float
        A contact between the same robot and shape that starts again within this many seconds
        of their separation is not counted as a new collision.
    max_step_move : float
        A control period in which wheel slip commands a robot faster than the hardware limit
        ``speed_headroom * max_speed`` is split into equal pymunk sub-steps that move no robot
        further than this many metres, so no contact is stepped over (commands within the
        limit, e.g. all noise-free ones, are never split).
    wall_tolerance : float
        After every control period a body whose centre lies more than this many metres past
        the arena wall (centre closer than its radius to the border, minus the tolerance) is
        put back to that limit and its outward velocity removed: whatever the noise, nothing
        passes through the border (pymunk's contact slop, 1 mm, is within the tolerance).
    """

    dt: float = 0.1
    position_gain: float = 2.0
    speed_headroom: float = 1.18
    reach_tolerance: float = 0.05
    robot_mass: float = 10.0
    object_mass: float = 0.2
    floor_friction: float = 0.5
    contact_friction: float = 0.3
    iterations: int = 10
    collision_debounce: float = 1.0
    max_step_move: float = 0.01
    wall_tolerance: float = 0.002

    def __post_init__(self) -> None:
        if not (0.0 < self.dt <= 0.5):
            raise ValueError(f"PhysicsParams.dt must be in (0, 0.5] s, got {self.dt!r}")
        if not (0.0 < self.position_gain * self.dt < 1.0):
            raise ValueError(
                "PhysicsParams.position_gain * dt must be in (0, 1) for a stable controller, "
                f"got {self.position_gain!r} * {self.dt!r}"
            )
        if not (self.speed_headroom >= 1.0):
            raise ValueError(
                f"PhysicsParams.speed_headroom must be >= 1, got {self.speed_headroom!r}"
            )
        for name in ("reach_tolerance", "floor_friction", "contact_friction",
                     "collision_debounce", "wall_tolerance"):
            if not (getattr(self, name) >= 0.0):
                raise ValueError(f"PhysicsParams.{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("robot_mass", "object_mass", "max_step_move"):
            if not (getattr(self, name) > 0.0):
                raise ValueError(f"PhysicsParams.{name} must be > 0, got {getattr(self, name)!r}")
        if int(self.iterations) != self.iterations or self.iterations < 1:
            raise ValueError(
                f"PhysicsParams.iterations must be an int >= 1, got {self.iterations!r}"
            )


DEFAULT_PHYSICS = PhysicsParams()


@dataclass(frozen=True)
class PickPlace:
    """One robot's manipulation task inside a macro-step.

    Attributes
    ----------
    robot : int
        Robot index.
    obj : int
        Index of the object to pick (into ``Scene.object_positions``).
    pick_time : float
        Seconds after the start of the step at which the pick happens (end of the pick dwell).
    place_xy : tuple[float, float]
        Place point in metres.
    place_time : float
        Seconds after the start of the step at which the place happens (end of the place dwell).
    """

    robot: int
    obj: int
    pick_time: float
    place_xy: tuple[float, float]
    place_time: float


@dataclass
class ExecutionReport:
    """What happened during one :meth:`PhysicsWorld.execute`.

    Attributes
    ----------
    duration : float
        Requested duration in seconds (the simulation runs ``steps`` whole physics steps,
        ``steps * dt >= duration``).
    steps : int
        Physics steps taken.
    distance : np.ndarray
        ``(M,)`` metres driven by each robot during the step.
    collisions : dict[str, int]
        Contacts that started, by kind (:data:`COLLISION_KINDS`).
    robot_collisions : np.ndarray
        ``(M,)`` contacts that started involving each robot.
    status : dict[int, str]
        Outcome of each :class:`PickPlace` by robot: ``"placed"``, ``"placed_nearby"`` (the
        robot was not within reach of its place point at place time; the object was put down at
        the nearest free spot within reach towards it), ``"pick_missed"`` (not within reach of
        the object at pick time; nothing picked).
    placed_at : dict[int, tuple[float, float]]
        Where each placed object was put down, by robot.
    """

    duration: float
    steps: int
    distance: np.ndarray
    collisions: dict[str, int]
    robot_collisions: np.ndarray
    status: dict[int, str] = field(default_factory=dict)
    placed_at: dict[int, tuple[float, float]] = field(default_factory=dict)


def _pair_key(arbiter: pymunk.Arbiter) -> tuple[int, int]:
    a, b = arbiter.shapes
    return (id(a), id(b)) if id(a) < id(b) else (id(b), id(a))


def _count_begin(arbiter: pymunk.Arbiter, space: pymunk.Space, data: dict) -> None:
    """pymunk ``begin`` callback: count a contact that starts, unless the same two shapes
    separated less than ``debounce`` seconds ago (grazing jitter along an obstacle is one
    collision, not dozens)."""
    clock = data["clock"]
    last = clock["separated"].get(_pair_key(arbiter))
    if last is not None and clock["t"] - last < clock["debounce"]:
        return
    data["counts"][data["kind"]] += 1
    per_robot = data["per_robot"]
    index = data["robot_index"]
    for shape in arbiter.shapes:
        if shape.collision_type == ROBOT_TYPE:
            per_robot[index[shape.body]] += 1


def _note_separate(arbiter: pymunk.Arbiter, space: pymunk.Space, data: dict) -> None:
    """pymunk ``separate`` callback: remember when two shapes stopped touching."""
    clock = data["clock"]
    clock["separated"][_pair_key(arbiter)] = clock["t"]


class PhysicsWorld:
    """pymunk world of one macro-step, built from (and written back to) a :class:`Scene`.

    Parameters
    ----------
    scene : Scene
        Ground truth; :meth:`execute` updates ``scene.robot_poses`` and
        ``scene.object_positions`` in place.
    rng : np.random.Generator
        Source of the wheel-slip noise (only drawn from when ``execution_noise > 0``).
    execution_noise : float
        Metres of tracking and placement error (see the module docstring; 0 = exact execution).
    params : PhysicsParams
        Numerical constants.
    """

    def __init__(
        self,
        scene: Scene,
        rng: np.random.Generator,
        execution_noise: float = 0.0,
        params: PhysicsParams = DEFAULT_PHYSICS,
    ) -> None:
        if not (0.0 <= execution_noise <= MAX_EXECUTION_NOISE):
            raise ValueError(f"execution_noise must be a finite float in [0, "
                             f"{MAX_EXECUTION_NOISE:g}] metres, got {execution_noise!r}")
        self.scene = scene
        self.rng = rng
        self.execution_noise = float(execution_noise)
        self.params = params
        spec = scene.robot
        space = pymunk.Space()
        space.iterations = int(params.iterations)
        space.collision_slop = 1e-3  # metres; pymunk's default 0.1 is meant for pixel units
        space.damping = 1.0
        self.space = space

        static = space.static_body
        shapes: list[pymunk.Shape] = []
        for obstacle in scene.obstacles:
            for part in obstacle.parts:
                poly = pymunk.Poly(static, [tuple(map(float, v)) for v in np.asarray(part)])
                shapes.append(poly)
        half, size = _WALL_THICKNESS / 2, float(scene.arena_size)
        lo, hi = -half, size + half
        for a, b in (((lo, lo), (hi, lo)), ((hi, lo), (hi, hi)),
                     ((hi, hi), (lo, hi)), ((lo, hi), (lo, lo))):
            shapes.append(pymunk.Segment(static, a, b, half))
        for s in shapes:
            s.collision_type = OBSTACLE_TYPE
            s.friction = params.contact_friction
            s.elasticity = 0.0
        space.add(*shapes)

        self._command: list[tuple[float, float]] = [(0.0, 0.0)] * scene.n_robots
        self.robot_bodies: list[pymunk.Body] = []
        for x, y, _ in np.asarray(scene.robot_poses, dtype=np.float64):
            body = pymunk.Body(params.robot_mass, float("inf"))
            body.position = (float(x), float(y))
            shape = pymunk.Circle(body, spec.radius)
            shape.collision_type = ROBOT_TYPE
            shape.friction = params.contact_friction
            shape.elasticity = 0.0
            body.velocity_func = self._make_velocity_func(len(self.robot_bodies))
            space.add(body, shape)
            self.robot_bodies.append(body)
        self._robot_index = {b: i for i, b in enumerate(self.robot_bodies)}

        self.object_bodies: list[pymunk.Body] = []
        self._object_parts: list[tuple[pymunk.Shape, pymunk.Constraint]] = []
        gravity = 9.81
        for x, y in np.asarray(scene.object_positions, dtype=np.float64):
            moment = pymunk.moment_for_circle(params.object_mass, 0.0, spec.object_radius)
            body = pymunk.Body(params.object_mass, moment)
            body.position = (float(x), float(y))
            shape = pymunk.Circle(body, spec.object_radius)
            shape.collision_type = OBJECT_TYPE
            shape.friction = params.contact_friction
            shape.elasticity = 0.0
            joint = pymunk.PivotJoint(static, body, (0.0, 0.0), (0.0, 0.0))
            joint.max_bias = 0.0
            joint.max_force = params.floor_friction * params.object_mass * gravity
            space.add(body, shape, joint)
            self.object_bodies.append(body)
            self._object_parts.append((shape, joint))
        self.carried = np.full(scene.n_robots, -1, dtype=np.int64)
        self._on_floor = np.ones(scene.n_objects, dtype=bool)

        self.counts = dict.fromkeys(COLLISION_KINDS, 0)
        self._clock: dict[str, Any] = {"t": 0.0, "separated": {},
                                       "debounce": params.collision_debounce}
        self.robot_collisions = np.zeros(scene.n_robots, dtype=np.int64)
        for kind, other in (("robot_robot", ROBOT_TYPE), ("robot_object", OBJECT_TYPE),
                            ("robot_obstacle", OBSTACLE_TYPE)):
            space.on_collision(
                ROBOT_TYPE, other, begin=_count_begin, separate=_note_separate,
                data={"kind": kind, "counts": self.counts, "per_robot": self.robot_collisions,
                      "robot_index": self._robot_index, "clock": self._clock},
            )
        self._headings = np.asarray(scene.robot_poses, dtype=np.float64)[:, 2].copy()

    def _make_velocity_func(self, index: int) -> Callable[..., None]:
        # Chipmunk integrates positions with the velocity solved in the previous step, then
        # integrates velocities, then runs the contact solver. Setting a robot's commanded
        # velocity here (in place of velocity integration) lets the contact solver correct it
        # before it moves the body, so robots cannot be driven into obstacles.
        command = self._command

        def velocity_func(body: pymunk.Body, gravity: object, damping: float, dt: float) -> None:
            body.velocity = command[index]

        return velocity_func

    # ------------------------------------------------------------------ state access
    def robot_positions(self) -> np.ndarray:
        """``(M, 2)`` current robot centres in metres."""
        return np.array([tuple(b.position) for b in self.robot_bodies], dtype=np.float64)

    def object_positions(self) -> np.ndarray:
        """``(N, 2)`` object centres; a carried object is reported at its robot's centre."""
        pos = np.array([tuple(b.position) for b in self.object_bodies], dtype=np.float64)
        pos = pos.reshape(-1, 2)
        for r, j in enumerate(self.carried):
            if j >= 0:
                pos[j] = tuple(self.robot_bodies[r].position)
        return pos

    def sync_scene(self) -> None:
        """Write the robot poses and object positions back into ``self.scene``."""
        poses = np.empty((len(self.robot_bodies), 3), dtype=np.float64)
        poses[:, :2] = self.robot_positions().reshape(-1, 2)
        poses[:, 2] = self._headings
        self.scene.robot_poses = poses
        self.scene.object_positions = self.object_positions()

    # ------------------------------------------------------------------ pick / place
    def _pick(self, robot: int, obj: int) -> bool:
        spec, tol = self.scene.robot, self.params.reach_tolerance
        if not self._on_floor[obj] or self.carried[robot] >= 0:
            return False
        rp = np.asarray(tuple(self.robot_bodies[robot].position))
        op = np.asarray(tuple(self.object_bodies[obj].position))
        if np.hypot(*(rp - op)) > spec.reach + tol:
            return False
        body = self.object_bodies[obj]
        shape, joint = self._object_parts[obj]
        self.space.remove(body, shape, joint)
        self._on_floor[obj] = False
        self.carried[robot] = obj
        return True

    def spot_is_free(self, xy: np.ndarray, ignore_object: int = -1) -> bool:
        """Whether an object disc centred at ``xy`` overlaps no obstacle, wall, robot or object.

        Parameters
        ----------
        xy : np.ndarray
            ``(2,)`` candidate centre in metres.
        ignore_object : int
            Object index to leave out of the check (the one being placed).
        """
        ro = self.scene.robot.object_radius
        xy = np.asarray(xy, dtype=np.float64)
        if np.any(xy < ro) or np.any(xy > self.scene.arena_size - ro):
            return False
        skip = self._object_parts[ignore_object][0] if ignore_object >= 0 else None
        hits = self.space.point_query((float(xy[0]), float(xy[1])), ro, pymunk.ShapeFilter())
        # point_query reports shapes within ``ro`` of the point, i.e. overlapping the disc.
        return all(hit.shape is None or hit.shape is skip or hit.distance >= ro for hit in hits)

    def _place(self, robot: int, xy: tuple[float, float]) -> tuple[str, tuple[float, float]]:
        spec, tol = self.scene.robot, self.params.reach_tolerance
        obj = int(self.carried[robot])
        rp = np.asarray(tuple(self.robot_bodies[robot].position))
        target = np.asarray(xy, dtype=np.float64)
        if self.execution_noise > 0.0:
            target = target + self.execution_noise * self.rng.standard_normal(2)
        status = "placed"
        if np.hypot(*(rp - target)) > spec.reach + tol or not self.spot_is_free(target):
            status = "placed_nearby"
            target = self._nearby_spot(rp, target)
        body = self.object_bodies[obj]
        shape, joint = self._object_parts[obj]
        body.position = (float(target[0]), float(target[1]))
        body.velocity = (0.0, 0.0)
        body.angular_velocity = 0.0
        self.space.add(body, shape, joint)
        self.space.reindex_shapes_for_body(body)
        self._on_floor[obj] = True
        self.carried[robot] = -1
        return status, (float(target[0]), float(target[1]))

    def _nearby_spot(self, robot_xy: np.ndarray, wanted: np.ndarray) -> np.ndarray:
        """Free object spot within reach of the robot, closest to ``wanted`` (deterministic)."""
        spec = self.scene.robot
        inner = spec.radius + spec.object_radius + 0.01
        radii = np.linspace(inner, spec.reach, 4)
        angles = np.linspace(-np.pi, np.pi, 36, endpoint=False)
        cand = robot_xy + np.stack(
            [np.outer(radii, np.cos(angles)).ravel(), np.outer(radii, np.sin(angles)).ravel()],
            axis=1,
        )
        order = np.argsort(np.hypot(*(cand - wanted).T), kind="stable")
        for k in order:
            if self.spot_is_free(cand[k]):
                return cand[k]
        # Nothing free within reach (robot boxed in): drop it right in front, physics separates.
        direction = wanted - robot_xy
        norm = float(np.hypot(*direction))
        unit = direction / norm if norm > 1e-9 else np.array([1.0, 0.0])
        return robot_xy + inner * unit

    def _keep_inside(self) -> None:
        """Put any body whose centre went past the arena wall back inside (see
        :attr:`PhysicsParams.wall_tolerance`) and remove its outward velocity."""
        spec, tol = self.scene.robot, self.params.wall_tolerance
        size = float(self.scene.arena_size)
        floor = [b for b, on in zip(self.object_bodies, self._on_floor, strict=True) if on]
        for bodies, rad in ((self.robot_bodies, spec.radius), (floor, spec.object_radius)):
            lo, hi = rad - tol, size - rad + tol
            for body in bodies:
                x, y = body.position
                if lo <= x <= hi and lo <= y <= hi:
                    continue
                vx, vy = body.velocity
                body.position = (min(max(x, lo), hi), min(max(y, lo), hi))
                body.velocity = (0.0 if (x < lo and vx < 0) or (x > hi and vx > 0) else vx,
                                 0.0 if (y < lo and vy < 0) or (y > hi and vy > 0) else vy)
                self.space.reindex_shapes_for_body(body)

    # ------------------------------------------------------------------ execution
    def execute(
        self,
        paths: Sequence[np.ndarray | None],
        tasks: Sequence[PickPlace] = (),
        duration: float | None = None,
        on_frame: Callable[[float], None] | None = None,
        frame_interval: float | None = None,
    ) -> ExecutionReport:
        """Track the timed paths in physics and perform the pick/place tasks.

        Parameters
        ----------
        paths : sequence of (K, 3) arrays or None
            One entry per robot: rows ``(t, x, y)`` with ``t`` in seconds from the start of the
            step, non-decreasing, the first row at the robot's start. ``None`` (or an empty
            array) holds the robot at its current position. After its last row a robot holds
            its final point.
        tasks : sequence of PickPlace
            At most one per robot; picks and places happen at their times, checked against the
            robots' real positions.
        duration : float, optional
            Seconds to simulate; default the latest path end or task time.
        on_frame : callable, optional
            Called as ``on_frame(t)`` with the scene synced, at ``t = 0`` and then every
            ``frame_interval`` seconds of simulated time (for videos and tests).
        frame_interval : float, optional
            Seconds between frames; default every physics step.

        Returns
        -------
        ExecutionReport
        """
        m = len(self.robot_bodies)
        if len(paths) != m:
            raise ValueError(f"paths must have one entry per robot ({m}), got {len(paths)}")
        p = self.params
        spec = self.scene.robot
        start = self.robot_positions().reshape(m, 2)
        clean: list[np.ndarray] = []
        end_time = 0.0
        for i, path in enumerate(paths):
            if path is None or len(path) == 0:
                clean.append(np.array([[0.0, start[i, 0], start[i, 1]]]))
                continue
            arr = np.asarray(path, dtype=np.float64)
            if arr.ndim != 2 or arr.shape[1] != 3 or not np.all(np.isfinite(arr)):
                raise ValueError(f"paths[{i}] must be a finite (K, 3) array of (t, x, y) rows")
            if np.any(np.diff(arr[:, 0]) < -1e-9):
                raise ValueError(f"paths[{i}] times must be non-decreasing")
            clean.append(arr)
            end_time = max(end_time, float(arr[-1, 0]))
        seen: set[int] = set()
        for task in tasks:
            if not (0 <= task.robot < m) or task.robot in seen:
                raise ValueError(f"tasks need distinct robots in [0, {m}), got {task.robot}")
            if not (0 <= task.obj < self.scene.n_objects):
                raise ValueError(f"task object must be in [0, {self.scene.n_objects}), "
                                 f"got {task.obj}")
            seen.add(task.robot)
            end_time = max(end_time, task.place_time, task.pick_time)
        if duration is None:
            duration = end_time
        if not (duration >= 0.0 and np.isfinite(duration)):
            raise ValueError(f"duration must be finite and >= 0, got {duration!r}")

        n_steps = int(np.ceil(duration / p.dt - 1e-9))
        times = np.arange(n_steps + 1, dtype=np.float64) * p.dt
        # References at every tick and feed-forward velocities over each tick.
        ref = np.empty((n_steps + 1, m, 2))
        for i, arr in enumerate(clean):
            t = arr[:, 0]
            ref[:, i, 0] = np.interp(times, t, arr[:, 1])
            ref[:, i, 1] = np.interp(times, t, arr[:, 2])
        ff = np.diff(ref, axis=0) / p.dt  # (n_steps, m, 2)
        vmax = p.speed_headroom * spec.max_speed
        if self.execution_noise > 0.0 and n_steps > 0:
            a = p.position_gain * p.dt
            gain = self.execution_noise * np.sqrt(1.0 - (1.0 - a) ** 2) / (spec.max_speed * p.dt)
            slip = gain * self.rng.standard_normal((n_steps, m, 2))
        else:
            slip = None

        # Task events, ordered by (time, kind: picks first, robot).
        events: list[tuple[int, int, int, PickPlace]] = []
        for task in tasks:
            events.append((int(np.ceil(task.pick_time / p.dt - 1e-9)), 0, task.robot, task))
            events.append((int(np.ceil(task.place_time / p.dt - 1e-9)), 1, task.robot, task))
        events.sort(key=lambda e: (e[0], e[1], e[2]))
        status: dict[int, str] = {}
        placed_at: dict[int, tuple[float, float]] = {}
        picked: set[int] = set()

        def run_events(tick: int, cursor: int) -> int:
            while cursor < len(events) and events[cursor][0] <= tick:
                _, kind, r, task = events[cursor]
                if kind == 0:
                    if self._pick(r, task.obj):
                        picked.add(r)
                    else:
                        status[r] = "pick_missed"
                elif r in picked:
                    status[r], placed_at[r] = self._place(r, task.place_xy)
                cursor += 1
            return cursor

        counts0 = dict(self.counts)
        robot_counts0 = self.robot_collisions.copy()
        frame_every = 1 if frame_interval is None else max(1, int(round(frame_interval / p.dt)))
        bodies = self.robot_bodies
        distance = np.zeros(m)
        pos = start
        cursor = run_events(0, 0)
        if on_frame is not None:
            self.sync_scene()
            on_frame(0.0)
        zero = np.zeros((m, 2))
        gain = p.position_gain
        base = ff + gain * ref[:-1]  # cmd_k = base_k - gain * predicted_k
        # Heading = direction of the planned motion, held while a robot stands still.
        moving = np.hypot(ff[..., 0], ff[..., 1]) > 0.01  # (n_steps, m)
        heading_table = np.empty((n_steps + 1, m))
        heading_table[0] = self._headings
        if n_steps:
            direction = np.arctan2(ff[..., 1], ff[..., 0])
            last = np.where(moving, np.arange(n_steps)[:, None], -1)
            last = np.maximum.accumulate(last, axis=0)  # latest moving tick so far
            cols = np.arange(m)[None, :]
            heading_table[1:] = np.where(last >= 0, direction[np.maximum(last, 0), cols],
                                         self._headings[None, :])

        def command(k: int, predicted: np.ndarray) -> np.ndarray:
            # Velocity over tick interval [k, k + 1] from the predicted position at tick k.
            if k >= n_steps:
                return zero
            cmd = base[k] - gain * predicted
            speed = np.hypot(cmd[:, 0], cmd[:, 1])
            if speed.max() > vmax:
                cmd *= np.minimum(1.0, vmax / np.maximum(speed, 1e-12))[:, None]
                speed = np.minimum(speed, vmax)
            if slip is not None:
                cmd += speed[:, None] * slip[k]
            return cmd

        # The first interval's velocity goes straight into the bodies (all at rest, no
        # contact to respect yet); afterwards each step's command is applied through
        # ``velocity_func`` and moves the bodies in the following step, so it is computed for
        # the interval after the current one, from the predicted position.
        velocity = command(0, pos)
        for body, v in zip(bodies, velocity.tolist(), strict=True):
            body.velocity = tuple(v)
        current = velocity
        for k in range(n_steps):
            nxt = command(k + 1, pos + velocity * p.dt)
            # Wheel slip (execution noise) can command more than the hardware speed: such a
            # period is split into sub-steps of at most ``max_step_move`` so that no contact is
            # stepped over; the interval's own command is held in the sub-steps and the next
            # one set in the last. Commands within the speed limit are never split.
            fastest = float(np.max(np.hypot(*np.concatenate([current, nxt]).T), initial=0.0))
            n_sub = 1
            if fastest > vmax * (1.0 + 1e-9):
                n_sub = max(1, int(np.ceil(fastest * p.dt / p.max_step_move - 1e-9)))
            for j in range(n_sub):
                use = nxt if j == n_sub - 1 else current
                for i, v in enumerate(use.tolist()):
                    self._command[i] = (v[0], v[1])
                self._clock["t"] = float(times[k]) + j * p.dt / n_sub
                self.space.step(p.dt / n_sub)
            current = nxt
            self._keep_inside()
            new = np.array([tuple(b.position) for b in bodies], dtype=np.float64).reshape(m, 2)
            velocity = np.array([tuple(b.velocity) for b in bodies], dtype=np.float64)
            velocity = velocity.reshape(m, 2)
            distance += np.hypot(*(new - pos).T)
            pos = new
            cursor = run_events(k + 1, cursor)
            if on_frame is not None and ((k + 1) % frame_every == 0 or k + 1 == n_steps):
                self._headings = heading_table[k + 1].copy()
                self.sync_scene()
                on_frame(float(times[k + 1]))
        # Anything still carried (a place scheduled past ``duration``) is put down now.
        for r in range(m):
            if self.carried[r] >= 0:
                task = next(t for t in tasks if t.robot == r)
                status[r], placed_at[r] = self._place(r, task.place_xy)
        for body in self.robot_bodies + self.object_bodies:
            body.velocity = (0.0, 0.0)
            body.angular_velocity = 0.0
        self._headings = heading_table[n_steps].copy()
        self.sync_scene()
        return ExecutionReport(
            duration=float(duration),
            steps=n_steps,
            distance=distance,
            collisions={k: self.counts[k] - counts0[k] for k in COLLISION_KINDS},
            robot_collisions=self.robot_collisions - robot_counts0,
            status=status,
            placed_at=placed_at,
        )
