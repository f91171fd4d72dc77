"""Ground-truth state of one arena: the privileged ``env.unwrapped.scene``.

Everything is in world metres (see :mod:`maner_env.camera` for the frame). Policies never
receive a :class:`Scene`; the benchmark hands it only to explicit oracles, and tests compare
perception's :class:`~maner_agents.perception.SceneEstimate` against it field by field.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from maner_env.robot import DEFAULT_ROBOT, RobotSpec

if TYPE_CHECKING:
    from maner_env.planning import GridMap


@dataclass(frozen=True)
class Obstacle:
    """A static obstacle made of one or more convex polygons (a union, e.g. an L or a T).

    Attributes
    ----------
    kind : str
        Shape family used by the generator (``"box"``, ``"disc"``, ``"triangle"``, ``"L"``,
        ``"T"``, ``"wall"``...), for reporting only.
    parts : tuple of np.ndarray
        Each part is a ``(K, 2)`` float array of convex-polygon vertices in metres, counter-
        clockwise in the world frame.
    """

    kind: str
    parts: tuple[np.ndarray, ...]


@dataclass
class Scene:
    """Ground truth of one episode (mutable: objects and robots move during the episode).

    Attributes
    ----------
    arena_size : float
        Side of the square arena in metres.
    robot : RobotSpec
        Shared robot/object constants.
    robot_poses : np.ndarray
        ``(M, 3)`` float64: x, y (m) and heading theta (rad) of each robot.
    object_positions : np.ndarray
        ``(N, 2)`` float64 current object centres in metres.
    object_colors : np.ndarray
        ``(N,)`` int64 colour class of each object (index into
        :data:`maner_env.palette.COLOR_NAMES`).
    object_rgb : np.ndarray
        ``(N, 3)`` uint8 rendered colour of each object (class colour plus Gaussian noise).
    target_positions : np.ndarray
        ``(N, 2)`` float64 target positions. Target ``j`` wants *an* object of colour
        ``target_colors[j]`` (same-coloured objects are interchangeable).
    target_colors : np.ndarray
        ``(N,)`` int64 colour class of each target.
    obstacles : tuple of Obstacle
        Static obstacles.
    occupancy : np.ndarray
        ``(H, W)`` bool rasterised static obstacles (True = blocked; the arena border is not
        included), cell ``(r, c)`` centred at ``((c + 0.5) * cell_size, (r + 0.5) * cell_size)``.
        A cell is blocked iff an obstacle polygon covers its centre. The generator uses
        ``H = W = floor(arena_size / cell_size)`` so the grid never extends past the arena.
    cell_size : float
        Side of one occupancy cell in metres.
    floor_gray : int
        Floor grey level in ``[128, 255]``.
    task : str
        ``"shuffle"``, ``"sort"`` or ``"random"`` (a ``"mixed"`` config draws one of these).
    witness : maner_env.certify.Witness or None
        PRIVILEGED: on a certified scene (``certified=True``), the checked sequence of
        macro-actions that solves it from the start (:mod:`maner_env.certify`); ``None``
        otherwise. Kept by :meth:`copy`; it describes the *start*, not the current state.

    Notes
    -----
    :meth:`static_grid` returns the planner's :class:`~maner_env.planning.GridMap` of
    ``occupancy``, built once and shared by copies (the generator already built it, so its
    inflation and components come cached).
    """

    arena_size: float
    robot_poses: np.ndarray
    object_positions: np.ndarray
    object_colors: np.ndarray
    object_rgb: np.ndarray
    target_positions: np.ndarray
    target_colors: np.ndarray
    obstacles: tuple[Obstacle, ...]
    occupancy: np.ndarray
    cell_size: float
    floor_gray: int
    task: str
    robot: RobotSpec = field(default_factory=lambda: DEFAULT_ROBOT)
    witness: Any = field(default=None, repr=False, compare=False)
    _grid: Any = field(default=None, repr=False, compare=False)

    @property
    def n_robots(self) -> int:
        """Number of robots ``M``."""
        return int(self.robot_poses.shape[0])

    @property
    def n_objects(self) -> int:
        """Number of objects ``N``."""
        return int(self.object_positions.shape[0])

    def static_grid(self) -> GridMap:
        """The :class:`~maner_env.planning.GridMap` of the static ``occupancy`` (cached).

        Shared by :meth:`copy`; treat it as read-only, like ``occupancy``.
        """
        if self._grid is None:
            from maner_env.planning import GridMap

            self._grid = GridMap(np.asarray(self.occupancy, dtype=bool), float(self.cell_size))
        return self._grid

    def copy(self) -> Scene:
        """Deep copy of the mutable arrays (obstacles and occupancy are shared, read-only)."""
        return Scene(
            arena_size=self.arena_size,
            robot_poses=self.robot_poses.copy(),
            object_positions=self.object_positions.copy(),
            object_colors=self.object_colors.copy(),
            object_rgb=self.object_rgb.copy(),
            target_positions=self.target_positions.copy(),
            target_colors=self.target_colors.copy(),
            obstacles=self.obstacles,
            occupancy=self.occupancy,
            cell_size=self.cell_size,
            floor_gray=self.floor_gray,
            task=self.task,
            robot=self.robot,
            witness=self.witness,
            _grid=self._grid,
        )


#: Metres a body may overlap the arena border, an obstacle, another body or a neighbour in
#: :func:`validate_scene` (pymunk lets pushed bodies overlap by its 1 mm contact slop, and the
#: physics clamps wall overlap at 2 mm).
SCENE_TOLERANCE: float = 0.01


def validate_scene(scene: Any, n_agents: int | None = None, n_objects: int | None = None,
                   name: str = "scene") -> None:
    """Check that ``scene`` is a physically consistent :class:`Scene` (``ValueError`` if not).

    Checked: the types, shapes and dtypes of every field; finite positions; the arena side
    (in :data:`maner_env.config.ARENA_RANGE`), the cell size, the occupancy grid (2-D bool,
    not larger than the arena), the floor grey (0..255) and the task; colour classes in the
    palette and the same multiset of object and target colours (else a target can never be
    matched); every robot, object and target centre at least its radius from the border;
    robot and object centres outside the static obstacles (the occupancy cells a robot disc
    covers, shrunk by one cell diagonal, and an object's centre cell must be free); robots not
    overlapping each other or an object, objects not overlapping each other. Overlaps up to
    :data:`SCENE_TOLERANCE` are accepted (contacts of a scene that physics produced).

    Parameters
    ----------
    scene : Scene
        The scene to check.
    n_agents, n_objects : int, optional
        Required robot and object counts (e.g. an env's configuration).
    name : str
        How the scene is called in error messages (e.g. ``"options['scene']"``).

    Raises
    ------
    ValueError
        Naming the first failed check.
    """
    from maner_env.config import ARENA_RANGE, CELL_SIZE_RANGE, TASKS
    from maner_env.palette import COLOR_NAMES

    if not isinstance(scene, Scene):
        raise ValueError(f"{name} must be a Scene, got {type(scene).__name__}")
    if not isinstance(scene.robot, RobotSpec):
        raise ValueError(f"{name}.robot must be a RobotSpec, got {type(scene.robot).__name__}")
    lo, hi = ARENA_RANGE
    size = scene.arena_size
    if isinstance(size, bool) or not isinstance(size, (int, float, np.number)) or not (
        np.isfinite(size) and lo <= size <= hi
    ):
        raise ValueError(f"{name}.arena_size must be a finite number in [{lo:g}, {hi:g}] m, "
                         f"got {size!r}")
    size = float(size)

    def array(field_name: str, shape: tuple[int | None, ...], kind: str) -> np.ndarray:
        arr = getattr(scene, field_name)
        if not isinstance(arr, np.ndarray) or arr.dtype.kind not in kind or arr.ndim != len(
            shape
        ) or any(want is not None and got != want for got, want in zip(arr.shape, shape,
                                                                           strict=True)):
            desc = (f"{arr.dtype} array of shape {arr.shape}" if isinstance(arr, np.ndarray)
                    else type(arr).__name__)
            want = "(" + ", ".join("N" if w is None else str(w) for w in shape) + ")"
            raise ValueError(f"{name}.{field_name} must be a {want} numeric array, got {desc}")
        if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}.{field_name} holds NaN or inf values")
        return arr

    poses = array("robot_poses", (None, 3), "iuf")
    objects = array("object_positions", (None, 2), "iuf")
    n = objects.shape[0]
    targets = array("target_positions", (n, 2), "iuf")
    ocol = array("object_colors", (n,), "iu")
    tcol = array("target_colors", (n,), "iu")
    rgb = array("object_rgb", (n, 3), "u")
    if rgb.dtype != np.uint8:
        raise ValueError(f"{name}.object_rgb must be uint8, got {rgb.dtype}")
    if n_agents is not None and poses.shape[0] != n_agents:
        raise ValueError(f"{name} has {poses.shape[0]} robots; expected n_agents={n_agents}")
    if n_objects is not None and n != n_objects:
        raise ValueError(f"{name} has {n} objects; expected n_objects={n_objects}")
    k = len(COLOR_NAMES)
    for field_name, col in (("object_colors", ocol), ("target_colors", tcol)):
        if col.size and (col.min() < 0 or col.max() >= k):
            raise ValueError(f"{name}.{field_name} must be colour classes in [0, {k - 1}], "
                             f"got {np.unique(col).tolist()}")
    if not np.array_equal(np.bincount(ocol, minlength=k), np.bincount(tcol, minlength=k)):
        raise ValueError(f"{name}: objects per colour {np.bincount(ocol, minlength=k).tolist()} "
                         f"differ from targets per colour {np.bincount(tcol, minlength=k).tolist()}"
                         f" ({list(COLOR_NAMES)}): some target could never be matched")
    cs = scene.cell_size
    clo, chi = CELL_SIZE_RANGE
    if isinstance(cs, bool) or not isinstance(cs, (int, float, np.number)) or not (
        np.isfinite(cs) and clo <= cs <= chi
    ):
        raise ValueError(f"{name}.cell_size must be in [{clo:g}, {chi:g}] m, got {cs!r}")
    cs = float(cs)
    occ = scene.occupancy
    if not isinstance(occ, np.ndarray) or occ.dtype != bool or occ.ndim != 2:
        raise ValueError(f"{name}.occupancy must be a 2-D bool array")
    if max(occ.shape) * cs > size + cs + 1e-9:
        raise ValueError(f"{name}.occupancy ({occ.shape} cells of {cs:g} m) extends past the "
                         f"{size:g} m arena")
    gray = scene.floor_gray
    if isinstance(gray, bool) or not isinstance(gray, (int, np.integer)) or not 0 <= gray <= 255:
        raise ValueError(f"{name}.floor_gray must be an int in [0, 255], got {gray!r}")
    if scene.task not in TASKS:
        raise ValueError(f"{name}.task must be one of {TASKS}, got {scene.task!r}")
    for i, ob in enumerate(scene.obstacles):
        parts = getattr(ob, "parts", None)
        if not isinstance(ob, Obstacle) or not parts or not all(
            isinstance(p, np.ndarray) and p.ndim == 2 and p.shape[0] >= 3 and p.shape[1] == 2
            and np.all(np.isfinite(p)) for p in parts
        ):
            raise ValueError(f"{name}.obstacles[{i}] must be an Obstacle of finite (K >= 3, 2) "
                             f"polygons")

    spec, tol = scene.robot, SCENE_TOLERANCE
    for what, pts, rad in (("robot", poses[:, :2], spec.radius),
                           ("object", objects, spec.object_radius),
                           ("target", targets, spec.object_radius)):
        bad = np.flatnonzero(np.any((pts < rad - tol) | (pts > size - rad + tol), axis=1))
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"{name}: {what} {i} at {np.round(pts[i], 4).tolist()} lies outside the "
                f"{size:g} m arena (its centre must be at least its radius {rad:g} m from the "
                f"border)"
            )
    h, w = occ.shape
    for i, (x, y) in enumerate(objects):
        r, c = int(y // cs), int(x // cs)
        if 0 <= r < h and 0 <= c < w and occ[r, c]:
            raise ValueError(f"{name}: object {i} at {[round(x, 4), round(y, 4)]} lies inside "
                             f"a static obstacle")
    rho = spec.radius - cs * np.sqrt(2.0) / 2 - tol
    if rho > 0 and occ.any():
        br, bc = np.nonzero(occ)
        centres = np.stack([(bc + 0.5) * cs, (br + 0.5) * cs], axis=1)
        for i, xy in enumerate(poses[:, :2]):
            if np.any(np.hypot(*(centres - xy).T) < rho):
                raise ValueError(f"{name}: robot {i} at {np.round(xy, 4).tolist()} overlaps a "
                                 f"static obstacle")

    def overlaps(a: np.ndarray, b: np.ndarray, dist: float, same: bool) -> tuple[int, int] | None:
        if not len(a) or not len(b):
            return None
        d = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])
        if same:
            d[np.tril_indices(len(a))] = np.inf
        hit = np.argwhere(d < dist - tol)
        return (int(hit[0, 0]), int(hit[0, 1])) if hit.size else None

    for what, pair in (
        ("robots {} and {} overlap", overlaps(poses[:, :2], poses[:, :2], 2 * spec.radius, True)),
        ("robot {} overlaps object {}",
         overlaps(poses[:, :2], objects, spec.radius + spec.object_radius, False)),
        ("objects {} and {} overlap",
         overlaps(objects, objects, 2 * spec.object_radius, True)),
    ):
        if pair is not None:
            raise ValueError(f"{name}: " + what.format(*pair))
