"""MANER's decision loop (paper Algorithm 1) as a benchmarkable policy, its ablations and oracle.

Each macro-step :meth:`ManerPolicy.act` runs, from the observations only:

1. **Perception** (``Φ_seg``, :func:`maner_agents.perception.perceive`): objects, robots and
   obstacles of ``Z_t``; the targets of ``Z_T`` once per episode. A robot perception misses
   falls back to its odometry pose. From the estimate a *perceived scene* is built (static
   occupancy sampled from the obstacle mask on the env's ``cell_size`` grid, objects, robots,
   targets) and the planning grid the env gives σ (static ∪ object discs, robot radius
   ``radius + PLAN_MARGIN``) with its distance maps.
2. **Object selection** (lines 7-11): one batched Φ_pick call (all robots) gives
   ``Q_pick`` ``(m, H_l, W_l)``. An object's score for robot ``r`` is ``Q_pick[r]`` at the patch
   holding its centre. Robots are served greedily by the highest remaining (robot, object)
   score, *one object per robot and one patch per object* (a taken patch is masked for the
   others); patches without objects are ignored. Offered to robot ``r`` are the objects it can
   reach (a free cell within reach in its free-space component), not perceived at a target
   already, not tabu (a (robot, object) pair whose last pick-place did not move the object or
   that σ could not plan, for ``tabu_steps`` decisions) and, with ``hold_parked``, only
   *purposeful* moves: objects with a suitable target (a target of their colour not matched by
   another object) that is a valid place point for ``r`` ("ready"), or objects standing on a
   target an unplaced object still needs ("blocking": they must make room). When no robot has
   a purposeful move the policy is in *recovery*: it offers the objects, placed ones included,
   whose removal brings unreachable *key points* (unplaced objects, unfilled targets) back
   within reach, else any reachable unplaced object. Idle robots *step aside*
   (:meth:`ManerPolicy._step_aside`): one standing where it blocks a target still to fill, or
   any idle robot after a decision in which σ found no path (idle robots are σ's static
   obstacles), moves an unplaced object, or relocates by re-placing a placed object where it
   lies. A robot left without an object waits.
3. **Region proposal** (lines 12-24): one batched call each of Φ_feas (``B_t`` + ``M_f``) and
   Φ_qual (``Z_t``, ``Z_T``, ``M_seg``) for the (robot, object) pairs, ``Q_place = w_f Q_feas +
   w_q Q_qual``. The filtered set is ``S = {(u, v) in V_r : Q_place(u, v) > alpha *
   max_{V_r} Q_place}``, padded with the next-best patches of ``V_r`` when fewer than ``k``
   pass, where ``V_r`` are the patches holding at least one *valid place point* for this robot
   and object (the env's place rule with a safety margin: the object disc clear of obstacles,
   of the arena border, of the other objects and of every robot's disc, and a free cell of the
   robot's component within reach). For a ready object (not blocking) the valid place points
   are its valid suitable targets only -- a parking move would be wasted; when none of them
   fits (below) and the team made no progress in the last decision, it is parked instead. A
   parking move's points keep the robot from ending where it would stand on a target still to
   fill, and avoid the targets the object cannot fill. ``S`` is clustered by k-means
   (scikit-learn, seeded, weights ``Q_place``) into ``k`` regions (fewer when ``|S| < k``).
   Each region centre is **snapped** to a place point that *fits*: the closest valid suitable
   target in the region, else the nearest valid place point (cell centre), where a point fits
   when σ's goals stay connected to the robot's start with its footprint blocked
   (``keeps_route``) and putting the object there takes no key point out of every robot's reach
   (``cuts_access``, lifted object removed; waived after ``2 * stall_steps`` decisions without
   progress outside recovery).
4. **σ selects the regions** (line 25): the ``prod_r k_r`` region combinations are ranked
   cheaply -- first by the number of distinct suitable targets they fill (descending), then by
   the summed driving distance robot -> pick region -> place point from the distance maps
   (ascending); combinations whose place points are closer than two object radii (plus
   margin) are dropped. σ (:func:`maner_env.planning.plan`, the env's semantics: reach-region
   goals, pick/place dwell, the env's deterministic expansion budget, ``partial=True``) is
   called on them in that order until one plans every robot, at most ``max_plan_calls`` times;
   otherwise the combination that planned the most robots wins and its unplanned robots wait.
5. Actions: pick point = the object's perceived pixel centroid, place point = the chosen
   place point in pixels (through the episode's camera estimate).

Networks run batched under ``torch.inference_mode`` with ``torch.set_num_threads(num_threads)``
(1 by default: the paper's "1 CPU"). Every random choice (k-means init, ablation draws, σ
seeds) comes from one ``np.random.Generator`` seeded by ``reset(seed=...)``, so the same seed
and observations give the same actions.

Variants (``variant=``; registry names in parentheses)
------------------------------------------------------
``"maner"`` (``maner``)
    Algorithm 1 with the shipped networks.
``"k1"`` (``maner-k1``)
    One region per (robot, object) pair (``k = 1``).
``"no-pick"`` (``maner-no-pick``)
    Without object selection: each robot gets a uniformly random object among the objects the
    full policy would offer it (unique per robot); Φ_pick is not evaluated.
``"no-place"`` (``maner-no-place``)
    Without region proposal: ``k`` uniformly random valid place points per pair instead of
    Φ_feas / Φ_qual / k-means; σ still chooses among them.
``"oracle"`` (:class:`ManerOraclePolicy`, ``maner-oracle``)
    The networks replaced by their teachers, the label functions of
    :mod:`maner_agents.maner.labels` computed on the privileged ground-truth scene
    (``requires_privileged_scene = True``); everything else as ``"maner"``.

The last decision's heatmaps, regions and plan are kept in :attr:`ManerPolicy.last_decision`
(a :class:`Decision`) for :mod:`maner_agents.maner.visualize`.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from maner_agents.policy import BasePolicy

from .workspace import Workspace, goals_for, sigma_grid

__all__ = [
    "DEFAULT_WEIGHTS_DIR",
    "VARIANTS",
    "Decision",
    "ManerOraclePolicy",
    "ManerPolicy",
    "ManerPolicyConfig",
    "RobotDecision",
    "find_weights",
    "make_policy",
    "perceived_scene",
]

#: Variants accepted by :class:`ManerPolicy` / :func:`make_policy` (see the module docstring).
VARIANTS: tuple[str, ...] = ("maner", "k1", "no-pick", "no-place", "oracle")

#: Where :meth:`ManerPolicy.from_pretrained` looks for the shipped weights by default.
DEFAULT_WEIGHTS_DIR: Path = Path(__file__).resolve().parent.parent / "weights"

_NETS: tuple[str, ...] = ("pick", "feas", "qual")
_BIG = 1e18


# ============================================================================ configuration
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

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {list(VARIANTS)}, got {self.variant!r}")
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
    def effective_k(self) -> int:
        """Regions per pair actually used (1 for ``variant="k1"``)."""
        return 1 if self.variant == "k1" else int(self.k)


# ============================================================================ decision record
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
        ``(m, H_l, W_l)`` Φ_pick heatmaps (``None`` for ``no-pick``).
    q_feas, q_qual, q_place : np.ndarray or None
        ``(m, H_l, W_l)`` heatmaps of the robots that picked an object (zeros for the others;
        ``None`` for ``no-place`` or when no robot picked).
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
    plan: Any = None
    plan_inputs: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    actions: dict[str, Any] = field(default_factory=dict)


# ============================================================================ perceived scene
def perceived_scene(estimate: Any, target_estimate: Any, camera: Any, robot: Any,
                    cell_size: float, robot_positions: np.ndarray | None = None) -> Any:
    """A :class:`~maner_env.scene.Scene` built from perception (no privileged information).

    The static occupancy is the perceived obstacle mask sampled at the centres of a
    ``cell_size`` grid covering the (estimated) arena, ``floor(side / cell_size)`` cells a side
    as the generator makes it; objects, robots and targets are the perceived ones.

    Parameters
    ----------
    estimate, target_estimate : SceneEstimate
        Perception of ``Z_t`` and of ``Z_T``.
    camera : Camera
        The calibration perception used.
    robot : RobotSpec
    cell_size : float
        Planning cell side in metres (the env's ``cell_size``), > 0.
    robot_positions : np.ndarray, optional
        ``(M, 2)`` positions to use instead of the perceived ones (e.g. odometry fallbacks).

    Returns
    -------
    Scene
    """
    import cv2

    from maner_env.palette import OBJECT_CLASS_RGB
    from maner_env.scene import Scene

    if not (math.isfinite(cell_size) and cell_size > 0):
        raise ValueError(f"cell_size must be a finite float > 0 metres, got {cell_size!r}")
    side = camera.image_size / camera.pixels_per_meter
    n = max(1, int(math.floor(side / cell_size + 1e-6)))
    c = (np.arange(n) + 0.5) * cell_size
    xx, yy = np.meshgrid(c, c)
    uv = camera.world_to_pixel(np.stack([xx, yy], axis=-1)) - 0.5
    sampled = cv2.remap(np.asarray(estimate.obstacle_mask, dtype=np.float32),
                        uv[..., 0].astype(np.float32), uv[..., 1].astype(np.float32),
                        cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    occ = sampled >= 0.5
    pos = (np.asarray(estimate.robot_positions, dtype=np.float64).reshape(-1, 2)
           if robot_positions is None else np.asarray(robot_positions, dtype=np.float64))
    heading = np.asarray(getattr(estimate, "robot_headings", np.zeros(len(pos))), np.float64)
    heading = np.nan_to_num(heading[: len(pos)], nan=0.0)
    if len(heading) < len(pos):
        heading = np.concatenate([heading, np.zeros(len(pos) - len(heading))])
    obj_c = np.asarray(estimate.object_colors, dtype=np.int64)
    tgt_c = np.asarray(target_estimate.object_colors, dtype=np.int64)
    palette = np.asarray(OBJECT_CLASS_RGB, dtype=np.uint8)
    return Scene(
        arena_size=float(side),
        robot_poses=np.column_stack([pos, heading]),
        object_positions=np.asarray(estimate.object_positions, dtype=np.float64).reshape(-1, 2),
        object_colors=obj_c,
        object_rgb=palette[obj_c] if obj_c.size else np.zeros((0, 3), np.uint8),
        target_positions=np.asarray(target_estimate.object_positions,
                                    dtype=np.float64).reshape(-1, 2),
        target_colors=tgt_c,
        obstacles=(),
        occupancy=occ,
        cell_size=float(cell_size),
        floor_gray=int(round(float(getattr(estimate, "floor_gray", 200.0)))),
        task="unknown",
        robot=robot,
    )


# ============================================================================ heatmap sources
class _NetworkHeatmaps:
    """Φ_pick, Φ_feas, Φ_qual evaluated on encoded perception (batched per network)."""

    def __init__(self, nets: Mapping[str, Any]) -> None:
        self.nets = dict(nets)
        configs = {name: net.config for name, net in self.nets.items()}
        first = next(iter(configs.values()))
        for name, cfg in configs.items():
            if (cfg.image_size, cfg.patch_size) != (first.image_size, first.patch_size):
                raise ValueError(
                    f"the networks must share image_size and patch_size; {name!r} has "
                    f"({cfg.image_size}, {cfg.patch_size}), expected "
                    f"({first.image_size}, {first.patch_size})"
                )
        self.net_config = first

    def _run(self, name: str, imgs: np.ndarray | None, maps: np.ndarray) -> np.ndarray:
        import torch

        with torch.inference_mode():
            return self.nets[name].predict(imgs, maps, batch_size=max(1, len(maps)))

    def pick(self, ctx: _Context) -> np.ndarray:
        from .encoding import pick_input

        pos = ctx.robot_positions
        inputs = [pick_input(ctx.current, ctx.target, pos[r], np.delete(pos, r, axis=0),
                             ctx.geometry, ctx.spec) for r in range(len(pos))]
        imgs = np.stack([x.img for x in inputs])
        maps = np.stack([x.map for x in inputs])
        return self._run("pick", imgs, maps)

    def place(self, ctx: _Context, picked: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        from .encoding import feas_input, qual_input

        est = ctx.estimate
        pos = np.asarray(est.object_positions, dtype=np.float64).reshape(-1, 2)
        feas, qual = [], []
        for a, o in enumerate(picked):
            others = [q for b, q in enumerate(picked) if b != a]
            feas.append(feas_input(est.blocked, pos[o], pos[others], ctx.geometry, ctx.spec))
            qual.append(qual_input(ctx.current, ctx.target, est.object_mask(int(o)),
                                   int(est.object_colors[o]), ctx.geometry))
        q_f = self._run("feas", None, np.stack([x.map for x in feas]))
        q_q = self._run("qual", np.stack([x.img for x in qual]), np.stack([x.map for x in qual]))
        return q_f, q_q


class _LabelHeatmaps:
    """The networks' teachers: label functions on the privileged ground-truth scene."""

    def __init__(self, label_config: Any = None) -> None:
        from .labels import DEFAULT_LABELS

        self.label_config = DEFAULT_LABELS if label_config is None else label_config
        self.scene: Any = None

    def _scene_index(self, ctx: _Context, objects: Sequence[int]) -> list[int]:
        """Ground-truth index of perceived objects (nearest true object of the same colour)."""
        truth = self.scene
        out = []
        for o in objects:
            p = ctx.estimate.object_positions[o]
            d = np.linalg.norm(truth.object_positions - p, axis=1)
            same = truth.object_colors == ctx.estimate.object_colors[o]
            d = np.where(same, d, d + 1e3)
            out.append(int(np.argmin(d)))
        return out

    def pick(self, ctx: _Context) -> np.ndarray:
        from .labels import pick_label, planning_grid

        if self.scene is None:
            raise RuntimeError("the oracle variant needs set_scene(scene) before act()")
        grid = planning_grid(self.scene)
        return np.stack([pick_label(self.scene, r, ctx.geometry, self.label_config, grid)
                         for r in range(self.scene.n_robots)])

    def place(self, ctx: _Context, picked: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        from .labels import feas_label, qual_label

        idx = self._scene_index(ctx, picked)
        feas, qual = [], []
        for a, o in enumerate(idx):
            others = [q for b, q in enumerate(idx) if b != a and q != o]
            feas.append(feas_label(self.scene, o, others, ctx.geometry, self.label_config))
            qual.append(qual_label(self.scene, o, ctx.geometry, self.label_config))
        return np.stack(feas), np.stack(qual)


@dataclass
class _Context:
    current: np.ndarray
    target: np.ndarray
    estimate: Any
    target_estimate: Any
    robot_positions: np.ndarray
    geometry: Any
    spec: Any


# ============================================================================ the policy
class ManerPolicy(BasePolicy):
    """MANER (paper Algorithm 1) from observations; see the module docstring.

    Parameters
    ----------
    networks : mapping, optional
        ``{"pick": HeatmapNet, "feas": ..., "qual": ...}`` in eval mode, sharing image and patch
        size. Required for every variant except ``"oracle"`` (``"no-pick"`` needs no
        ``"pick"``, ``"no-place"`` no ``"feas"``/``"qual"``). Use :meth:`from_pretrained` to
        load the shipped weights.
    config : ManerPolicyConfig, optional
        Hyper-parameters; keyword arguments override its fields (e.g. ``variant="k1"``,
        ``alpha=0.7``).
    net_config : NetConfig, optional
        Heatmap geometry when no network is given (oracle); default the ``cpu`` preset's.
    label_config : LabelConfig, optional
        Label constants for the oracle variant.
    **overrides
        :class:`ManerPolicyConfig` fields.

    Attributes
    ----------
    last_decision : Decision or None
        The most recent decision (heatmaps, regions, plan, timings).
    """

    name = "maner"

    def __init__(self, networks: Mapping[str, Any] | None = None, *,
                 config: ManerPolicyConfig | None = None, net_config: Any = None,
                 label_config: Any = None, **overrides: Any) -> None:
        super().__init__()
        cfg = config if config is not None else ManerPolicyConfig()
        if not isinstance(cfg, ManerPolicyConfig):
            raise ValueError(f"config must be a ManerPolicyConfig, got {type(cfg).__name__}")
        if overrides:
            names = set(ManerPolicyConfig.__dataclass_fields__)
            unknown = sorted(set(overrides) - names)
            if unknown:
                raise ValueError(f"unknown ManerPolicy options {unknown}; allowed: {sorted(names)}")
            cfg = replace(cfg, **overrides)
        self.config = cfg
        self.name = "maner" if cfg.variant == "maner" else f"maner-{cfg.variant}"
        needed = {"maner": _NETS, "k1": _NETS, "no-pick": ("feas", "qual"),
                  "no-place": ("pick",), "oracle": ()}[cfg.variant]
        nets = dict(networks or {})
        missing = [n for n in needed if n not in nets]
        if missing:
            raise ValueError(
                f"variant {cfg.variant!r} needs the networks {list(needed)}; missing {missing} "
                f"(use ManerPolicy.from_pretrained to load the shipped weights)"
            )
        if cfg.variant == "oracle":
            from .config import preset

            self.net_config = net_config if net_config is not None else preset("cpu").net
            self._source: Any = _LabelHeatmaps(label_config)
        else:
            used = {n: nets[n] for n in needed}
            self._source = _NetworkHeatmaps(used)
            self.net_config = self._source.net_config
        if cfg.effective_k > 1 and cfg.variant != "no-place":
            import sklearn.cluster  # noqa: F401 - import cost (~0.6 s) belongs to set-up, not IT
        if cfg.num_threads is not None:
            import torch

            torch.set_num_threads(int(cfg.num_threads))
        self.last_decision: Decision | None = None
        self._reset_state(None)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_pretrained(cls, path: str | Path | None = None, device: str = "cpu",
                        preset: str | None = "cpu", **kwargs: Any) -> ManerPolicy:
        """Load Φ_pick, Φ_feas and Φ_qual checkpoints and build the policy.

        Parameters
        ----------
        path : str or Path, optional
            A folder holding ``pick``, ``feas`` and ``qual`` checkpoints (see
            :func:`find_weights`); default :data:`DEFAULT_WEIGHTS_DIR` (the shipped weights).
        device : str
            Torch device of the networks.
        preset : str or None
            The checkpoints must have this preset's :class:`NetConfig` (``"cpu"`` for the
            shipped weights); ``None`` accepts any config shared by the three networks.
        **kwargs
            :class:`ManerPolicy` keyword arguments (``variant``, ``alpha``, ...).

        Raises
        ------
        CheckpointError
            A checkpoint is missing, corrupt, of another network or of another config (the
            message names the file).
        """
        from .checkpoint import CheckpointError, load_checkpoint
        from .config import preset as get_preset

        expected = get_preset(preset).net if preset is not None else None
        files = find_weights(path)
        nets = {}
        for name, file in files.items():
            net, _info = load_checkpoint(file, net_name=name, net_config=expected, device=device)
            nets[name] = net
        shapes = {(n.config.image_size, n.config.patch_size) for n in nets.values()}
        if len(shapes) > 1:
            raise CheckpointError(
                f"checkpoints in {Path(path) if path else DEFAULT_WEIGHTS_DIR} disagree on "
                f"(image_size, patch_size): {sorted(shapes)}"
            )
        return cls(nets, **kwargs)

    # ------------------------------------------------------------------ episode
    def _reset_state(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)
        self._step = 0
        self._target_est: Any = None
        self._camera: Any = None
        self._spec: Any = None
        self._tol = 0.1
        self._cell = 0.05
        self._budget: int | None = None
        self._agents: list[str] = []
        self._last: list[tuple[int, np.ndarray]] = []
        self._tabu: list[tuple[int, np.ndarray, int]] = []
        self._key_owner: np.ndarray | None = None
        self._blocking_mask: np.ndarray | None = None
        self._match: Any = None
        self._suitable_ctx: Any = None
        self._suitable: dict[int, np.ndarray] = {}
        self._open_needed: np.ndarray | None = None
        self._movable: np.ndarray | None = None
        self._sigma_stuck = False
        self._recovery = False
        self._best_placed = -1
        self._since_progress = 0
        self.last_decision = None

    def reset(self, infos: dict[str, dict[str, Any]], seed: int | None = None) -> None:
        """Start an episode: read camera, robot spec and env config from the reset infos."""
        from maner_env.robot import DEFAULT_ROBOT

        super().reset(infos, seed)
        self._reset_state(seed)
        if not infos:
            raise ValueError("reset infos must hold one entry per agent (camera, robot, config)")
        ordered = sorted(infos, key=lambda a: int(infos[a].get("agent_index", 0)))
        self._agents = ordered
        first = infos[ordered[0]]
        if "camera" not in first:
            raise ValueError("reset infos lack 'camera' (the env's calibration)")
        self._camera = first["camera"]
        self._spec = first.get("robot", DEFAULT_ROBOT)
        cfg = first.get("config") or {}
        self._tol = float(cfg.get("success_tol", 0.1))
        self._cell = float(cfg.get("cell_size", 0.05))
        budget = cfg.get("planner_budget", 200_000)
        self._budget = (self.config.plan_budget if self.config.plan_budget is not None
                        else (int(budget) if budget is not None else None))

    def set_scene(self, scene: Any) -> None:
        """Receive the ground-truth scene (used only by the oracle variant)."""
        if isinstance(self._source, _LabelHeatmaps):
            self._source.scene = scene
        else:
            super().set_scene(scene)

    # ------------------------------------------------------------------ act
    def act(self, observations: dict[str, Any]) -> dict[str, Any]:
        """One Algorithm 1 decision: a pick-place or a wait per robot (see the module docs)."""
        from maner_env.actions import pick_place_action, wait_action

        if self._camera is None:
            raise RuntimeError("call reset(infos, seed) before act()")
        t_start = time.perf_counter()
        timings = dict.fromkeys(("perception", "networks", "kmeans", "sigma"), 0.0)
        agents = [a for a in self._agents if a in observations] or list(observations)
        index = {a: int(self.infos.get(a, {}).get("agent_index", i)) for i, a in enumerate(agents)}
        m = max(index.values()) + 1
        ctx, ws, t = self._perceive(observations, agents, index, m)
        timings["perception"] = t
        decision = self._decide(ctx, ws, timings)
        actions: dict[str, Any] = {}
        size = float(self._camera.image_size)
        for a in agents:
            rd = decision.robots[index[a]]
            if rd.chosen is None or rd.object_uv is None:
                actions[a] = wait_action()
                continue
            place_uv = self._camera.world_to_pixel(rd.place_xy[rd.chosen])
            actions[a] = pick_place_action(np.clip(rd.object_uv, 0.0, size),
                                           np.clip(place_uv, 0.0, size))
        self._last = [(rd.robot, np.asarray(rd.object_xy, dtype=np.float64).copy())
                      for rd in decision.robots if rd.chosen is not None]
        # A pair σ could not plan is not offered again for tabu_steps decisions either.
        self._tabu.extend((rd.robot, np.asarray(rd.object_xy, dtype=np.float64).copy(),
                           self._step + 1 + self.config.tabu_steps)
                          for rd in decision.robots
                          if rd.object_index is not None and rd.chosen is None
                          and self.config.tabu_steps > 0)
        decision.actions = actions
        self._sigma_stuck = any(rd.status == "wait: σ found no path" for rd in decision.robots)
        timings["total"] = time.perf_counter() - t_start
        decision.timings = timings
        self.last_decision = decision
        self._step += 1
        return actions

    # ------------------------------------------------------------------ perception
    def _perceive(self, observations: dict[str, Any], agents: list[str], index: dict[str, int],
                  m: int) -> tuple[_Context, Workspace, float]:
        from maner_agents.perception import perceive, perceive_target

        from .encoding import NetGeometry

        t0 = time.perf_counter()
        first = observations[agents[0]]
        current = np.asarray(first["current"])
        target = np.asarray(first["target"])
        est = perceive(current, self._camera, n_robots=m, robot=self._spec)
        if self._target_est is None:
            self._target_est = perceive_target(target, self._camera, robot=self._spec)
        pos = np.asarray(est.robot_positions, dtype=np.float64).reshape(-1, 2)[:m].copy()
        if len(pos) < m:
            pos = np.vstack([pos, np.full((m - len(pos), 2), np.nan)])
        for a in agents:
            r = index[a]
            if not np.all(np.isfinite(pos[r])) and "pose" in observations[a]:
                pos[r] = np.asarray(observations[a]["pose"], dtype=np.float64)[:2]
        scene = perceived_scene(est, self._target_est, self._camera, self._spec, self._cell, pos)
        ws = Workspace(scene, self.config.place_margin)
        geometry = NetGeometry.from_config(self._camera, self.net_config)
        ctx = _Context(current, target, est, self._target_est, pos, geometry, self._spec)
        return ctx, ws, time.perf_counter() - t0

    # ------------------------------------------------------------------ Algorithm 1
    def _offerable(self, ctx: _Context, ws: Workspace) -> np.ndarray:
        """``(m, n)`` bool: objects each robot may be given this step (see the module docs)."""
        from maner_env.matching import match_targets

        est = ctx.estimate
        m, n = ws.pick_cost.shape
        reach = np.isfinite(ws.pick_cost)
        ok = reach.copy()
        tgt = ctx.target_estimate
        match = match_targets(est.object_positions, est.object_colors, tgt.object_positions,
                              tgt.object_colors, tolerance=self._tol)
        placed = match.object_target >= 0
        n_placed = int(placed.sum())
        if n_placed > self._best_placed:
            self._best_placed = n_placed
            self._since_progress = 0
        else:
            self._since_progress += 1
        self._match = match
        # Key points whose reach no place may take away: unplaced objects, unfilled targets.
        open_t = np.flatnonzero(match.target_object < 0)
        self._key_owner = np.concatenate([np.flatnonzero(~placed), -1 - open_t])
        ws.set_key_points(np.concatenate([est.object_positions[~placed],
                                          tgt.object_positions[open_t]]).reshape(-1, 2))
        if self.config.skip_placed:
            ok &= ~placed[None, :]
        # Tabu: pairs whose last pick-place left the object where it was.
        step = self._step
        for r, xy in self._last:
            if n and np.min(np.linalg.norm(est.object_positions - xy, axis=1)) < 0.02:
                self._tabu.append((r, xy, step + self.config.tabu_steps))
        self._tabu = [(r, xy, until) for r, xy, until in self._tabu if until > step]
        tabu = np.zeros((m, n), dtype=bool)
        for r, xy, _ in self._tabu:
            if r < m and n:
                tabu[r] |= np.linalg.norm(est.object_positions - xy, axis=1) < 0.02
        ok &= ~tabu
        self._movable = ok & ~placed[None, :]
        self._recovery = False
        self._blocking_mask = None
        self._open_needed = None
        if not self.config.hold_parked or not n:
            return ok
        # Purposeful moves: an object is offered when a free suitable target of it can be
        # reached now ("ready"), or when it stands on a target another object still needs
        # ("blocking": it must make room). Any other move only parks an object.
        ready = np.zeros((m, n), dtype=bool)
        for o in np.flatnonzero(~placed):
            ready[:, o] = self._ready_robots(ctx, ws, int(o))
        # Open targets an unplaced object of their colour still needs.
        need_col = list(set(est.object_colors[~placed].tolist()))
        needed = open_t[np.isin(tgt.object_colors[open_t], need_col)]
        if len(open_t):
            self._open_needed = np.asarray(tgt.object_positions[needed], dtype=np.float64)
        blocking = self._blocking(ctx, ws, needed, placed)
        self._blocking_mask = blocking
        purposeful = ok & (ready | blocking[None, :])
        if purposeful.any():
            return purposeful
        if placed.all():
            return purposeful
        # Nothing purposeful is reachable: free the way. Offer the objects (placed ones too)
        # whose removal brings unreachable key points back within reach, most gain first.
        self._recovery = True
        gain = np.array([ws.opens_access(o) if reach[:, o].any() else 0 for o in range(n)])
        opener = reach & ~tabu & (gain > 0)[None, :]
        if opener.any():
            return opener
        return ok  # last resort: any reachable unplaced object (parking moves)

    def _blocking(self, ctx: _Context, ws: Workspace, needed: np.ndarray,
                  placed: np.ndarray) -> np.ndarray:
        """``(n,)`` bool: unplaced objects too close to a target of ``needed`` (open targets an
        unplaced object of their colour still needs) that is not of their own colour."""
        est, tgt = ctx.estimate, ctx.target_estimate
        n = est.n_objects
        out = np.zeros(n, dtype=bool)
        if not len(needed):
            return out
        sep = 2.0 * ws.spec.object_radius + ws.margin
        d = np.linalg.norm(est.object_positions[:, None] - tgt.object_positions[needed][None],
                           axis=-1)
        near = d < sep
        for o in np.flatnonzero(~placed):
            hits = needed[near[o]]
            # A target of its own colour next to it is its own work (ready), not a blockage.
            if any(tgt.object_colors[t] != est.object_colors[o] for t in hits):
                out[o] = True
        return out

    def _ready_robots(self, ctx: _Context, ws: Workspace, obj: int) -> np.ndarray:
        """``(m,)`` bool: robots for which some suitable target of ``obj`` is a valid place
        point (robots standing near it do not count: they move)."""
        m = ws.scene.n_robots
        targets = self._suitable_targets(ctx, obj)
        if not targets.size:
            return np.zeros(m, dtype=bool)
        tpos = ctx.target_estimate.object_positions[targets]
        return np.array([bool(ws.valid_points(tpos, r, obj, check_robots=False).any())
                         for r in range(m)], dtype=bool)

    def _select_objects(self, q_pick: np.ndarray | None, ok: np.ndarray, ctx: _Context,
                        ws: Workspace) -> list[int | None]:
        """Greedy unique (robot, object) assignment by Q_pick (or at random for no-pick)."""
        m, n = ok.shape
        choice: list[int | None] = [None] * m
        if n == 0:
            return choice
        patches = ctx.geometry.patch_of_pixel(ctx.estimate.object_pixels)  # (n, 2)
        if q_pick is None:
            score = np.where(ok, self._rng.random((m, n)), -np.inf)
        else:
            score = np.where(ok, q_pick[:, patches[:, 0], patches[:, 1]], -np.inf)
        # Ties (several objects in one patch): the nearer object (driving distance) first.
        tie = np.where(np.isfinite(ws.pick_cost), ws.pick_cost, _BIG)
        order = np.lexsort((tie.ravel(), -score.ravel()))
        taken_patch = np.zeros((ctx.geometry.grid_size,) * 2, dtype=bool)
        for flat in order:
            r, o = divmod(int(flat), n)
            if not np.isfinite(score[r, o]):
                break
            if choice[r] is not None or taken_patch[patches[o, 0], patches[o, 1]]:
                continue
            choice[r] = o
            taken_patch[patches[o, 0], patches[o, 1]] = True
            if all(c is not None for c in choice):
                break
        return choice

    def _step_aside(self, choice: list[int | None], ctx: _Context,
                    ws: Workspace) -> dict[int, int]:
        """Move idle robots that may stand in the way (see the module docs).

        A robot left without an object while standing on a target still to fill (the env
        refuses place points under a robot), or any idle robot after a decision in which σ
        found no path for some robot (idle robots are σ's static obstacles), moves the nearest
        unplaced object it can reach (parking moves end away from such targets). When none is
        free, after a σ failure it *relocates*: it picks a placed object at least
        ``relocate_distance`` away and puts it back where it lies. Returns ``{robot: target}``
        of the relocating robots (``choice`` is updated in place).
        """
        from maner_env.parallel import under_robot_distance

        relocate: dict[int, int] = {}
        need = self._open_needed
        if not self.config.hold_parked or need is None or not len(need) or self._movable is None:
            return relocate
        limit = under_robot_distance(ws.spec) + ws.margin
        taken = {c for c in choice if c is not None}
        for r, c in enumerate(choice):
            pos = ctx.robot_positions[r]
            if c is not None or not np.all(np.isfinite(pos)):
                continue
            # Idle robots are static obstacles to σ: after a decision in which σ found no path
            # for some robot, every idle robot moves too (one of them may stand in the way).
            if not self._sigma_stuck and np.linalg.norm(need - pos, axis=1).min() >= limit:
                continue
            free = [o for o in np.flatnonzero(self._movable[r]) if int(o) not in taken]
            if free:
                o = int(min(free, key=lambda j: ws.pick_cost[r, j]))
                choice[r] = o
                taken.add(o)
                continue
            # Every movable object is taken: take over one that needs the target this robot
            # blocks (its robot waits), and park it away from the target.
            blocked_t = need[np.linalg.norm(need - pos, axis=1) < limit]
            if not len(blocked_t):
                continue
            for q, o in enumerate(choice):
                if q == r or o is None or not self._movable[r, o]:
                    continue
                tpos = ctx.target_estimate.object_positions[self._suitable_targets(ctx, o)]
                if len(tpos) and np.linalg.norm(tpos[:, None] - blocked_t[None],
                                                axis=-1).min() < 1e-6:
                    choice[r], choice[q] = o, None
                    break
        if not self._sigma_stuck:
            return relocate
        est = ctx.estimate
        match = self._match  # this decision's object -> target matching (_offerable)
        taken = {c for c in choice if c is not None}
        for r, c in enumerate(choice):
            if c is not None or not np.all(np.isfinite(ctx.robot_positions[r])):
                continue
            cost = ws.pick_cost[r]
            far = [o for o in np.flatnonzero(match.object_target >= 0)
                   if int(o) not in taken and self.config.relocate_distance <= cost[o] < np.inf
                   and ws.valid_points(est.object_positions[o], r, int(o))[0]]
            if far:
                o = int(min(far, key=lambda j: cost[j]))
                choice[r] = o
                taken.add(o)
                relocate[r] = int(match.object_target[o])
        return relocate

    def _suitable_targets(self, ctx: _Context, obj: int) -> np.ndarray:
        """Perceived targets of ``obj``'s colour not matched by another object (cached for the
        decision: offering, step-aside and region proposal all ask)."""
        if self._suitable_ctx is not ctx:
            self._suitable_ctx, self._suitable = ctx, {}
        if obj not in self._suitable:
            self._suitable[obj] = self._unmatched_targets(ctx, obj)
        return self._suitable[obj]

    def _unmatched_targets(self, ctx: _Context, obj: int) -> np.ndarray:
        from maner_env.matching import match_targets

        est, tgt = ctx.estimate, ctx.target_estimate
        color = est.object_colors[obj]
        same = np.flatnonzero(tgt.object_colors == color)
        if not same.size:
            return same
        keep = np.ones(est.n_objects, dtype=bool)
        keep[obj] = False
        match = match_targets(est.object_positions[keep], est.object_colors[keep],
                              tgt.object_positions, tgt.object_colors, tolerance=self._tol)
        return same[match.target_object[same] < 0]

    def _regions(self, rd: RobotDecision, q_place: np.ndarray | None, ctx: _Context,
                 ws: Workspace, timings: dict[str, float]) -> None:
        """Lines 17-24: filter, k-means, snap to place points (or random points: no-place)."""
        obj = int(rd.object_index)  # type: ignore[arg-type]
        cand = ws.candidates(rd.robot, obj)
        if not len(cand):
            rd.status = "wait: no valid place point"
            return
        # A place point within one object diameter of the object itself is a no-op move.
        here = ctx.estimate.object_positions[obj]
        cand = cand[np.linalg.norm(cand - here, axis=1) >= 2.0 * ws.spec.object_radius
                    + ws.margin]
        targets = self._suitable_targets(ctx, obj)
        all_t = np.asarray(ctx.target_estimate.object_positions, dtype=np.float64).reshape(-1, 2)
        tpos = all_t[targets] if targets.size else np.zeros((0, 2))
        if self.config.avoid_targets and len(all_t) and len(cand):
            # Keep intermediate place points off the targets this object cannot fill.
            others = np.delete(all_t, targets, axis=0)
            if len(others):
                d = np.linalg.norm(cand[:, None] - others[None], axis=-1).min(axis=1)
                cand = cand[d >= 2.0 * ws.spec.object_radius + ws.margin]
            if not len(cand):
                rd.status = "wait: no valid place point"
                return
        tvalid = ws.valid_points(tpos, rd.robot, obj) if len(tpos) else np.zeros(0, bool)
        if len(tpos):  # a target under the object itself would be a no-op move
            tvalid &= np.linalg.norm(tpos - here, axis=1) >= 2.0 * ws.spec.object_radius
        targets, tpos = targets[tvalid], tpos[tvalid]
        blocking = self._blocking_mask is not None and bool(self._blocking_mask[obj])
        if q_place is not None and len(tpos) and not blocking and not self._recovery:
            # The object can fill a target now: propose among its valid suitable targets only
            # (a parking move would be wasted; Q_place still ranks and clusters them).
            if self._propose(rd, obj, q_place, ctx, ws, timings, tpos.copy(), targets, tpos):
                return
            if self._since_progress < 1:
                rd.status = "wait: no target fits now"
                return
            # No target fits in one macro-step (σ keeps the place footprint blocked all along,
            # so a target in the robot's own corridor walls it off): park it first.
        if self._open_needed is not None and len(self._open_needed) and len(cand):
            # A parking move: keep the robot from ending it where it would stand on a target
            # still to fill (the env refuses place points under a robot).
            from maner_env.parallel import under_robot_distance

            far = ws.spec.reach + under_robot_distance(ws.spec)
            d = np.linalg.norm(cand[:, None] - self._open_needed[None], axis=-1).min(axis=1)
            if (d >= far).any():
                cand = cand[d >= far]
        if not self._propose(rd, obj, q_place, ctx, ws, timings, cand, targets, tpos):
            rd.status = "wait: no valid place point"

    def _propose(self, rd: RobotDecision, obj: int, q_place: np.ndarray | None, ctx: _Context,
                 ws: Workspace, timings: dict[str, float], cand: np.ndarray,
                 targets: np.ndarray, tpos: np.ndarray) -> bool:
        """Lines 17-24 on the place points ``cand``: filter, k-means, snap; fills ``rd``'s
        regions and returns whether any place point was found."""
        k = self.config.effective_k
        geom = ctx.geometry
        g = geom.grid_size
        if not len(cand):
            return False
        if q_place is None:  # no-place: k random valid place points
            order = self._rng.permutation(len(cand))
            chosen: list[np.ndarray] = []
            for idx in order[: 4 * k]:
                if ws.keeps_route(rd.robot, obj, cand[idx]):
                    chosen.append(cand[idx])
                    if len(chosen) == k:
                        break
            if not chosen:
                return False
            places = np.array(chosen)
            ptarget = np.array([self._target_at(p, targets, tpos) for p in places],
                               dtype=np.int64)
            rd.region_centers, rd.place_xy, rd.place_target = places.copy(), places, ptarget
            rd.place_cost = ws.pick_cost[rd.robot, obj] + ws.place_cost(rd.robot, obj, places)
            return True
        valid = np.zeros((g, g), dtype=bool)
        ij = geom.patch_of_world(cand)
        valid[ij[:, 0], ij[:, 1]] = True
        rd.valid_patches = valid
        qmax = float(q_place[valid].max())
        sel = valid & (q_place > self.config.alpha * qmax)
        if not sel.any():  # qmax <= 0: keep the best valid patches
            sel = valid & (q_place >= qmax)
        short = min(k, int(valid.sum())) - int(sel.sum())
        if short > 0:  # pad S with the next-best valid patches so k regions exist
            rest = np.flatnonzero((valid & ~sel).ravel())
            best = rest[np.argsort(-q_place.ravel()[rest], kind="stable")[:short]]
            sel.flat[best] = True
        rd.filtered = sel
        si, sj = np.nonzero(sel)
        pts = geom.patch_center_world(np.column_stack([si, sj]))
        w = q_place[si, sj].astype(np.float64)
        kk = min(k, len(pts))
        t0 = time.perf_counter()
        if kk == len(pts):
            lab = np.arange(len(pts))
            centers = pts.copy()
        else:
            from sklearn.cluster import KMeans

            km = KMeans(n_clusters=kk, n_init=self.config.kmeans_n_init,
                        random_state=int(self._rng.integers(2**31 - 1)))
            lab = km.fit_predict(pts, sample_weight=np.maximum(w, 1e-9))
            centers = np.asarray(km.cluster_centers_, dtype=np.float64)
        timings["kmeans"] += time.perf_counter() - t0
        labels = np.full((g, g), -1, dtype=np.int64)
        labels[si, sj] = lab
        rd.region_labels = labels
        tij = geom.patch_of_world(tpos) if len(tpos) else np.zeros((0, 2), np.int64)
        places, ptarget, kept = [], [], []
        for j, c in enumerate(centers):
            inside = (np.flatnonzero(labels[tij[:, 0], tij[:, 1]] == j) if len(tij)
                      else np.zeros(0, np.int64))
            snapped = self._snap(ws, rd.robot, obj, c, cand, inside, targets, tpos)
            if snapped is None:
                continue
            places.append(snapped[0])
            ptarget.append(snapped[1])
            kept.append(j)
        if not places:
            return False
        centers = centers[kept]
        places = np.array(places)
        ptarget = np.array(ptarget, dtype=np.int64)
        # Two regions may snap to the same point: keep the first of each.
        _, first = np.unique(np.round(places, 6), axis=0, return_index=True)
        keep = np.sort(first)
        rd.region_centers, rd.place_xy, rd.place_target = centers[keep], places[keep], ptarget[keep]
        rd.place_cost = ws.pick_cost[rd.robot, obj] + ws.place_cost(rd.robot, obj,
                                                                     rd.place_xy)
        return True

    def _target_at(self, p: np.ndarray, targets: np.ndarray, tpos: np.ndarray) -> int:
        """Index of the suitable target within tolerance of ``p`` (closest), else -1."""
        if not len(tpos):
            return -1
        d = np.linalg.norm(tpos - p, axis=1)
        return int(targets[int(np.argmin(d))]) if d.min() <= self._tol else -1

    def _snap(self, ws: Workspace, robot: int, obj: int, center: np.ndarray, cand: np.ndarray,
              inside: np.ndarray, targets: np.ndarray, tpos: np.ndarray,
              tries: int = 4) -> tuple[np.ndarray, int] | None:
        """A region centre's place point: the closest suitable target in the region, else the
        nearest valid place point, skipping points that take a key point out of the team's
        reach (:meth:`Workspace.cuts_access`, waived after a long stall) or wall the robot off
        its own route (:meth:`Workspace.keeps_route`); at most ``tries`` failures, each
        excluding points within one object diameter of it."""
        owner = self._key_owner
        relax = not self._recovery and self._since_progress >= 2 * self.config.stall_steps

        def fits(p: np.ndarray, target: int) -> bool:
            # The cheap local access check first; keeps_route builds σ's grid for the point.
            if not relax and owner is not None:
                ignore = (owner == obj) | ((owner == -1 - target) if target >= 0 else False)
                if ws.cuts_access(p, ignore, lifted=obj):
                    return False
            return ws.keeps_route(robot, obj, p)

        for t in inside[np.argsort(np.linalg.norm(tpos[inside] - center, axis=1))]:
            if fits(tpos[t], int(targets[t])):
                return tpos[t].copy(), int(targets[t])
        order = np.argsort(np.linalg.norm(cand - center, axis=1), kind="stable")
        failed: list[np.ndarray] = []
        sep = 2.0 * ws.spec.object_radius + ws.margin
        for idx in order:
            p = cand[idx]
            if any(np.linalg.norm(p - f) < sep for f in failed):
                continue
            t = self._target_at(p, targets, tpos)
            if fits(p, t):
                return p.copy(), t
            failed.append(p)
            if len(failed) >= tries:
                break
        return None

    def _decide(self, ctx: _Context, ws: Workspace, timings: dict[str, float]) -> Decision:
        cfg = self.config
        m = len(ctx.robot_positions)
        g = ctx.geometry.grid_size
        robots = [RobotDecision(r, ctx.robot_positions[r].copy()) for r in range(m)]
        decision = Decision(self._step, None, None, None, None, robots, ctx.estimate,
                            ctx.target_estimate, ws.scene, ctx.geometry)
        ok = self._offerable(ctx, ws)
        decision.offerable = ok
        q_pick = None
        if cfg.variant != "no-pick":
            t0 = time.perf_counter()
            q_pick = np.asarray(self._source.pick(ctx), dtype=np.float64)
            timings["networks"] += time.perf_counter() - t0
            decision.q_pick = q_pick
        choice = self._select_objects(q_pick, ok, ctx, ws)
        relocate = self._step_aside(choice, ctx, ws)
        active = [r for r in range(m) if choice[r] is not None]
        est = ctx.estimate
        for r in active:
            o = int(choice[r])  # type: ignore[arg-type]
            robots[r].object_index = o
            robots[r].object_xy = est.object_positions[o].copy()
            robots[r].object_uv = est.object_pixels[o].copy()
            robots[r].status = "proposed"
        if not active:
            return decision
        q_place_all = None
        if cfg.variant != "no-place":
            t0 = time.perf_counter()
            q_f, q_q = self._source.place(ctx, [choice[r] for r in active])
            timings["networks"] += time.perf_counter() - t0
            decision.q_feas = np.zeros((m, g, g))
            decision.q_qual = np.zeros((m, g, g))
            decision.q_feas[active] = q_f
            decision.q_qual[active] = q_q
            q_place_all = cfg.w_feas * decision.q_feas + cfg.w_qual * decision.q_qual
            decision.q_place = q_place_all
        for r in active:
            if r in relocate:  # re-place a placed object where it lies: the robot just moves
                rd = robots[r]
                rd.place_xy = rd.object_xy.reshape(1, 2).copy()
                rd.region_centers = rd.place_xy.copy()
                rd.place_target = np.array([relocate[r]], dtype=np.int64)
                rd.place_cost = ws.pick_cost[r, choice[r]] + np.zeros(1)
                continue
            self._regions(robots[r], None if q_place_all is None else q_place_all[r], ctx, ws,
                          timings)
        t0 = time.perf_counter()
        self._choose(decision, ws)
        timings["sigma"] += time.perf_counter() - t0
        return decision

    # ------------------------------------------------------------------ σ selection
    def _combinations(self, robots: list[RobotDecision], ws: Workspace) -> list[tuple[int, ...]]:
        """Region combinations of the proposing robots, ranked (see the module docstring)."""
        opts = []
        for rd in robots:
            finite = np.flatnonzero(np.isfinite(rd.place_cost))
            opts.append([int(j) for j in finite])
        need = 2.0 * ws.spec.object_radius + ws.margin
        ranked = []
        for combo in itertools.product(*opts):
            pts = np.array([rd.place_xy[j] for rd, j in zip(robots, combo, strict=True)])
            if len(pts) > 1:
                d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
                np.fill_diagonal(d, np.inf)
                if d.min() < need:
                    continue
            hits = {int(rd.place_target[j]) for rd, j in zip(robots, combo, strict=True)
                    if rd.place_target[j] >= 0}
            cost = float(sum(rd.place_cost[j] for rd, j in zip(robots, combo, strict=True)))
            ranked.append((-len(hits), cost, combo))
        ranked.sort(key=lambda x: (x[0], x[1]))
        return [c for _, _, c in ranked]

    def _choose(self, decision: Decision, ws: Workspace) -> None:
        """Rank region combinations and let σ pick the first that plans every robot.

        Before each σ call a component check on the σ grid of that combination (start, pick
        region and place region connected at the robot's radius) drops robots that cannot be
        planned there (they wait in that call); a (robot, region) assignment that failed is not
        retried with the same regions of the robots that failed with it.
        """
        from maner_env.planning import plan

        robots = [rd for rd in decision.robots if rd.object_index is not None and len(rd.place_xy)
                  and np.isfinite(rd.place_cost).any()]
        for rd in decision.robots:
            if rd.object_index is not None and rd not in robots and rd.status == "proposed":
                rd.status = "wait: no reachable region"
        if not robots:
            return
        spec = ws.spec
        # Drop robots (costliest first) while their place points conflict in every combination.
        combos = self._combinations(robots, ws)
        while not combos and len(robots) > 1:
            worst = max(robots, key=lambda rd: float(np.nanmin(rd.place_cost)))
            worst.status = "wait: place points conflict"
            robots = [rd for rd in robots if rd is not worst]
            combos = self._combinations(robots, ws)
        decision.combinations_ranked = len(combos)
        if not combos:
            return
        starts = ws.scene.robot_poses[:, :2].copy()
        m = len(starts)
        failures: list[tuple[tuple[int, ...], tuple[int, ...]]] = []
        best: tuple[int, int, Any, dict[str, Any], tuple[int, ...]] | None = None
        checks = 0
        for rank, combo in enumerate(combos):
            if decision.plan_calls >= self.config.max_plan_calls:
                break
            if checks >= 4 * self.config.max_plan_calls:
                break
            if any(all(combo[a] == c[a] for a in f) for c, f in failures):
                continue
            checks += 1
            places = np.array([rd.place_xy[j] for rd, j in zip(robots, combo, strict=True)])
            grid, radii = sigma_grid(ws.scene, starts, places)
            goals: list[list[np.ndarray]] = [[] for _ in range(m)]
            dwell = np.empty(m, dtype=object)
            for i in range(m):
                dwell[i] = []
            ok_robots, bad = [], []
            for a, (rd, p) in enumerate(zip(robots, places, strict=True)):
                legs = self._legs(ws, grid, radii, rd, p)
                if legs is None:
                    bad.append(a)
                    continue
                goals[rd.robot] = legs
                dwell[rd.robot] = [spec.pick_duration, spec.place_duration]
                ok_robots.append(rd.robot)
            if bad:
                failures.append((combo, tuple(bad)))
            if not ok_robots or (best is not None and len(ok_robots) <= best[0]):
                continue
            inputs = {"grid": grid, "starts": starts, "goals": goals,
                      "radius": [float(v) for v in radii], "speed": spec.max_speed,
                      "dwell": dwell}
            decision.plan_calls += 1
            try:
                result = plan(grid, starts, goals, inputs["radius"], spec.max_speed, None,
                              int(self._rng.integers(2**31 - 1)), dwell=dwell,
                              heuristic_weight=self.config.heuristic_weight,
                              max_expansions=self._budget, partial=True)
            except ValueError:
                continue
            failed = {int(r) for r in result.failed_robots}
            planned = [r for r in ok_robots if r not in failed]
            if failed:
                pos = {rd.robot: a for a, rd in enumerate(robots)}
                failures.append((combo, tuple(sorted(pos[r] for r in failed if r in pos))))
            if planned and (best is None or len(planned) > best[0]):
                best = (len(planned), rank, result, inputs, combo)
            if len(planned) == len(robots):
                break
        if best is None:
            for rd in robots:
                rd.status = "wait: σ found no path"
            return
        _, _, result, inputs, combo = best
        failed = {int(r) for r in result.failed_robots}
        decision.plan = result
        decision.plan_inputs = inputs
        for rd, j in zip(robots, combo, strict=True):
            if rd.robot in failed or not inputs["goals"][rd.robot]:
                rd.status = "wait: σ found no path"
                continue
            rd.chosen = int(j)
            rd.status = "pick-place"

    @staticmethod
    def _legs(ws: Workspace, grid: Any, radii: np.ndarray, rd: RobotDecision,
              place: np.ndarray) -> list[np.ndarray] | None:
        """Pick and place region goals on σ's grid (``radii`` updated with the env's margin
        fallback), or ``None`` when the planner would report the robot walled off."""
        goals = goals_for(ws.scene, np.zeros((0, 2)), rd.robot, int(rd.object_index), place, grid,
                       radii)
        if goals is None:
            return None
        radii[rd.robot] = goals.radius
        return [goals.regions[0], goals.regions[1]]


class ManerOraclePolicy(ManerPolicy):
    """Algorithm 1 with the label functions in place of the networks (PRIVILEGED).

    Reads the ground-truth scene through :meth:`set_scene` (the benchmark hands it over because
    ``requires_privileged_scene`` is True) to compute ``Q_pick``, ``Q_feas`` and ``Q_qual`` with
    :mod:`maner_agents.maner.labels`; perception, object mapping, region snapping and σ are the
    same as :class:`ManerPolicy`'s. An upper reference of what the networks can reach.

    Parameters
    ----------
    **kwargs
        :class:`ManerPolicy` keyword arguments (``variant`` is forced to ``"oracle"``).
    """

    requires_privileged_scene = True

    def __init__(self, **kwargs: Any) -> None:
        kwargs.pop("variant", None)
        super().__init__(None, variant="oracle", **kwargs)


# ============================================================================ loading helpers
def find_weights(path: str | Path | None = None) -> dict[str, Path]:
    """The checkpoint file of each network in a weights folder.

    For each of ``pick``, ``feas``, ``qual`` the first existing of ``{net}.safetensors`` and
    ``{net}_best.safetensors`` (the training code's name) is used.

    Parameters
    ----------
    path : str or Path, optional
        Folder (default :data:`DEFAULT_WEIGHTS_DIR`).

    Raises
    ------
    CheckpointNotFoundError
        If the folder or a network's checkpoint does not exist.
    """
    from .checkpoint import CheckpointNotFoundError, checkpoint_names, find_checkpoint

    folder = Path(path) if path is not None else DEFAULT_WEIGHTS_DIR
    if not folder.is_dir():
        raise CheckpointNotFoundError(
            f"MANER weights folder not found: {folder} (expected pick/feas/qual .safetensors "
            f"checkpoints; train them with 'maner train' or pass path=...)"
        )
    out = {}
    for net in _NETS:
        found = find_checkpoint(folder, net)
        if found is None:
            first, second = checkpoint_names(net)
            raise CheckpointNotFoundError(
                f"MANER checkpoint for network {net!r} not found in {folder} "
                f"(looked for {first} and {second})"
            )
        out[net] = found
    return out


def make_policy(variant: str = "maner", weights: str | None = None, device: str = "cpu",
                **kwargs: Any) -> ManerPolicy:
    """Registry factory (``maner``, ``maner-k1``, ``maner-no-pick``, ``maner-no-place``,
    ``maner-oracle``).

    Parameters
    ----------
    variant : str
        One of :data:`VARIANTS`.
    weights : str, optional
        Weights folder for :meth:`ManerPolicy.from_pretrained` (default: the shipped ones).
    device : str
        Torch device.
    **kwargs
        :class:`ManerPolicyConfig` fields.
    """
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {list(VARIANTS)}, got {variant!r}")
    if variant == "oracle":
        return ManerOraclePolicy(**kwargs)
    return ManerPolicy.from_pretrained(weights, device=device, variant=variant, **kwargs)
