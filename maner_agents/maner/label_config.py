"""Constants of MANER's label functions (:mod:`maner_agents.maner.labels`): the label mode
(``"efficient"``, the default, or ``"paper"``, section IV-B as written) and the distance -> score
maps. See the :mod:`~maner_agents.maner.labels` module docstring for what each one means."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["DEFAULT_LABELS", "LABEL_MODES", "PAPER_LABELS", "LabelConfig"]

#: Label modes of :class:`LabelConfig` (see the module docstring).
LABEL_MODES: tuple[str, ...] = ("efficient", "paper")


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
    mode : str
        One of :data:`LABEL_MODES`: ``"efficient"`` (default) or ``"paper"`` (IV-B as written).
    carry_weight : float
        Efficient pick: weight (>= 0) of the carry cost to the planned target in the pick score.
    park_factor : float
        Efficient pick: multiplier of cycle members (one of them must be parked first).
    wait_factor : float
        Efficient pick: multiplier of blocked objects that wait for their chain to move.
    unreachable_penalty : float
        Metres (>= 0) added to the Euclidean distance of an object-target pair whose carry cannot
        be driven now (efficient matching).
    route_factor : float
        Efficient pick: multiplier of ready objects the route plan (:func:`route_plan`) does not
        give robot ``r`` in this macro-step (1 disables the route plan).
    route_weight : float
        Route plan objective ``sum(legs) + route_weight * sum over macro-steps of max(legs)``
        (metres; the second term is the completion time times the speed, dwell aside).
    route_iters : int
        Local-search moves of the route plan per ready object (>= 0; 0: the greedy start).
    """

    pick_scale: float = 2.0
    placed_factor: float = 0.1
    feas_scale: float = 3.0
    dense_radius: float = 0.5
    dense_count: int = 3
    dense_factor: float = 0.5
    qual_scale: float = 1.0
    success_tol: float = 0.1
    mode: str = "efficient"
    carry_weight: float = 0.0
    park_factor: float = 0.5
    wait_factor: float = 0.1
    unreachable_penalty: float = 5.0
    route_factor: float = 0.25
    route_weight: float = 1.0
    route_iters: int = 60

    def __post_init__(self) -> None:
        if self.mode not in LABEL_MODES:
            raise ValueError(f"LabelConfig.mode must be one of {list(LABEL_MODES)}, "
                             f"got {self.mode!r}")
        for name in ("pick_scale", "feas_scale", "qual_scale", "dense_radius", "success_tol"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"LabelConfig.{name} must be a finite float > 0, got {v!r}")
        if not (isinstance(self.route_iters, int) and not isinstance(self.route_iters, bool)
                and self.route_iters >= 0):
            raise ValueError(
                f"LabelConfig.route_iters must be an int >= 0, got {self.route_iters!r}"
            )
        for name in ("carry_weight", "unreachable_penalty", "route_weight"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"LabelConfig.{name} must be a finite float >= 0, got {v!r}")
        for name in ("placed_factor", "dense_factor", "park_factor", "wait_factor",
                     "route_factor"):
            v = getattr(self, name)
            if not (0.0 <= v <= 1.0):
                raise ValueError(f"LabelConfig.{name} must be in [0, 1], got {v!r}")
        if not (isinstance(self.dense_count, int) and self.dense_count >= 1):
            raise ValueError(
                f"LabelConfig.dense_count must be an int >= 1, got {self.dense_count!r}"
            )


DEFAULT_LABELS = LabelConfig()
PAPER_LABELS = LabelConfig(mode="paper")
