"""One-to-one matching of objects to same-coloured targets: "is the scene arranged?".

Same-coloured objects are interchangeable: target ``j`` is satisfied when *some* object of
colour ``target_colors[j]`` lies within ``tolerance`` metres of it, each object satisfying at
most one target. Per colour, a rectangular assignment (``scipy.optimize.linear_sum_assignment``)
first maximises the number of pairs within tolerance and, among maximum matchings, minimises
their total distance. Used for rewards, termination and metrics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

#: Slack (metres) added to the tolerance so that a distance of exactly ``tolerance`` counts
#: despite floating-point rounding of the coordinates.
TOLERANCE_SLACK: float = 1e-9


@dataclass(frozen=True)
class MatchResult:
    """Outcome of :func:`match_targets`.

    Attributes
    ----------
    placed : int
        Number of satisfied targets (= matched pairs).
    target_object : np.ndarray
        ``(N_targets,)`` int64: index of the object matched to each target, or -1.
    object_target : np.ndarray
        ``(N_objects,)`` int64: index of the target each object satisfies, or -1.
    """

    placed: int
    target_object: np.ndarray
    object_target: np.ndarray

    @property
    def n_targets(self) -> int:
        """Number of targets."""
        return int(self.target_object.shape[0])

    @property
    def all_placed(self) -> bool:
        """True when every target is satisfied."""
        return self.placed == self.n_targets


def _as_points(name: str, value: Any) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.size == 0:
        arr = arr.reshape(0, 2)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2), got {np.shape(value)}")
    return arr


def _as_colors(name: str, value: Any, n: int) -> np.ndarray:
    arr = np.asarray(value)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must hold integer colour classes, got dtype {arr.dtype}")
    return arr.astype(np.int64, copy=False)


def match_targets(
    scene_or_positions: Any,
    object_colors: Any = None,
    target_positions: Any = None,
    target_colors: Any = None,
    *,
    tolerance: float,
) -> MatchResult:
    """Match objects to same-coloured targets one-to-one within ``tolerance`` metres.

    Parameters
    ----------
    scene_or_positions : Scene or array_like
        Either a :class:`~maner_env.scene.Scene` (then the other positional arguments must be
        omitted) or the ``(N, 2)`` object positions in metres.
    object_colors : array_like, optional
        ``(N,)`` integer colour class per object.
    target_positions : array_like, optional
        ``(K, 2)`` target positions in metres.
    target_colors : array_like, optional
        ``(K,)`` integer colour class per target.
    tolerance : float
        Largest object-target distance (metres, inclusive up to :data:`TOLERANCE_SLACK`) that
        counts as placed; must be >= 0.

    Returns
    -------
    MatchResult
        Placed count and the matching in both directions. ``N`` and ``K`` may differ (e.g.
        perceived scenes); unmatched entries are -1.
    """
    if not isinstance(tolerance, (int, float, np.floating, np.integer)) or isinstance(
        tolerance, bool
    ) or not math.isfinite(float(tolerance)) or float(tolerance) < 0:
        raise ValueError(f"tolerance must be a finite float >= 0 (metres), got {tolerance!r}")
    tol = float(tolerance)
    if hasattr(scene_or_positions, "object_positions"):
        if object_colors is not None or target_positions is not None or target_colors is not None:
            raise ValueError("pass either a Scene or the four arrays, not both")
        scene = scene_or_positions
        obj_p, obj_c = scene.object_positions, scene.object_colors
        tgt_p, tgt_c = scene.target_positions, scene.target_colors
    else:
        if object_colors is None or target_positions is None or target_colors is None:
            raise ValueError(
                "object_colors, target_positions and target_colors are required with positions"
            )
        obj_p, obj_c, tgt_p, tgt_c = (
            scene_or_positions, object_colors, target_positions, target_colors,
        )
    obj_p = _as_points("object_positions", obj_p)
    tgt_p = _as_points("target_positions", tgt_p)
    obj_c = _as_colors("object_colors", obj_c, obj_p.shape[0])
    tgt_c = _as_colors("target_colors", tgt_c, tgt_p.shape[0])

    target_object = np.full(tgt_p.shape[0], -1, dtype=np.int64)
    object_target = np.full(obj_p.shape[0], -1, dtype=np.int64)
    for color in np.intersect1d(obj_c, tgt_c):
        oi = np.flatnonzero(obj_c == color)
        ti = np.flatnonzero(tgt_c == color)
        d = np.linalg.norm(obj_p[oi, None, :] - tgt_p[None, ti, :], axis=-1)
        ok = d <= tol + TOLERANCE_SLACK
        if not ok.any():
            continue
        # Any pair outside tolerance costs more than all in-tolerance pairs together, so the
        # assignment maximises the in-tolerance count first, then minimises their distance.
        big = (min(d.shape) + 1) * (tol + 1.0)
        rows, cols = linear_sum_assignment(np.where(ok, d, big))
        keep = ok[rows, cols]
        target_object[ti[cols[keep]]] = oi[rows[keep]]
        object_target[oi[rows[keep]]] = ti[cols[keep]]
    placed = int(np.count_nonzero(target_object >= 0))
    return MatchResult(placed, target_object, object_target)


def placed_count(scene: Any, tolerance: float) -> int:
    """Number of targets of ``scene`` satisfied within ``tolerance`` metres."""
    return match_targets(scene, tolerance=tolerance).placed


def all_placed(scene: Any, tolerance: float) -> bool:
    """True when every target of ``scene`` is satisfied within ``tolerance`` metres."""
    return match_targets(scene, tolerance=tolerance).all_placed
