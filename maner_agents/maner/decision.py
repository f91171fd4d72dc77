"""Decision records of MANER's Algorithm 1: what one :meth:`ManerPolicy.act` computed.

:class:`Context` is the perception a decision works from, :class:`RobotDecision` what it decided
for one robot and :class:`Decision` everything it computed (heatmaps, regions, σ's plan,
timings), kept as :attr:`ManerPolicy.last_decision` for :mod:`maner_agents.maner.visualize`
and the tests.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Context", "Decision", "RobotDecision"]


@dataclass
class RobotDecision:
    """What Algorithm 1 decided for one robot in one macro-step.

    Attributes
    ----------
    robot : int
        Robot index.
    position : np.ndarray
        ``(2,)`` robot position used (perceived, or odometry when perception missed it).
    object_index : int or None
        Index of the picked object in the decision's perception estimate (``None``: waits).
    object_xy, object_uv : np.ndarray or None
        The picked object's world position and pixel centroid.
    filtered : np.ndarray or None
        ``(H_l, W_l)`` bool: the filtered set ``S`` (None for ``no-place``).
    valid_patches : np.ndarray or None
        ``(H_l, W_l)`` bool: patches holding a valid place point (``V_r``).
    region_labels : np.ndarray or None
        ``(H_l, W_l)`` int: k-means cluster of each patch of ``S``, -1 elsewhere.
    region_centers : np.ndarray
        ``(k_r, 2)`` world centres of the regions (k-means centres, or the random points).
    place_xy : np.ndarray
        ``(k_r, 2)`` snapped place point of each region (world metres).
    place_target : np.ndarray
        ``(k_r,)`` int: index of the perceived target a place point fills, -1 if none.
    place_cost : np.ndarray
        ``(k_r,)`` driving distance robot -> pick region -> place point (metres, from the
        distance maps).
    place_quality : np.ndarray
        ``(k_r,)`` quality cost of each place point, ``-quality_scale * log Q_qual`` at its
        patch (metres: the distance to the target the object is planned for); zeros when σ's
        ranking does not use it.
    chosen : int or None
        Index of the region σ chose (``None``: the robot waits).
    status : str
        ``"pick-place"``, or why the robot waits.
    """

    robot: int
    position: np.ndarray
    object_index: int | None = None
    object_xy: np.ndarray | None = None
    object_uv: np.ndarray | None = None
    filtered: np.ndarray | None = None
    valid_patches: np.ndarray | None = None
    region_labels: np.ndarray | None = None
    region_centers: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    place_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    place_target: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    place_cost: np.ndarray = field(default_factory=lambda: np.zeros(0))
    place_quality: np.ndarray = field(default_factory=lambda: np.zeros(0))
    chosen: int | None = None
    status: str = "wait: no object"


@dataclass
class Decision:
    """Everything one :meth:`ManerPolicy.act` call computed (for visualisation and tests).

    Attributes
    ----------
    step : int
        Decision index within the episode (0-based).
    q_pick : np.ndarray or None
        ``(m, H_l, W_l)`` Φ_pick heatmaps (``None`` for ``no-pick``); NaN rows: not evaluated
        (robots offered no object, unless ``ManerPolicyConfig.full_heatmaps``).
    q_feas, q_qual, q_place : np.ndarray or None
        ``(m, H_l, W_l)`` heatmaps of the robots that picked an object (zeros for the others;
        ``None`` for ``no-place`` or when no robot picked); NaN rows: not evaluated (the
        robot's ``Q_place`` was not read, unless ``full_heatmaps``).
    robots : list of RobotDecision
    estimate : SceneEstimate
        Perception of ``Z_t``.
    target_estimate : SceneEstimate
        Perception of ``Z_T``.
    scene : Scene
        The perceived scene (estimates in the env's Scene form).
    geometry : NetGeometry
        Patch <-> pixel <-> world mapping of the heatmaps.
    offerable : np.ndarray or None
        ``(m, n)`` bool: the (robot, object) pairs object selection could choose from.
    combinations_ranked : int
        Region combinations that passed the cheap checks.
    plan_calls : int
        σ calls made.
    stranding_drops : int
        Robots left out of a σ call because their move would strand a goal (summed over the
        combinations tried; :attr:`ManerPolicyConfig.avoid_stranding`).
    plan : PlanResult or None
        σ's result for the chosen combination.
    plan_inputs : dict
        ``grid``, ``starts``, ``goals``, ``radius``, ``speed``, ``dwell`` of that σ call (to
        re-check it with :func:`maner_env.planning.validate_paths`).
    timings : dict
        Seconds spent in ``perception``, ``networks``, ``kmeans``, ``sigma`` and ``total``.
    actions : dict
        The returned actions.
    """

    step: int
    q_pick: np.ndarray | None
    q_feas: np.ndarray | None
    q_qual: np.ndarray | None
    q_place: np.ndarray | None
    robots: list[RobotDecision]
    estimate: Any
    target_estimate: Any
    scene: Any
    geometry: Any
    offerable: np.ndarray | None = None
    combinations_ranked: int = 0
    plan_calls: int = 0
    stranding_drops: int = 0
    plan: Any = None
    plan_inputs: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    actions: dict[str, Any] = field(default_factory=dict)


@dataclass
class Context:
    """What perception gave one decision (shared by the steps of Algorithm 1).

    Attributes
    ----------
    current, target : np.ndarray
        ``Z_t`` and ``Z_T`` (uint8 ``(S, S, 3)``).
    estimate, target_estimate : SceneEstimate
        Perception of ``Z_t`` and ``Z_T``.
    robot_positions : np.ndarray
        ``(m, 2)`` robot positions used (perceived, or odometry where perception missed one).
    geometry : NetGeometry
        Patch <-> pixel <-> world mapping of the heatmaps.
    spec : RobotSpec
    """

    current: np.ndarray
    target: np.ndarray
    estimate: Any
    target_estimate: Any
    robot_positions: np.ndarray
    geometry: Any
    spec: Any
