"""Hyper-parameters of MANER's Algorithm 1 (:class:`ManerPolicyConfig`) and its variants."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

__all__ = ["ASSIGNMENTS", "LABEL_PRESETS", "PARKINGS", "VARIANTS", "ManerPolicyConfig",
           "use_full_heatmaps"]

#: Variants accepted by :class:`~maner_agents.maner.policy.ManerPolicy` /
#: :func:`~maner_agents.maner.policy.make_policy` (see :mod:`maner_agents.maner.policy`).
VARIANTS: tuple[str, ...] = ("maner", "k1", "no-pick", "no-place", "oracle", "oracle-pick",
                             "oracle-place")

#: Label and rule presets (``ManerPolicyConfig.labels``): ``"efficient"`` (default) or
#: ``"paper"`` (the paper's IV-B labels and the plain rules of Algorithm 1, for Table IV).
LABEL_PRESETS: tuple[str, ...] = ("efficient", "paper")
ASSIGNMENTS: tuple[str, ...] = ("greedy", "joint")
PARKINGS: tuple[str, ...] = ("blocking", "cycles")

@dataclass(frozen=True)
class ManerPolicyConfig:
    """Hyper-parameters of Algorithm 1 (defaults: the paper's where it states them).

    Attributes
    ----------
    variant : str
        One of :data:`VARIANTS`.
    k : int
        Regions proposed per (robot, object) pair (paper: 3; forced to 1 by ``variant="k1"``).
    alpha : float
        Filter threshold in (0, 1): patches with ``Q_place > alpha * max Q_place`` are kept for
        k-means (paper line 21; the paper does not state its value).
    w_feas, w_qual : float
        Weights of ``Q_feas`` and ``Q_qual`` in ``Q_place``, each in (0, 1) (paper: 0.2, 0.8).
    kmeans_n_init : int
        k-means restarts (>= 1).
    max_plan_calls : int
        Most σ calls per decision (>= 1).
    plan_budget : int or None
        σ expansion budget per call (deterministic); ``None`` (default) uses the env's
        ``planner_budget`` from the reset infos, so σ accepts what the env's σ would (a
        smaller budget is faster but rejects long multi-robot plans the env could execute).
    heuristic_weight : float
        σ heuristic weight (the planner's default, 2.0).
    place_margin : float
        Metres of slack (>= 0) added to the env's place rule for perception error.
    skip_placed : bool
        Do not pick objects perceived at a target (Φ_pick's label scores them x0.1; moving them
        only costs time).
    stall_steps : int
        Decisions without a newly placed object after which the ``cuts_access`` check is
        waived (at ``2 * stall_steps``, outside recovery) (>= 1).
    tabu_steps : int
        Decisions during which a (robot, object) pair that made no progress, or that σ could
        not plan (the robot waited), is not offered again (>= 0; 0 disables).
    avoid_targets : bool
        Snap region centres only to place points clear of the targets the object cannot fill
        (an intermediate spot must not block another object's target); suitable targets stay
        allowed.
    hold_parked : bool
        Offer only purposeful moves (ready or blocking objects, see the module docstring),
        with recovery, step-aside and relocation when none exists; ``False`` offers every
        reachable unplaced object (the plain reading of Algorithm 1).
    relocate_distance : float
        Metres (> 0): an idle robot that relocates after a σ failure re-places a placed object
        at least this far away (see :meth:`ManerPolicy._step_aside`).
    num_threads : int or None
        ``torch.set_num_threads`` value applied when the policy is created (``None``: leave
        torch's setting).
    labels : str
        One of :data:`LABEL_PRESETS`: the oracle's label mode
        (:attr:`maner_agents.maner.labels.LabelConfig.mode`) and the preset of the four rule
        options below (each ``None`` follows it). ``"paper"`` is the paper-faithful variant
        (``maner[labels=paper]``, ``maner-oracle[labels=paper]``).
    assignment : str or None
        Object selection: ``"greedy"`` (paper: highest remaining (robot, object) ``Q_pick``
        first) or ``"joint"`` (one assignment maximising the summed ``log Q_pick``, i.e.
        minimising the summed cost the pick label encodes).
    parking : str or None
        What may be parked: ``"blocking"`` (paper rules: any object on a target still needed)
        or ``"cycles"`` (objects go to their planned target when it is free; of a blocking
        cycle -- each object waits for the next -- one member per decision is parked; objects
        whose chain must move first wait).
    makespan_weight : float or None
        σ ranks region combinations by ``sum + makespan_weight * max`` of the robots' costs
        (paper preset: 0; efficient: 1).
    quality_weight : float or None
        Weight (>= 0) of a place point's quality cost ``-quality_scale * log Q_qual`` (the
        distance to the target the object is planned for) in σ's ranking cost (paper: 0;
        efficient: 1).
    quality_scale : float
        Length scale (m) decoding ``Q_qual`` into a distance (the label's ``qual_scale``).
    carry_weight : float or None
        Oracle only: :attr:`~maner_agents.maner.labels.LabelConfig.carry_weight` of the pick
        label (``None``: the label default).
    route_factor : float or None
        Oracle only: :attr:`~maner_agents.maner.labels.LabelConfig.route_factor` of the pick
        label (``1.0`` turns the route plan off; ``None``: the label default).
    reselect_unplanned : bool
        Efficient rules (``parking="cycles"``) only: a robot σ could not plan a path for
        chooses again, and its object is offered to the idle robots (not to it); ``False``:
        only robots whose place points clash with the team's choose again.
    avoid_stranding : bool
        σ plans a region combination without the robots whose moves would strand a goal
        (:func:`maner_env.stranding.safe_moves` on the perceived scene: placed objects walling
        a misplaced object or open target off from every robot), and a decision in which that
        leaves every robot waiting is made again without the guard. Off by default in both
        presets: at 3 x 16 (50 certified scenes) it changed SR by +0.2 [-0.2, 0.9] points and
        DT by 1.02x [1.00, 1.05] (``maner``; ``maner-oracle``: 0.0 points, 1.01x), unlike the
        classical baselines, whose Greedy it lifts from 765 to 779 placed objects of 800.
    bare_fallback : bool
        Reach a goal (an object's pick region, a place point) at the bare robot radius where
        the planning margin walls it off, as σ does (:func:`maner_env.rules.pick_place_goals`);
        ``False``: at the planning radius only (before this option existed), which refuses
        targets in narrow pockets that σ and the classical baselines reach.
    full_heatmaps : bool
        Evaluate every heatmap of lines 9 and 15-16 in each decision: Φ_pick for every robot,
        Φ_feas (and, with ``quality_weight`` 0, Φ_qual) for every picked object. ``False``
        (default) evaluates only those whose values can change the decision -- Φ_pick for
        robots offered an object, Φ_feas when ``Q_place`` ranks more valid patches than ``k``
        (with at most ``k`` every valid patch becomes a region whatever its score) -- and
        leaves the others NaN in :class:`~.decision.Decision`. The same decisions up to the
        last float bits of a batch size (1e-7 on the heatmaps), about a quarter less network
        time. :mod:`.candidates` and ``maner render`` switch it on (:func:`use_full_heatmaps`:
        they read every heatmap).
    """

    variant: str = "maner"
    k: int = 3
    alpha: float = 0.8
    w_feas: float = 0.2
    w_qual: float = 0.8
    kmeans_n_init: int = 2
    max_plan_calls: int = 4
    plan_budget: int | None = None
    heuristic_weight: float = 2.0
    place_margin: float = 0.02
    skip_placed: bool = True
    stall_steps: int = 4
    tabu_steps: int = 3
    avoid_targets: bool = True
    hold_parked: bool = True
    relocate_distance: float = 1.0
    num_threads: int | None = 1
    labels: str = "efficient"
    assignment: str | None = None
    parking: str | None = None
    makespan_weight: float | None = None
    quality_weight: float | None = None
    quality_scale: float = 1.0
    carry_weight: float | None = None
    route_factor: float | None = None
    reselect_unplanned: bool = True
    avoid_stranding: bool = False
    bare_fallback: bool = True
    full_heatmaps: bool = False

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {list(VARIANTS)}, got {self.variant!r}")
        if self.labels not in LABEL_PRESETS:
            raise ValueError(f"labels must be one of {list(LABEL_PRESETS)}, got {self.labels!r}")
        if self.assignment is not None and self.assignment not in ASSIGNMENTS:
            raise ValueError(f"assignment must be None or one of {list(ASSIGNMENTS)}, "
                             f"got {self.assignment!r}")
        if self.parking is not None and self.parking not in PARKINGS:
            raise ValueError(f"parking must be None or one of {list(PARKINGS)}, "
                             f"got {self.parking!r}")
        for name in ("makespan_weight", "quality_weight", "carry_weight"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and not isinstance(v, bool)
                                      and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be None or a finite float >= 0, got {v!r}")
        rf = self.route_factor
        if rf is not None and not (isinstance(rf, (int, float)) and not isinstance(rf, bool)
                                   and 0.0 <= rf <= 1.0):
            raise ValueError(f"route_factor must be None or a float in [0, 1], got {rf!r}")
        if not isinstance(self.avoid_stranding, bool):
            raise ValueError(f"avoid_stranding must be a bool, got {self.avoid_stranding!r}")
        if not isinstance(self.full_heatmaps, bool):
            raise ValueError(f"full_heatmaps must be a bool, got {self.full_heatmaps!r}")
        if not isinstance(self.bare_fallback, bool):
            raise ValueError(f"bare_fallback must be a bool, got {self.bare_fallback!r}")
        if not isinstance(self.reselect_unplanned, bool):
            raise ValueError(f"reselect_unplanned must be a bool, got {self.reselect_unplanned!r}")
        if not (math.isfinite(self.quality_scale) and self.quality_scale > 0):
            raise ValueError(f"quality_scale must be > 0 metres, got {self.quality_scale!r}")
        for name, lo in (("k", 1), ("kmeans_n_init", 1), ("max_plan_calls", 1),
                         ("stall_steps", 1), ("tabu_steps", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ValueError(f"{name} must be an int >= {lo}, got {v!r}")
        if not (0.0 < float(self.alpha) < 1.0):
            raise ValueError(f"alpha must be in (0, 1), got {self.alpha!r}")
        for name in ("w_feas", "w_qual"):
            v = getattr(self, name)
            if not (0.0 < float(v) < 1.0):
                raise ValueError(f"{name} must be in (0, 1), got {v!r}")
        if self.plan_budget is not None and (
            isinstance(self.plan_budget, bool) or int(self.plan_budget) != self.plan_budget
            or self.plan_budget < 1
        ):
            raise ValueError(f"plan_budget must be None or an int >= 1, got {self.plan_budget!r}")
        if not (math.isfinite(self.heuristic_weight) and self.heuristic_weight >= 1.0):
            raise ValueError(f"heuristic_weight must be >= 1, got {self.heuristic_weight!r}")
        if not (math.isfinite(self.relocate_distance) and self.relocate_distance > 0):
            raise ValueError(
                f"relocate_distance must be > 0 metres, got {self.relocate_distance!r}"
            )
        if not (math.isfinite(self.place_margin) and self.place_margin >= 0):
            raise ValueError(f"place_margin must be >= 0 metres, got {self.place_margin!r}")
        if self.num_threads is not None and (
            isinstance(self.num_threads, bool) or not isinstance(self.num_threads, int)
            or self.num_threads < 1
        ):
            raise ValueError(f"num_threads must be None or an int >= 1, got {self.num_threads!r}")

    @property
    def paper(self) -> bool:
        """Whether the paper preset is selected (``labels="paper"``)."""
        return self.labels == "paper"

    @property
    def rule_assignment(self) -> str:
        """Resolved :attr:`assignment`."""
        if self.assignment is not None:
            return self.assignment
        return "greedy" if self.paper else "joint"

    @property
    def rule_parking(self) -> str:
        """Resolved :attr:`parking`."""
        if self.parking is not None:
            return self.parking
        return "blocking" if self.paper else "cycles"

    @property
    def rule_makespan_weight(self) -> float:
        """Resolved :attr:`makespan_weight`."""
        if self.makespan_weight is not None:
            return float(self.makespan_weight)
        return 0.0 if self.paper else 1.0

    @property
    def rule_quality_weight(self) -> float:
        """Resolved :attr:`quality_weight`."""
        if self.quality_weight is not None:
            return float(self.quality_weight)
        return 0.0 if self.paper else 1.0

    @property
    def effective_k(self) -> int:
        """Regions per pair actually used (1 for ``variant="k1"``)."""
        return 1 if self.variant == "k1" else int(self.k)


def use_full_heatmaps(policy: Any) -> None:
    """Switch a MANER policy's :attr:`ManerPolicyConfig.full_heatmaps` on (for code that shows
    or reads every heatmap of a decision: the decisions stay the same); any other policy, or
    one already evaluating every heatmap, is left as it is."""
    config = getattr(policy, "config", None)
    if isinstance(config, ManerPolicyConfig) and not config.full_heatmaps:
        policy.config = replace(config, full_heatmaps=True)
