"""Algorithm 1's candidates: the choices a decision-level RL policy picks among.

Each macro-step :meth:`CandidateGenerator.propose` runs Algorithm 1 once, through
:meth:`ManerPolicy.act <maner_agents.maner.policy.ManerPolicy.act>` itself, unchanged. Its
action for robot ``r`` is **candidate 0** of ``r`` (a pick-place, or a wait when Algorithm 1
waits). So a policy that always chooses 0 sends exactly the actions ``maner`` would send, and
the policy's episode memory (tabu pairs, stall counters, σ seeds) evolves exactly as in
``maner bench --policies maner``. This holds by construction, whatever the decision logic is.

The alternatives (candidates ``1 .. C - 1``) are computed on the same perception and planning
geometry (:attr:`ManerPolicy.last_context`):

* **objects**: the top ``objects_per_robot`` objects that object selection offered the robot
  (:attr:`Decision.offerable`, lines 7-11), ranked by ``Q_pick`` at the object's patch, ties by
  driving distance; Algorithm 1's own object first;
* **places**: for each object, its region proposal (lines 12-24 on that object's ``Q_place``:
  the filter, k-means, snapping to place points that pass the env's place rule, keep the robot's
  route and take no key point out of reach; :mod:`maner_agents.maner.region_proposal`). For the
  object Algorithm 1 chose, these are the regions it proposed; an object Algorithm 1 gave
  another robot reuses that robot's ``Q_place``; the others get one batched Φ_feas / Φ_qual
  call per step (Algorithm 1's other picks as ``M_f``'s ``-1`` discs).

Alternatives are *not* checked by σ jointly (only Algorithm 1's choice is,
:attr:`Candidate.sigma_checked`); the env's σ plans whatever joint choice is executed, and a
robot it cannot plan waits. Duplicates of candidate 0 (same object, same place point) are
dropped; unused slots are empty (masked).

The alternatives seed their k-means from a generator of their own
(:meth:`CandidateGenerator.reset`), so Algorithm 1's random stream is never touched. When the
executed choice deviates from candidate 0, :meth:`CandidateGenerator.commit` tells the policy
which objects were actually picked (its tabu rule: a pick-place that left its object where it
was is not offered again for ``tabu_steps`` decisions).

Per-candidate features (:data:`FEATURES`, :func:`candidate_features`)
-------------------------------------------------------------------
``valid``, ``maner`` (Algorithm 1's own choice), ``wait`` (the candidate is a wait),
``q_pick`` (Φ_pick at the object's patch), ``q_pick_rel`` (over the robot's best offered object),
``q_place`` (``w_f Q_feas + w_q Q_qual`` at the place point's patch), ``q_place_rel`` (over the
best patch of that heatmap), ``pick_cost`` (driving distance robot -> pick region, distance
maps), ``sigma_cost`` (robot -> pick region -> place point: the cost σ's ranking orders by),
``place_leg`` (their difference), ``carry`` (straight distance object -> place point),
``fills_target``, ``object_placed`` (the object already lies at a target: a make-room or
relocation move), ``sigma_checked`` (σ planned it in Algorithm 1's joint call),
``maner_object`` (the object Algorithm 1 chose for this robot), ``taken`` (an object Algorithm 1
gave another robot), ``object_rank`` and ``region`` (its rank among the robot's objects and its
region index, divided by their counts), ``object_x``, ``object_y``, ``place_x``, ``place_y``.
Distances are divided by the arena side; empty slots are all zeros.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .decision import Decision, RobotDecision

__all__ = [
    "FEATURES",
    "Candidate",
    "CandidateGenerator",
    "CandidateSet",
    "candidate_features",
]

#: Names of the per-candidate features, in order (see the module docstring).
FEATURES: tuple[str, ...] = (
    "valid", "maner", "wait", "q_pick", "q_pick_rel", "q_place", "q_place_rel", "pick_cost",
    "sigma_cost", "place_leg", "carry", "fills_target", "object_placed", "sigma_checked",
    "maner_object", "taken", "object_rank", "region", "object_x", "object_y", "place_x",
    "place_y",
)

_SAME_POINT_M = 1e-6


@dataclass(frozen=True)
class Candidate:
    """One choice for one robot.

    Attributes
    ----------
    robot : int
        Robot index.
    action : Any
        The env action for this robot (:func:`maner_env.actions.pick_place_action` in image
        pixels, or :func:`maner_env.actions.wait_action`). For candidate 0 it is the object
        ``ManerPolicy.act`` returned.
    maner : bool
        Algorithm 1's own choice (candidate 0).
    object_index : int or None
        Index of the object in the decision's perception estimate (``None``: a wait).
    object_xy, place_xy : np.ndarray or None
        World positions (m) of the object and of the place point.
    place_target : int
        Perceived target the place point fills (-1: none).
    q_pick, q_pick_rel, q_place, q_place_rel : float
        Network scores (see the module docstring).
    pick_cost, sigma_cost : float
        Driving distances from the distance maps (m).
    sigma_checked : bool
        σ planned it in Algorithm 1's joint call.
    object_placed : bool
        The object lies at a target already.
    object_rank, region : int
        Rank of the object among the robot's offered objects, index of its region.
    """

    robot: int
    action: Any
    maner: bool = False
    object_index: int | None = None
    object_xy: np.ndarray | None = None
    place_xy: np.ndarray | None = None
    place_target: int = -1
    q_pick: float = 0.0
    q_pick_rel: float = 0.0
    q_place: float = 0.0
    q_place_rel: float = 0.0
    pick_cost: float = 0.0
    sigma_cost: float = 0.0
    sigma_checked: bool = False
    object_placed: bool = False
    object_rank: int = 0
    region: int = 0

    @property
    def is_wait(self) -> bool:
        """Whether this candidate is a wait."""
        return self.object_index is None


@dataclass
class CandidateSet:
    """The candidates of one macro-step.

    Attributes
    ----------
    agents : list of str
        Agent names in robot order.
    robots : list of list of Candidate
        ``robots[r][c]``: candidate ``c`` of robot ``r`` (``c = 0``: Algorithm 1's choice).
    maner_actions : dict
        What ``ManerPolicy.act`` returned (agent -> action).
    decision : Decision
        Algorithm 1's decision record.
    maner_objects : list of int or None
        The object Algorithm 1 gave each robot (``None``: none).
    arena_size : float
        Side of the perceived arena (m), the features' distance scale.
    timings : dict
        Seconds: ``maner`` (the ``act`` call), ``alternatives`` (networks, region proposal).
    """

    agents: list[str]
    robots: list[list[Candidate]]
    maner_actions: dict[str, Any]
    decision: Decision
    maner_objects: list[int | None]
    arena_size: float
    timings: dict[str, float] = field(default_factory=dict)

    def actions(self, choice: Sequence[int] | np.ndarray) -> dict[str, Any]:
        """Env actions for per-robot candidate indices (an index without a candidate waits).

        Parameters
        ----------
        choice : sequence of int
            One index per robot; an index ``>= len(robots[r])`` (or negative) waits.
        """
        from maner_env.actions import wait_action

        out: dict[str, Any] = {}
        for r, agent in enumerate(self.agents):
            c = int(choice[r])
            cands = self.robots[r]
            out[agent] = cands[c].action if 0 <= c < len(cands) else wait_action()
        return out

    def masks(self, n_candidates: int) -> np.ndarray:
        """``(M, n_candidates)`` bool: which slots hold a candidate."""
        out = np.zeros((len(self.robots), n_candidates), dtype=bool)
        for r, cands in enumerate(self.robots):
            out[r, : min(len(cands), n_candidates)] = True
        return out


def candidate_features(cset: CandidateSet, n_candidates: int) -> np.ndarray:
    """``(M, n_candidates, len(FEATURES))`` float32 feature array (module docstring)."""
    m = len(cset.robots)
    out = np.zeros((m, n_candidates, len(FEATURES)), dtype=np.float32)
    scale = max(float(cset.arena_size), 1e-6)
    col = {name: i for i, name in enumerate(FEATURES)}
    for r, cands in enumerate(cset.robots):
        n_obj = max(1, max((c.object_rank for c in cands), default=0) + 1)
        n_reg = max(1, max((c.region for c in cands), default=0) + 1)
        for k, c in enumerate(cands[:n_candidates]):
            row = out[r, k]
            row[col["valid"]] = 1.0
            row[col["maner"]] = float(c.maner)
            row[col["wait"]] = float(c.is_wait)
            if c.is_wait:
                continue
            assert c.object_xy is not None and c.place_xy is not None
            row[col["q_pick"]] = c.q_pick
            row[col["q_pick_rel"]] = c.q_pick_rel
            row[col["q_place"]] = c.q_place
            row[col["q_place_rel"]] = c.q_place_rel
            row[col["pick_cost"]] = c.pick_cost / scale
            row[col["sigma_cost"]] = c.sigma_cost / scale
            row[col["place_leg"]] = (c.sigma_cost - c.pick_cost) / scale
            row[col["carry"]] = float(np.linalg.norm(c.place_xy - c.object_xy)) / scale
            row[col["fills_target"]] = float(c.place_target >= 0)
            row[col["object_placed"]] = float(c.object_placed)
            row[col["sigma_checked"]] = float(c.sigma_checked)
            row[col["maner_object"]] = float(c.object_index == cset.maner_objects[r])
            others = {o for q, o in enumerate(cset.maner_objects) if q != r and o is not None}
            row[col["taken"]] = float(c.object_index in others)
            row[col["object_rank"]] = c.object_rank / n_obj
            row[col["region"]] = c.region / n_reg
            row[col["object_x"]], row[col["object_y"]] = c.object_xy / scale
            row[col["place_x"]], row[col["place_y"]] = c.place_xy / scale
    return out


class CandidateGenerator:
    """Algorithm 1's choice plus its alternatives, per robot (see the module docstring).

    Parameters
    ----------
    policy : ManerPolicy
        The policy whose decisions are candidate 0 (its own state is advanced by
        :meth:`propose` exactly as by ``act``). Its ``config.full_heatmaps`` is switched on
        (the candidates' features read every heatmap; the decisions stay the same).
    objects_per_robot : int
        Objects offered per robot (``K >= 1``); each brings up to ``k`` regions
        (``policy.config.effective_k``).

    Attributes
    ----------
    n_candidates : int
        Slots per robot, ``1 + K k`` (candidate 0 and every alternative).
    """

    def __init__(self, policy: Any, objects_per_robot: int = 2) -> None:
        if isinstance(objects_per_robot, bool) or not isinstance(
                objects_per_robot, (int, np.integer)) or objects_per_robot < 1:
            raise ValueError(f"objects_per_robot must be an int >= 1, got {objects_per_robot!r}")
        from .policy_config import use_full_heatmaps

        use_full_heatmaps(policy)
        self.policy = policy
        self.objects_per_robot = int(objects_per_robot)
        self.regions_per_object = int(policy.config.effective_k)
        self.n_candidates = 1 + self.objects_per_robot * self.regions_per_object
        self._rng = np.random.default_rng(0)
        self._agents: list[str] = []
        self._current: CandidateSet | None = None

    # ------------------------------------------------------------------ episode
    def reset(self, infos: Mapping[str, Mapping[str, Any]], seed: int | None = None) -> None:
        """Start an episode: ``policy.reset(infos, seed)`` and seed the alternatives' RNG."""
        self.policy.reset(dict(infos), seed=seed)
        ss = np.random.SeedSequence(None if seed is None else abs(int(seed)), spawn_key=(14,))
        self._rng = np.random.default_rng(ss)
        self._agents = sorted(infos, key=lambda a: int(infos[a].get("agent_index", 0)))
        self._current = None

    # ------------------------------------------------------------------ candidates
    def propose(self, observations: Mapping[str, Any]) -> CandidateSet:
        """One Algorithm 1 decision and the alternatives around it."""
        t0 = time.perf_counter()
        actions = self.policy.act(dict(observations))
        t1 = time.perf_counter()
        decision = self.policy.last_decision
        ctx, ws = self.policy.last_context
        agents = [a for a in self._agents if a in actions] or list(actions)
        m = len(decision.robots)
        maner_objects = [rd.object_index if rd.chosen is not None else None
                         for rd in decision.robots]
        arena = float(getattr(ws.scene, "arena_size", 0.0) or
                      ctx.geometry.camera.image_size / ctx.geometry.camera.pixels_per_meter)
        robots: list[list[Candidate]] = []
        pending: list[tuple[int, int, int]] = []  # (robot, object, rank) needing regions
        plans: list[list[tuple[int, int]]] = []  # per robot: (object, rank) in order
        for r in range(m):
            rd = decision.robots[r]
            agent = agents[r] if r < len(agents) else f"robot_{r}"
            robots.append([self._maner_candidate(decision, ws, rd, actions[agent])])
            objs = self._offered(decision, ws, r)
            plans.append(objs)
            for o, rank in objs:
                if o != rd.object_index:
                    pending.append((r, o, rank))
        regions = self._propose_regions(decision, ctx, ws, pending)
        for r in range(m):
            rd = decision.robots[r]
            first = robots[r][0]
            for o, rank in plans[r]:
                if o == rd.object_index:
                    source, qmap = rd, (None if decision.q_place is None
                                        else decision.q_place[r])
                elif (r, o) in regions:
                    source, qmap = regions[(r, o)]
                else:
                    continue
                for cand in self._region_candidates(decision, ws, source, o, rank, ctx, qmap):
                    if len(robots[r]) >= self.n_candidates:
                        break
                    if (first.object_index == o and first.place_xy is not None
                            and np.linalg.norm(first.place_xy - cand.place_xy) < _SAME_POINT_M):
                        continue
                    robots[r].append(cand)
        cset = CandidateSet(agents, robots, actions, decision, maner_objects, arena,
                            {"maner": t1 - t0, "alternatives": time.perf_counter() - t1})
        self._current = cset
        return cset

    def commit(self, choice: Sequence[int] | np.ndarray) -> None:
        """Record the executed choice (per-robot candidate indices) in the policy's memory.

        Choosing candidate 0 everywhere changes nothing (``act`` already recorded it). Otherwise
        the policy's record of the objects picked this step (its tabu rule) becomes the
        executed pick-places.
        """
        cset = self._current
        if cset is None:
            raise RuntimeError("call propose() before commit()")
        idx = [int(c) for c in choice]
        if all(c == 0 for c in idx):
            return
        last = []
        for r, c in enumerate(idx):
            cands = cset.robots[r]
            if 0 <= c < len(cands) and not cands[c].is_wait:
                last.append((r, np.asarray(cands[c].object_xy, dtype=np.float64).copy()))
        self.policy._last = last

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _scores(decision: Decision, r: int) -> np.ndarray:
        est = decision.estimate
        n = est.n_objects
        if decision.q_pick is None or not n:
            return np.zeros(n)
        ij = decision.geometry.patch_of_pixel(est.object_pixels)
        return np.asarray(decision.q_pick[r][ij[:, 0], ij[:, 1]], dtype=np.float64)

    def _offered(self, decision: Decision, ws: Any, r: int) -> list[tuple[int, int]]:
        """``[(object, rank)]``: Algorithm 1's object first, then the best offered ones."""
        ok = decision.offerable
        rd = decision.robots[r]
        if ok is None or not ok.shape[1]:
            objs = []
        else:
            score = self._scores(decision, r)
            cost = np.where(np.isfinite(ws.pick_cost[r]), ws.pick_cost[r], 1e18)
            offered = np.flatnonzero(ok[r])
            order = offered[np.lexsort((cost[offered], -score[offered]))]
            objs = [int(o) for o in order]
        if rd.object_index is not None:
            objs = [int(rd.object_index)] + [o for o in objs if o != rd.object_index]
        return [(o, k) for k, o in enumerate(objs[: self.objects_per_robot])]

    def _maner_candidate(self, decision: Decision, ws: Any, rd: RobotDecision,
                         action: Any) -> Candidate:
        if rd.chosen is None or rd.object_index is None:
            return Candidate(rd.robot, action, maner=True)
        return self._candidate(decision, ws, rd, int(rd.object_index), int(rd.chosen), 0,
                               action, maner=True, sigma_checked=True,
                               q_place_map=None if decision.q_place is None
                               else decision.q_place[rd.robot])

    def _candidate(self, decision: Decision, ws: Any, rd: RobotDecision, o: int, j: int,
                   rank: int, action: Any, maner: bool = False, sigma_checked: bool = False,
                   q_place_map: np.ndarray | None = None) -> Candidate:
        est = decision.estimate
        r = rd.robot
        score = self._scores(decision, r)
        ok = decision.offerable
        best = float(score[ok[r]].max()) if ok is not None and ok[r].any() else float(score[o])
        place = np.asarray(rd.place_xy[j], dtype=np.float64)
        q_place = q_rel = 0.0
        if q_place_map is not None:
            i, k = decision.geometry.patch_of_world(place)
            q_place = float(q_place_map[i, k])
            top = float(q_place_map.max())
            q_rel = q_place / top if top > 0 else 0.0
        pick = float(ws.pick_cost[r, o])
        match = getattr(self.policy, "_match", None)  # this decision's object -> target match
        placed = (match is not None and o < len(match.object_target)
                  and bool(match.object_target[o] >= 0))
        return Candidate(
            robot=r, action=action, maner=maner, object_index=o,
            object_xy=np.asarray(est.object_positions[o], dtype=np.float64).copy(),
            place_xy=place.copy(), place_target=int(rd.place_target[j]),
            q_pick=float(score[o]), q_pick_rel=float(score[o] / best) if best > 0 else 0.0,
            q_place=q_place, q_place_rel=q_rel,
            pick_cost=pick if np.isfinite(pick) else 0.0,
            sigma_cost=float(rd.place_cost[j]), sigma_checked=sigma_checked,
            object_placed=placed, object_rank=rank, region=j,
        )

    def _region_candidates(self, decision: Decision, ws: Any, rd: RobotDecision, o: int,
                           rank: int, ctx: Any, qmap: np.ndarray | None) -> list[Candidate]:
        """One candidate per region of ``rd`` (object ``o``) with a finite σ cost."""
        from maner_env.actions import pick_place_action

        camera = ctx.geometry.camera
        size = float(camera.image_size)
        uv = np.asarray(decision.estimate.object_pixels[o], dtype=np.float64)
        out = []
        for j in range(len(rd.place_xy)):
            if not np.isfinite(rd.place_cost[j]):
                continue
            place_uv = camera.world_to_pixel(np.asarray(rd.place_xy[j], dtype=np.float64))
            action = pick_place_action(np.clip(uv, 0.0, size), np.clip(place_uv, 0.0, size))
            out.append(self._candidate(decision, ws, rd, o, j, rank, action,
                                       q_place_map=qmap))
        return out

    def _propose_regions(self, decision: Decision, ctx: Any, ws: Any,
                         pending: list[tuple[int, int, int]]
                         ) -> dict[tuple[int, int], tuple[RobotDecision, np.ndarray | None]]:
        """Region proposal (lines 12-24) for the alternative (robot, object) pairs:
        ``{(robot, object): (its RobotDecision, its Q_place)}`` where any region was found."""
        if not pending:
            return {}
        policy = self.policy
        cfg = policy.config
        q_maps: list[np.ndarray | None] = [None] * len(pending)
        if cfg.variant != "no-place" and decision.q_place is not None:
            # An object Algorithm 1 gave another robot q reuses q's Q_place (same Φ_qual input;
            # Φ_feas with the other picks as -1 discs); the rest get one batched call.
            owner = {rd.object_index: rd.robot for rd in decision.robots
                     if rd.object_index is not None}
            fresh = []
            for i, (r, o, _rank) in enumerate(pending):
                q = owner.get(o)
                if q is not None and q != r:
                    q_maps[i] = np.asarray(decision.q_place[q], dtype=np.float64)
                else:
                    fresh.append(i)
            if fresh:
                q_f, q_q = self._place_heatmaps(decision, ctx, [pending[i] for i in fresh])
                for i, qmap in zip(fresh, cfg.w_feas * q_f + cfg.w_qual * q_q, strict=True):
                    q_maps[i] = qmap
        elif cfg.variant != "no-place":  # no robot proposed (decision.q_place unset)
            q_f, q_q = self._place_heatmaps(decision, ctx, pending)
            q_maps = list(cfg.w_feas * q_f + cfg.w_qual * q_q)
        est = decision.estimate
        out: dict[tuple[int, int], tuple[RobotDecision, np.ndarray | None]] = {}
        timings = {"kmeans": 0.0}
        saved = policy._rng
        policy._rng = self._rng  # the alternatives never draw from Algorithm 1's stream
        try:
            for (r, o, _rank), qmap in zip(pending, q_maps, strict=True):
                rd = RobotDecision(r, ctx.robot_positions[r].copy(), object_index=o,
                                   object_xy=est.object_positions[o].copy(),
                                   object_uv=est.object_pixels[o].copy(), status="proposed")
                policy._regions(rd, qmap, ctx, ws, timings)
                if len(rd.place_xy):
                    out[(r, o)] = (rd, qmap)
        finally:
            policy._rng = saved
        return out

    def _place_heatmaps(self, decision: Decision, ctx: Any,
                        pending: list[tuple[int, int, int]]) -> tuple[np.ndarray, np.ndarray]:
        """``(Q_feas, Q_qual)`` ``(P, H_l, W_l)`` of the pending pairs, one batch per network;
        the other robots' picks of Algorithm 1 are ``M_f``'s ``-1`` discs."""
        import torch

        from .encoding import feas_input, qual_input

        est = ctx.estimate
        pos = np.asarray(est.object_positions, dtype=np.float64).reshape(-1, 2)
        picked = [rd.object_index for rd in decision.robots]
        source = self.policy._source
        nets = getattr(source, "nets", None)
        if nets is None:  # label teachers (oracle): one call per pair
            f_list, q_list = [], []
            for r, o, _ in pending:
                others = [p for q, p in enumerate(picked) if q != r and p is not None]
                q_f, q_q = source.place(ctx, [o, *others])
                f_list.append(q_f[0])
                q_list.append(q_q[0])
            return np.stack(f_list), np.stack(q_list)
        feas = []
        for r, o, _ in pending:
            others = [p for q, p in enumerate(picked) if q != r and p is not None and p != o]
            feas.append(feas_input(est.blocked, pos[o], pos[others], ctx.geometry, ctx.spec).map)
        objs = sorted({o for _, o, _ in pending})
        qual = {o: qual_input(ctx.current, ctx.target, est.object_mask(o),
                              int(est.object_colors[o]), ctx.geometry) for o in objs}
        with torch.inference_mode():
            q_f = nets["feas"].predict(None, np.stack(feas), batch_size=len(feas))
            q_q_u = nets["qual"].predict(np.stack([qual[o].img for o in objs]),
                                         np.stack([qual[o].map for o in objs]),
                                         batch_size=len(objs))
        row = {o: i for i, o in enumerate(objs)}
        q_q = np.stack([q_q_u[row[o]] for _, o, _ in pending])
        return np.asarray(q_f, dtype=np.float64), np.asarray(q_q, dtype=np.float64)
