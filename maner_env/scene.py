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
