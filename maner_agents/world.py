"""The perceived world model: perception's estimate as a Scene-like estimate (one function).

Every policy that plans from observations (MANER, the classical baselines, the RL adapter's
masks) turns perception (:func:`maner_agents.perception.perceive` of ``Z_t`` and
:func:`~maner_agents.perception.perceive_target` of ``Z_T``) into a
:class:`~maner_env.scene.Scene` with :func:`perceived_scene`, and then asks the env's rule book
(:mod:`maner_env.rules`) its questions about that scene. So in a paired benchmark every policy
sees the same world, built with one rasterisation rule:

Rasterisation rule (:func:`static_occupancy`)
    The grid has ``floor(side / cell_size)`` cells a side (``side`` = the image side seen
    through the camera, as the generator sizes the arena). Cell ``(r, c)`` is blocked iff the
    perceived obstacle mask, bilinearly interpolated at the cell centre (pixel ``(c, r)``
    centred at ``(c + .5, r + .5)``), is at least :data:`OCCUPANCY_THRESHOLD` (0.65) -- the
    env's own rule ("blocked iff an obstacle covers the cell centre",
    :func:`maner_env.generator.rasterize`) applied to the perceived obstacles. The threshold
    is calibrated, not 1/2: the perceived mask holds the anti-aliased edge pixels, so at 1/2
    the grid is biased towards blocked (20 generated 3 x 16 scenes at 480 px: 458 cells
    wrongly blocked, 60 wrongly free; at 0.65: 220 / 202, the fewest errors in all; at 240 px
    863 / 150 -> 448 / 395). A wrongly blocked cell can close a gap the env's σ drives
    through, and a policy then waits on a task the env would execute (the Greedy livelocks of
    issue 12's 3 x 16 runs); a wrongly free cell only costs a failed plan. Beyond the image the
    mask counts as set: a cell whose centre falls outside the image is blocked (nothing is
    known there; the arena ends).

Static map source
    The obstacle mask of the *target* image ``Z_T`` by default: static obstacles never move,
    ``Z_T`` shows no robots, so the map is the same at every step of an episode and for every
    policy. Pass ``occupancy=`` to use another one (e.g. :func:`static_occupancy` of the
    current image's mask).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["OCCUPANCY_THRESHOLD", "perceived_scene", "static_occupancy"]

#: Interpolated mask value at a cell centre from which the cell is blocked (module docstring).
OCCUPANCY_THRESHOLD = 0.65


def _check_cell(cell_size: float) -> float:
    try:
        cs = float(cell_size)
    except (TypeError, ValueError):
        raise ValueError(
            f"cell_size must be a finite float > 0 metres, got {cell_size!r}") from None
    if not (math.isfinite(cs) and cs > 0):
        raise ValueError(f"cell_size must be a finite float > 0 metres, got {cell_size!r}")
    return cs


def static_occupancy(obstacle_mask: np.ndarray, camera: Any, cell_size: float) -> np.ndarray:
    """Static occupancy grid (True = blocked) of a perceived obstacle mask (module docstring).

    Parameters
    ----------
    obstacle_mask : np.ndarray
        ``(S, S)`` obstacle pixels (:attr:`SceneEstimate.obstacle_mask`; non-zero = obstacle).
    camera : Camera
        Pixel <-> world calibration of the image.
    cell_size : float
        Cell side in metres (the env config's ``cell_size``), > 0.

    Returns
    -------
    np.ndarray
        ``(n, n)`` bool, ``n = floor(image_size / pixels_per_meter / cell_size)``.

    Raises
    ------
    ValueError
        ``cell_size`` not a finite positive float, or ``obstacle_mask`` not 2-D.
    """
    import cv2

    cs = _check_cell(cell_size)
    mask = np.asarray(obstacle_mask)
    if mask.ndim != 2:
        raise ValueError(f"obstacle_mask must be a 2-D (H, W) mask, got shape {mask.shape}")
    side = camera.image_size / camera.pixels_per_meter
    n = max(1, int(math.floor(side / cs + 1e-6)))
    centres = (np.arange(n) + 0.5) * cs
    xy = np.stack(np.meshgrid(centres, centres, indexing="xy"), axis=-1)  # (n, n, (x, y))
    uv = camera.world_to_pixel(xy) - 0.5  # pixel index coordinates (centres on integers)
    h, w = mask.shape
    sampled = cv2.remap((mask != 0).astype(np.float32), uv[..., 0].astype(np.float32),
                        uv[..., 1].astype(np.float32), cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_CONSTANT, borderValue=1.0)
    outside = (uv[..., 0] < -0.5) | (uv[..., 0] > w - 0.5) | (uv[..., 1] < -0.5) | (
        uv[..., 1] > h - 0.5)
    return (sampled >= OCCUPANCY_THRESHOLD) | outside


def perceived_scene(estimate: Any, target_estimate: Any, camera: Any, robot: Any,
                    cell_size: float, robot_positions: np.ndarray | None = None,
                    occupancy: np.ndarray | None = None) -> Any:
    """A :class:`~maner_env.scene.Scene` built from perception (no privileged information).

    Parameters
    ----------
    estimate : SceneEstimate
        Perception of ``Z_t`` (objects, robots).
    target_estimate : SceneEstimate or None
        Perception of ``Z_T`` (its objects are the targets; its obstacle mask is the default
        static map). ``None``: no targets, and the static map comes from ``estimate``.
    camera : Camera
        The calibration perception used.
    robot : RobotSpec
    cell_size : float
        Planning cell side in metres (the env's ``cell_size``), > 0.
    robot_positions : np.ndarray, optional
        ``(M, 2)`` positions to use instead of the perceived ones (e.g. odometry fallbacks).
    occupancy : np.ndarray, optional
        A ready static occupancy (e.g. cached for the episode); default
        :func:`static_occupancy` of the target estimate's obstacle mask.

    Returns
    -------
    Scene
        ``arena_size`` = the image side in metres, ``obstacles=()``, ``task="unknown"``.

    Raises
    ------
    ValueError
        Bad ``cell_size``, or an ``occupancy`` whose shape is not the grid's.
    """
    from maner_env.palette import OBJECT_CLASS_RGB
    from maner_env.scene import Scene

    cs = _check_cell(cell_size)
    side = camera.image_size / camera.pixels_per_meter
    if occupancy is None:
        source = estimate if target_estimate is None else target_estimate
        occ = static_occupancy(source.obstacle_mask, camera, cs)
    else:
        occ = np.asarray(occupancy, dtype=bool)
        n = max(1, int(math.floor(side / cs + 1e-6)))
        if occ.shape != (n, n):
            raise ValueError(f"occupancy must be a ({n}, {n}) grid for cell_size={cs}, got "
                             f"shape {occ.shape}")
    pos = (np.asarray(estimate.robot_positions, dtype=np.float64).reshape(-1, 2)
           if robot_positions is None
           else np.asarray(robot_positions, dtype=np.float64).reshape(-1, 2))
    heading = np.asarray(getattr(estimate, "robot_headings", np.zeros(len(pos))), np.float64)
    heading = np.nan_to_num(heading.reshape(-1)[: len(pos)], nan=0.0)
    if len(heading) < len(pos):
        heading = np.concatenate([heading, np.zeros(len(pos) - len(heading))])
    obj_c = np.asarray(estimate.object_colors, dtype=np.int64).reshape(-1)
    if target_estimate is None:
        tgt_p, tgt_c = np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
    else:
        tgt_p = np.asarray(target_estimate.object_positions, dtype=np.float64).reshape(-1, 2)
        tgt_c = np.asarray(target_estimate.object_colors, dtype=np.int64).reshape(-1)
    palette = np.asarray(OBJECT_CLASS_RGB, dtype=np.uint8)
    return Scene(
        arena_size=float(side),
        robot_poses=np.column_stack([pos, heading]),
        object_positions=np.asarray(estimate.object_positions, dtype=np.float64).reshape(-1, 2),
        object_colors=obj_c,
        object_rgb=palette[obj_c] if obj_c.size else np.zeros((0, 3), np.uint8),
        target_positions=tgt_p,
        target_colors=tgt_c,
        obstacles=(),
        occupancy=occ,
        cell_size=cs,
        floor_gray=int(round(float(getattr(estimate, "floor_gray", 200.0)))),
        task="unknown",
        robot=robot,
    )
