"""Ground-truth label heatmaps of Φ_pick, Φ_feas and Φ_qual (paper IV-B).

All three labels are ``(H_l, W_l)`` float32 heatmaps in [0, 1] on the patch grid of a
:class:`~maner_agents.maner.encoding.NetGeometry` (patch ``(i, j)`` is scored at its world centre).
Distances are driving ("A*") distances from the planner's own machinery
(:meth:`maner_env.planning.GridMap.distance_map`), on the planning grid the environment gives σ
(:func:`maner_env.rules.scene_planning_grid`: static occupancy ∪ footprints of the floor objects,
robots cannot drive over objects), robot radius ``robot.radius + PLAN_MARGIN``; pick and place
regions are the env's reach regions (:func:`maner_env.rules.reach_region`) and "placeable" is
the env's place rule (:func:`maner_env.rules.place_points_ok`, robots left out: they move). No
second path-finding code or rule exists here.

Distance -> score maps (:class:`LabelConfig` holds every constant)
--------------------------------------------------------------------
* **pick** (robot ``r``): for every floor object ``o``, ``d(r, o)`` = shortest driving distance
  from the robot to any free cell within ``robot.reach`` of ``o`` (the pick region the env
  plans to). ``score = exp(-d / pick_scale)``; ``0`` when unreachable; multiplied by
  ``placed_factor`` (0.1) when ``o`` already satisfies a target (one-to-one same-colour matching
  within ``success_tol``, :func:`maner_env.matching.match_targets`). The score is written on
  the patch holding the object centre (maximum when several objects share a patch); every
  other patch is 0. The nearest reachable misplaced object therefore has the highest value.
* **feas** (object ``o`` picked, objects ``P`` picked by the other robots): the robot starts at
  the pick region of ``o`` (on the grid with ``o`` on the floor, as σ plans the pick leg);
  ``o`` is then lifted (removed from the planning grid). For every patch
  centre ``l`` (the sampled locations), ``d(o, l)`` = driving distance from the pick region to
  the nearest free cell within ``robot.reach`` of ``l`` (a minimum filter of the distance map
  over the reach disc). ``score = exp(-d / feas_scale)``, times ``dense_factor`` (0.5) when the
  location is in a dense area -- at least ``dense_count`` floor objects (``o`` excluded) within
  ``dense_radius``, or within ``dense_radius`` of an object in ``P`` (another robot works
  there) -- and ``0`` on blocked patches: where an object could not be put down by the env's
  rule (disc overlapping an obstacle or leaving the arena, closer than two object radii to
  another floor object) or that no robot can reach.
* **qual** (object ``o``): the *suitable* targets are the targets of ``o``'s colour not already
  satisfied by another object (all targets of that colour if none is left). ``t*`` = the
  suitable target closest (Euclidean) to ``o``. ``score(l) = exp(-||l - t*|| / qual_scale)``:
  maximal (1 up to the patch discretisation) at ``t*``'s patch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.ndimage as ndi

from maner_env.matching import match_targets
from maner_env.planning import GridMap
from maner_env.rules import PLAN_MARGIN, place_points_ok, reach_region, scene_planning_blocked
from maner_env.scene import Scene

from .encoding import NetGeometry

__all__ = [
    "LabelConfig",
    "feas_label",
    "pick_label",
    "pick_scores",
    "planning_grid",
    "qual_label",
    "qual_target",
]


@dataclass(frozen=True)
class LabelConfig:
    """Constants of the distance -> score maps (see the module docstring).

    Attributes
    ----------
    pick_scale : float
        Length scale (m) of the pick score ``exp(-d / pick_scale)``.
    placed_factor : float
        Multiplier of objects already at a target (paper: 0.1).
    feas_scale : float
        Length scale (m) of the feasibility score.
    dense_radius : float
        Radius (m) of the neighbourhood that decides density.
    dense_count : int
        Floor objects within ``dense_radius`` that make an area dense.
    dense_factor : float
        Multiplier of dense areas (paper: 0.5).
    qual_scale : float
        Length scale (m) of the quality score ``exp(-||l - t*|| / qual_scale)``.
    success_tol : float
        Distance (m) within which an object counts as at its target (the env's default).
    """

    pick_scale: float = 2.0
    placed_factor: float = 0.1
    feas_scale: float = 3.0
    dense_radius: float = 0.5
    dense_count: int = 3
    dense_factor: float = 0.5
    qual_scale: float = 1.0
    success_tol: float = 0.1

    def __post_init__(self) -> None:
        for name in ("pick_scale", "feas_scale", "qual_scale", "dense_radius", "success_tol"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"LabelConfig.{name} must be a finite float > 0, got {v!r}")
        for name in ("placed_factor", "dense_factor"):
            v = getattr(self, name)
            if not (0.0 <= v <= 1.0):
                raise ValueError(f"LabelConfig.{name} must be in [0, 1], got {v!r}")
        if not (isinstance(self.dense_count, int) and self.dense_count >= 1):
            raise ValueError(
                f"LabelConfig.dense_count must be an int >= 1, got {self.dense_count!r}"
            )


DEFAULT_LABELS = LabelConfig()


# ============================================================================ helpers
def _plan_radius(scene: Scene) -> float:
    return float(scene.robot.radius + PLAN_MARGIN)


def planning_grid(scene: Scene, exclude: Sequence[int] = ()) -> GridMap:
    """The env's planning grid (:func:`maner_env.rules.scene_planning_blocked`): static
    occupancy ∪ footprints of the floor objects (those a robot already touches left out).

    Parameters
    ----------
    scene : Scene
    exclude : sequence of int
        Objects left out (e.g. the one being carried).

    Returns
    -------
    GridMap
        A fresh grid (its per-radius machinery is built on first use).
    """
    blocked = scene_planning_blocked(scene, None, list(exclude))
    return GridMap(blocked, scene.cell_size)


def _check_index(name: str, value: int, n: int) -> int:
    if isinstance(value, bool) or int(value) != value or not (0 <= int(value) < n):
        raise ValueError(f"{name} must be an int in [0, {n - 1}], got {value!r}")
    return int(value)


def _snap_source(grid: GridMap, xy: np.ndarray, radius: float) -> np.ndarray:
    """Cell mask of the robot's start: its cell, or the nearest free cell when it is inflated-
    blocked (a robot touching clutter would otherwise reach nothing)."""
    free = grid.free_mask(radius)
    rc = grid.point_to_cell(np.asarray(xy, dtype=np.float64).reshape(1, 2))[0]
    mask = np.zeros(grid.shape, dtype=bool)
    if free[rc[0], rc[1]]:
        mask[rc[0], rc[1]] = True
        return mask
    if not free.any():
        return mask
    _, (ri, ci) = ndi.distance_transform_edt(~free, return_indices=True)
    mask[ri[rc[0], rc[1]], ci[rc[0], rc[1]]] = True
    return mask


def _disc_footprint(radius_cells: float) -> np.ndarray:
    k = int(np.floor(radius_cells))
    o = np.arange(-k, k + 1)
    return o[:, None] ** 2 + o[None, :] ** 2 <= radius_cells**2 + 1e-9


def _patch_cells(grid: GridMap, centers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rc = grid.point_to_cell(centers.reshape(-1, 2))
    return rc[:, 0], rc[:, 1]


def _exp_score(d: np.ndarray, scale: float) -> np.ndarray:
    out = np.zeros(np.shape(d), dtype=np.float64)
    ok = np.isfinite(d)
    out[ok] = np.exp(-np.asarray(d)[ok] / scale)
    return out


# ============================================================================ pick
def pick_scores(
    scene: Scene,
    robot_index: int,
    config: LabelConfig = DEFAULT_LABELS,
    grid: GridMap | None = None,
) -> np.ndarray:
    """Per-object pick score of robot ``robot_index`` (``(N,)`` float64 in [0, 1]).

    Parameters
    ----------
    scene : Scene
    robot_index : int
    config : LabelConfig
    grid : GridMap, optional
        :func:`planning_grid` of ``scene`` (pass it to share it between robots).
    """
    r = _check_index("robot_index", robot_index, scene.n_robots)
    if scene.n_objects == 0:
        return np.zeros(0)
    grid = planning_grid(scene) if grid is None else grid
    radius = _plan_radius(scene)
    dist = grid.distance_map(_snap_source(grid, scene.robot_poses[r, :2], radius), radius)
    d = np.array([
        np.min(dist[reach_region(grid, scene.robot, p, radius)], initial=np.inf)
        for p in scene.object_positions
    ])
    score = _exp_score(d, config.pick_scale)
    placed = match_targets(scene, tolerance=config.success_tol).object_target >= 0
    score[placed] *= config.placed_factor
    return score


def pick_label(
    scene: Scene,
    robot_index: int,
    geometry: NetGeometry,
    config: LabelConfig = DEFAULT_LABELS,
    grid: GridMap | None = None,
) -> np.ndarray:
    """Φ_pick label of robot ``robot_index``: ``(H_l, W_l)`` float32 (see the module docstring)."""
    scores = pick_scores(scene, robot_index, config, grid)
    g = geometry.grid_size
    label = np.zeros((g, g), dtype=np.float32)
    if scores.size:
        ij = geometry.patch_of_world(scene.object_positions)
        np.maximum.at(label, (ij[:, 0], ij[:, 1]), scores.astype(np.float32))
    return label


# ============================================================================ feas
def feas_label(
    scene: Scene,
    picked_object: int,
    other_picked: Sequence[int],
    geometry: NetGeometry,
    config: LabelConfig = DEFAULT_LABELS,
) -> np.ndarray:
    """Φ_feas label for placing ``picked_object``: ``(H_l, W_l)`` float32.

    Parameters
    ----------
    scene : Scene
    picked_object : int
        Object this robot picks.
    other_picked : sequence of int
        Objects the other robots pick this step (their surroundings count as dense).
    geometry : NetGeometry
    config : LabelConfig
    """
    o = _check_index("picked_object", picked_object, scene.n_objects)
    others = [_check_index("other_picked", p, scene.n_objects) for p in other_picked]
    g = geometry.grid_size
    radius = _plan_radius(scene)
    src = reach_region(planning_grid(scene), scene.robot, scene.object_positions[o], radius)
    grid = planning_grid(scene, exclude=[o])
    if not src.any():
        return np.zeros((g, g), dtype=np.float32)
    dist = grid.distance_map(src, radius)
    foot = _disc_footprint(scene.robot.reach / scene.cell_size)
    near = ndi.minimum_filter(dist, footprint=foot, mode="constant", cval=np.inf)
    centers = geometry.patch_centers_world().reshape(-1, 2)
    rows, cols = _patch_cells(grid, centers)
    score = _exp_score(near[rows, cols], config.feas_scale)
    score[~place_points_ok(scene, centers, o, check_robots=False)] = 0.0
    floor = np.delete(scene.object_positions, o, axis=0)
    dense = np.zeros(len(centers), dtype=bool)
    if len(floor):
        d = np.linalg.norm(centers[:, None, :] - floor[None, :, :], axis=-1)
        dense |= (d <= config.dense_radius).sum(axis=1) >= config.dense_count
    if others:
        d = np.linalg.norm(centers[:, None, :] - scene.object_positions[others][None], axis=-1)
        dense |= (d <= config.dense_radius).any(axis=1)
    score[dense] *= config.dense_factor
    return score.reshape(g, g).astype(np.float32)


# ============================================================================ qual
def qual_target(scene: Scene, picked_object: int, config: LabelConfig = DEFAULT_LABELS) -> int:
    """Index of ``t*``: the closest suitable target of ``picked_object``'s colour.

    Raises
    ------
    ValueError
        If no target has the object's colour.
    """
    o = _check_index("picked_object", picked_object, scene.n_objects)
    color = scene.object_colors[o]
    same = np.flatnonzero(scene.target_colors == color)
    if same.size == 0:
        raise ValueError(f"no target has the colour {int(color)} of object {o}")
    keep = np.ones(scene.n_objects, dtype=bool)
    keep[o] = False
    match = match_targets(
        scene.object_positions[keep], scene.object_colors[keep],
        scene.target_positions, scene.target_colors, tolerance=config.success_tol,
    )
    free = same[match.target_object[same] < 0]
    cand = free if free.size else same
    d = np.linalg.norm(scene.target_positions[cand] - scene.object_positions[o], axis=1)
    return int(cand[int(np.argmin(d))])


def qual_label(
    scene: Scene,
    picked_object: int,
    geometry: NetGeometry,
    config: LabelConfig = DEFAULT_LABELS,
) -> np.ndarray:
    """Φ_qual label for ``picked_object``: ``(H_l, W_l)`` float32, peak at ``t*``'s patch."""
    t = qual_target(scene, picked_object, config)
    centers = geometry.patch_centers_world()
    d = np.linalg.norm(centers - scene.target_positions[t], axis=-1)
    return np.exp(-d / config.qual_scale).astype(np.float32)
