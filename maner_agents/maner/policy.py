"""MANER's decision loop (paper Algorithm 1) as a benchmarkable policy, its ablations and oracle.

Each macro-step :meth:`ManerPolicy.act` runs, from the observations only, Algorithm 1's steps;
each step has a module of its own:

1. **Perception** (lines 3-5, ``Φ_seg``, :func:`maner_agents.perception.perceive`): objects,
   robots and obstacles of ``Z_t``; the targets of ``Z_T`` once per episode. A robot perception
   misses falls back to its odometry pose. The estimate becomes a *perceived scene*
   (:func:`maner_agents.world.perceived_scene`, the world model every policy shares) and its
   planning geometry (:class:`~maner_agents.maner.workspace.Workspace`: the env's planning grid
   and place rule from :mod:`maner_env.rules`, distance maps, access checks).
2. **Object selection** (lines 7-11): :mod:`maner_agents.maner.object_selection`.
3. **Region proposal** (lines 12-24): :mod:`maner_agents.maner.region_proposal`.
4. **σ selects the regions** (line 25): :mod:`maner_agents.maner.sigma_choice`.
5. Actions: pick point = the object's perceived pixel centroid, place point = the chosen
   place point in pixels (through the episode's camera estimate).

The heatmaps come from :mod:`maner_agents.maner.heatmaps` (Φ_pick, Φ_feas, Φ_qual, or the label
functions for the oracle); the decision records (:class:`Decision`, :class:`RobotDecision`) are
in :mod:`maner_agents.maner.decision`; the hyper-parameters (:class:`ManerPolicyConfig`) in
:mod:`maner_agents.maner.policy_config`. ``docs/paper_map.md`` maps each paper concept to its
file and function.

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
``"oracle-pick"`` / ``"oracle-place"`` (``maner-oracle-pick`` / ``maner-oracle-place``)
    Diagnostic halves of ``"oracle"`` (PRIVILEGED too): the label functions stand in for Φ_pick
    only (the networks propose the regions) or for Φ_feas and Φ_qual only (the network picks
    the objects), so a closed-loop gap between ``maner`` and ``maner-oracle`` can be split
    between the two stages.

The last decision's heatmaps, regions and plan are kept in :attr:`ManerPolicy.last_decision`
(a :class:`Decision`) for :mod:`maner_agents.maner.visualize`.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from maner_agents.policy import BasePolicy
from maner_agents.world import perceived_scene, static_occupancy

from .checkpoint import DEFAULT_WEIGHTS_DIR, find_weights
from .config import NET_NAMES
from .decision import Context, Decision, RobotDecision
from .heatmaps import LabelHeatmaps, MixedHeatmaps, NetworkHeatmaps
from .object_selection import ObjectSelection
from .policy_config import VARIANTS, ManerPolicyConfig
from .region_proposal import RegionProposal
from .sigma_choice import SigmaChoice
from .workspace import StaticPlaceMemo, Workspace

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

_NETS: tuple[str, ...] = NET_NAMES

#: Statuses after region proposal that let a robot choose another object (efficient rules).
_RESELECT = frozenset({"wait: no target fits now", "wait: no valid place point",
                       "wait: no staging point"})


# ============================================================================ the policy
class ManerPolicy(ObjectSelection, RegionProposal, SigmaChoice, BasePolicy):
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
    last_context : tuple of (Context, Workspace) or None
        The perception and planning geometry that decision worked from (read by
        :mod:`maner_agents.maner.candidates` to propose alternatives on the same world model).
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
                  "no-place": ("pick",), "oracle": (), "oracle-pick": ("feas", "qual"),
                  "oracle-place": ("pick",)}[cfg.variant]
        nets = dict(networks or {})
        missing = [n for n in needed if n not in nets]
        if missing:
            raise ValueError(
                f"variant {cfg.variant!r} needs the networks {list(needed)}; missing {missing} "
                f"(use ManerPolicy.from_pretrained to load the shipped weights)"
            )
        if cfg.variant.startswith("oracle"):
            from .config import preset

            if label_config is None:
                from .labels import LabelConfig

                extra = {k: v for k, v in (("carry_weight", cfg.carry_weight),
                                           ("route_factor", cfg.route_factor)) if v is not None}
                label_config = LabelConfig(mode=cfg.labels, **extra)
            self._source: Any = LabelHeatmaps(label_config)
            self.net_config = net_config if net_config is not None else preset("cpu").net
            if cfg.variant != "oracle":  # one stage from the networks, the other from labels
                nets_half = NetworkHeatmaps({n: nets[n] for n in needed})
                pick_src, place_src = ((self._source, nets_half) if cfg.variant == "oracle-pick"
                                       else (nets_half, self._source))
                self._source = MixedHeatmaps(pick_src, place_src)
                self.net_config = nets_half.net_config
                self.requires_privileged_scene = True
        else:
            used = {n: nets[n] for n in needed}
            self._source = NetworkHeatmaps(used)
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
        self._occupancy: np.ndarray | None = None
        self._static_memo = StaticPlaceMemo()  # the static map is fixed for the episode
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
        self._plan: Any = None
        self._handover: dict[int, np.ndarray] = {}
        self._idle_decisions = 0
        self._staged: list[tuple[np.ndarray, int]] = []
        self._sigma_stuck = False
        self._recovery = False
        self._best_placed = -1
        self._since_progress = 0
        self._guard_off = False
        self.last_decision = None
        self.last_context: tuple[Context, Workspace] | None = None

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
        if isinstance(self._source, LabelHeatmaps):
            self._source.scene = scene
        elif isinstance(self._source, MixedHeatmaps):
            self._source.labels.scene = scene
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
        self.last_context = (ctx, ws)
        timings["perception"] = t
        memory = (self._best_placed, self._since_progress, list(self._tabu), list(self._staged))
        decision = self._decide(ctx, ws, timings)
        if decision.stranding_drops and all(rd.chosen is None for rd in decision.robots):
            # The stranding guard left every robot waiting: decide again, from the same
            # memory, without it (a stranded goal can still be served by moving placed
            # objects; a stall serves none).
            self._best_placed, self._since_progress = memory[0], memory[1]
            self._tabu, self._staged = list(memory[2]), list(memory[3])
            self._guard_off = True
            try:
                decision = self._decide(ctx, ws, timings)
            finally:
                self._guard_off = False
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
        moved = any(rd.chosen is not None for rd in decision.robots)
        self._idle_decisions = 0 if moved else self._idle_decisions + 1
        timings["total"] = time.perf_counter() - t_start
        decision.timings = timings
        self.last_decision = decision
        self._step += 1
        return actions

    # ------------------------------------------------------------------ perception
    def _perceive(self, observations: dict[str, Any], agents: list[str], index: dict[str, int],
                  m: int) -> tuple[Context, Workspace, float]:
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
        if self._occupancy is None:  # the static map of Z_T, fixed for the episode
            self._occupancy = static_occupancy(self._target_est.obstacle_mask, self._camera,
                                               self._cell)
        scene = perceived_scene(est, self._target_est, self._camera, self._spec, self._cell, pos,
                                occupancy=self._occupancy)
        ws = Workspace(scene, self.config.place_margin, bare_fallback=self.config.bare_fallback,
                       static_memo=self._static_memo)
        geometry = NetGeometry.from_config(self._camera, self.net_config)
        ctx = Context(current, target, est, self._target_est, pos, geometry, self._spec)
        return ctx, ws, time.perf_counter() - t0

    # ------------------------------------------------------------------ Algorithm 1
    def _decide(self, ctx: Context, ws: Workspace, timings: dict[str, float]) -> Decision:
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
            # Only the rows of robots offered an object can change the choice (others: NaN).
            rows = None if cfg.full_heatmaps else np.flatnonzero(ok.any(axis=1)).tolist()
            q_pick = np.asarray(self._source.pick(ctx, rows), dtype=np.float64)
            timings["networks"] += time.perf_counter() - t0
            decision.q_pick = q_pick
        choice = self._select_objects(q_pick, ok, ctx, ws)
        relocate = self._step_aside(choice, ctx, ws)
        active = [r for r in range(m) if choice[r] is not None]
        if not active:
            return decision
        decision.q_feas = np.zeros((m, g, g))
        decision.q_qual = np.zeros((m, g, g))
        decision.q_place = np.zeros((m, g, g))
        self._propose_regions(decision, choice, active, relocate, ctx, ws, timings)
        if cfg.rule_parking == "cycles" and q_pick is not None:
            # Robots whose object found no place point choose again among the objects nobody
            # took (once): a target that cannot be filled yet must not idle its robot.
            self._reselect(decision, choice, ok, q_pick, _RESELECT, ctx, ws, timings)
        if cfg.variant == "no-place":
            decision.q_feas = decision.q_qual = decision.q_place = None
        t0 = time.perf_counter()
        self._choose(decision, ws)
        timings["sigma"] += time.perf_counter() - t0
        if cfg.rule_parking == "cycles" and q_pick is not None:
            # A robot dropped because its place points clash with the others', whose move
            # would strand a goal, or that σ could not plan, chooses again (its object may go
            # to an idle robot), and σ plans the team again (once).
            statuses = {"wait: place points conflict", "wait: would strand a goal"}
            if cfg.reselect_unplanned:
                statuses.add("wait: σ found no path")
            if self._reselect(decision, choice, ok, q_pick, statuses, ctx, ws, timings,
                              release=cfg.reselect_unplanned):
                for rd in decision.robots:
                    rd.chosen = None
                    if rd.status in ("pick-place", "wait: σ found no path",
                                     "wait: place points conflict",
                                     "wait: would strand a goal"):
                        rd.status = "proposed"
                decision.plan, decision.plan_inputs = None, {}
                calls, decision.plan_calls = decision.plan_calls, 0
                t0 = time.perf_counter()
                self._choose(decision, ws)
                timings["sigma"] += time.perf_counter() - t0
                decision.plan_calls += calls
        return decision

    def _reselect(self, decision: Decision, choice: list[int | None], ok: np.ndarray,
                  q_pick: np.ndarray, statuses: Any, ctx: Context, ws: Workspace,
                  timings: dict[str, float], release: bool = False) -> bool:
        """Efficient rules: robots whose status is in ``statuses`` choose again among the
        objects nobody took (and whose planned target no robot fills now), and propose their
        regions; returns whether any robot got a new object. With ``release`` their objects
        are offered again too, to them and to the idle robots, but not to the robot that
        failed with it."""
        robots = decision.robots
        m = len(robots)
        failed = [rd.robot for rd in robots if rd.status in statuses]
        if not failed:
            return False
        movers = list(failed)
        ok2 = ok.copy()
        if release:
            movers += [rd.robot for rd in robots if rd.object_index is None]
            for r in failed:
                ok2[r, choice[r]] = False
            kept = [choice[r] for r in range(m) if r not in movers and choice[r] is not None]
        else:
            kept = [c for c in choice if c is not None]
        ok2[[r for r in range(m) if r not in movers]] = False
        ok2[:, kept] = False
        if self._plan is not None:
            filled = {int(rd.place_target[j]) for rd in robots if rd.robot not in movers
                      for j in ([rd.chosen] if rd.chosen is not None
                                else range(len(rd.place_target)))
                      if len(rd.place_target) and rd.place_target[j] >= 0}
            ok2[:, np.isin(self._plan.target, list(filled)) & ~self._plan.placed] = False
        again = self._select_objects(q_pick, ok2, ctx, ws)
        redo = [r for r in movers if again[r] is not None]
        for r in movers:
            if r in redo or r in failed:
                robots[r] = RobotDecision(r, ctx.robot_positions[r].copy())
                choice[r] = again[r]
        if redo:
            self._propose_regions(decision, choice, redo, {}, ctx, ws, timings)
            if self.config.variant == "no-place":
                decision.q_feas = decision.q_qual = decision.q_place = None
        return bool(redo)

    def _propose_regions(self, decision: Decision, choice: list[int | None], active: list[int],
                         relocate: dict[int, int], ctx: Context, ws: Workspace,
                         timings: dict[str, float]) -> None:
        """Lines 12-24 for the robots ``active`` (their objects ``choice``): Φ_feas, Φ_qual,
        ``Q_place`` (into ``decision``) and the region proposal of each robot."""
        cfg = self.config
        robots = decision.robots
        est = ctx.estimate
        for r in active:
            o = int(choice[r])  # type: ignore[arg-type]
            robots[r].object_index = o
            robots[r].object_xy = est.object_positions[o].copy()
            robots[r].object_uv = est.object_pixels[o].copy()
            robots[r].status = "proposed"
        maps: dict[int, Any] = {}
        if cfg.variant != "no-place":
            picked = [int(choice[r]) for r in active]  # type: ignore[arg-type]
            t0 = time.perf_counter()
            if cfg.full_heatmaps:
                q_f, q_q = self._source.place(ctx, picked)
                decision.q_feas[active] = q_f
                decision.q_qual[active] = q_q
                decision.q_place[active] = cfg.w_feas * q_f + cfg.w_qual * q_q
            else:  # Q_place on demand (_place_map); σ's quality cost reads Q_qual
                decision.q_feas[active] = np.nan
                decision.q_place[active] = np.nan
                decision.q_qual[active] = (self._source.qual(ctx, picked)
                                           if cfg.rule_quality_weight > 0 else np.nan)
            timings["networks"] += time.perf_counter() - t0
            for a, r in enumerate(active):
                maps[r] = (decision.q_place[r] if cfg.full_heatmaps else
                           partial(self._place_map, decision, ctx, picked, a, r, timings))
        handover = getattr(self, "_handover", {})
        for r in active:
            if choice[r] in handover and r not in relocate:
                self._staging_regions(robots[r], ctx, ws, handover[choice[r]])
                continue
            if r in relocate:  # re-place a placed object where it lies: the robot just moves
                rd = robots[r]
                rd.place_xy = rd.object_xy.reshape(1, 2).copy()
                rd.region_centers = rd.place_xy.copy()
                rd.place_target = np.array([relocate[r]], dtype=np.int64)
                rd.place_cost = ws.pick_cost[r, choice[r]] + np.zeros(1)
                continue
            self._regions(robots[r], maps.get(r), ctx, ws, timings)
            if cfg.rule_parking == "cycles":
                self._revise_regions(robots[r], ctx, ws)

    def _place_map(self, decision: Decision, ctx: Context, picked: list[int], a: int, r: int,
                   timings: dict[str, float]) -> np.ndarray:
        """Robot ``r``'s ``Q_place``, evaluated when region proposal first asks for it (bound
        with ``functools.partial`` by :meth:`_propose_regions`): Φ_feas, and Φ_qual where the
        decision has not evaluated it, for entry ``a`` of the picked objects, written into
        ``decision``."""
        cfg = self.config
        if np.isnan(decision.q_place[r]).any():
            t0 = time.perf_counter()
            decision.q_feas[r] = self._source.feas(ctx, picked, [a])[0]
            if np.isnan(decision.q_qual[r]).any():
                decision.q_qual[r] = self._source.qual(ctx, picked, [a])[0]
            decision.q_place[r] = cfg.w_feas * decision.q_feas[r] + cfg.w_qual * decision.q_qual[r]
            timings["networks"] += time.perf_counter() - t0
        return decision.q_place[r]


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


def make_policy(variant: str = "maner", weights: str | None = None, device: str = "cpu",
                **kwargs: Any) -> ManerPolicy:
    """Registry factory (``maner``, ``maner-k1``, ``maner-no-pick``, ``maner-no-place``,
    ``maner-oracle``, ``maner-oracle-pick``, ``maner-oracle-place``).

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
