"""The classical-baseline skeleton (paper V-A): perceive, propose, check with σ, clear obstructions.

Both baselines work from observations only: the ``current`` / ``target`` images (classical
perception :func:`maner_agents.perception.perceive`), the reset infos' camera, robot spec and
env config. They never read ``env.unwrapped.scene``.

One macro-step of a :class:`ClassicalPolicy`:

1. **Perceive** ``Z_t`` (objects, robots) every step and ``Z_T`` (targets, static obstacles)
   once per episode (cached in the :class:`~baselines.world.EpisodeContext`).
2. **Assess** (:class:`~baselines.world.WorldState`): which targets are *satisfied*
   (one-to-one same-colour matching within tolerance, :func:`maner_env.matching.match_targets`
   on the perceived positions), which open targets are *free* (no object on them) and which are
   *occupied* by a misplaced object (that object must move first: non-monotone instances).
3. **Propose** tasks (object -> place point per robot): the policy-specific part
   (:meth:`ClassicalPolicy.propose`).
4. **Check** the tasks jointly with σ (:func:`baselines.feasibility.check_tasks`, the env's
   goal semantics and a deterministic expansion budget). A robot σ cannot plan gets the
   *obstructing* objects of its task cleared instead (:mod:`baselines.clearing`): the first
   obstructor along its static-map route is relocated to a spot chosen by the policy
   (:meth:`ClassicalPolicy.choose_spot`) among free spots away from targets, objects, robots
   and the routes of the step's tasks.
5. **Act**: pick point = the perceived object's pixel centroid, place point = the target's
   perceived pixel centroid (or the relocation spot mapped with the camera).

Everything random comes from the policy's ``np.random.Generator`` (seeded in ``reset``) and every
search is bounded by expansion / candidate counts, never by wall-clock time, so the actions are
a deterministic function of the seed and the observations.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Sequence
from typing import Any

import numpy as np

from baselines.clearing import find_obstructors, relocation_spots, task_route, walls_off
from baselines.config import BaselineConfig
from baselines.feasibility import PlanCheck, check_tasks
from baselines.history import LayoutHistory
from baselines.world import EpisodeContext, Task, WorldState
from maner_agents.perception import perceive
from maner_agents.policy import BasePolicy
from maner_env.actions import pick_place_action, wait_action
from maner_env.stranding import safe_moves, stranded_goals

__all__ = ["ClassicalPolicy"]


class ClassicalPolicy(BasePolicy):
    """Skeleton of a classical baseline: perceive, propose, check with σ, clear obstructions.

    Subclasses implement :meth:`propose` (which robot moves which object where) and
    :meth:`choose_spot` (which relocation spot an obstructor goes to).

    Parameters
    ----------
    config : BaselineConfig, optional
        Shared knobs; keyword arguments override its fields (``plan_budget=...``).
    **overrides
        :class:`BaselineConfig` fields.
    """

    def __init__(self, config: BaselineConfig | None = None, **overrides: Any) -> None:
        super().__init__()
        base = config if config is not None else BaselineConfig()
        if not isinstance(base, BaselineConfig):
            raise ValueError(f"config must be a BaselineConfig, got {type(base).__name__}")
        unknown = set(overrides) - set(BaselineConfig.__dataclass_fields__)
        if unknown:
            raise ValueError(
                f"unknown keyword(s) {sorted(unknown)}; allowed: "
                f"{sorted(BaselineConfig.__dataclass_fields__)}"
            )
        fields_ = {**{k: getattr(base, k) for k in BaselineConfig.__dataclass_fields__},
                   **overrides}
        self.config = BaselineConfig(**fields_)
        self.rng = np.random.default_rng(0)
        self.ctx: EpisodeContext | None = None
        self._issued: dict[tuple[int, int, int], int] = {}
        self._clears: dict[tuple[int, int, int], int] = {}
        self._clear_for: dict[int, tuple[int, int, int]] = {}
        self._last_picks: list[np.ndarray] = []
        self.last_tasks: dict[int, Task] = {}
        self.last_expansions = 0
        self.history = LayoutHistory(self.config.layout_tol)
        self._layout = -1
        self._stalled = 0
        self._guard_off = False

    # ------------------------------------------------------------------ life cycle
    def reset(self, infos: dict[str, dict[str, Any]], seed: int | None = None) -> None:
        """Start an episode: store the infos, seed the generator, drop every cache."""
        super().reset(infos, seed)
        self.rng = np.random.default_rng(seed)
        self.ctx = None
        self._issued = {}
        self._clears = {}
        self._clear_for = {}
        self._last_picks = []
        self.last_tasks = {}
        self.last_expansions = 0
        self.history = LayoutHistory(self.config.layout_tol)
        self._layout = -1
        self._stalled = 0

    @property
    def failure_reason(self) -> str | None:
        """Why the episode is not progressing, for the benchmark record (``None``: it is).

        ``"stalled: ..."`` when the last decisions sent ``wait`` to every robot although the
        perceived scene is not solved (no task σ could plan, nothing left to clear, or every
        move would re-enter a layout already entered ``max_layout_entries`` times).
        """
        if self._stalled == 0:
            return None
        return (f"stalled: every robot waited for the last {self._stalled} step(s) on an "
                f"unsolved scene (no plannable task)")

    def _budget(self) -> int:
        assert self.ctx is not None
        b = self.config.plan_budget
        return int(self.ctx.planner_budget if b is None else min(b, self.ctx.planner_budget))

    # ------------------------------------------------------------------ hooks
    @abstractmethod
    def propose(self, state: WorldState, robots: Sequence[int], busy: frozenset[int] = frozenset(),
                taken: Sequence[np.ndarray] = ()) -> dict[int, Task]:
        """Tasks for (a subset of) the free ``robots`` (robot -> task), the policy's choice.

        ``busy`` are objects other tasks already move and ``taken`` their place points (a
        re-proposal after some robots could not be planned)."""

    @abstractmethod
    def choose_spot(self, spots: np.ndarray, costs: np.ndarray) -> int:
        """Index of the relocation spot to use among ``spots`` (non-empty)."""

    # ------------------------------------------------------------------ helpers for subclasses
    def blocked_key(self, state: WorldState, obj: int) -> tuple[int, int]:
        """Key of an object's position (pixels, rounded) for the repeat counter."""
        u, v = np.round(state.obj_uv[obj]).astype(int)
        return int(u), int(v)

    def pair_stuck(self, state: WorldState, robot: int, obj: int) -> bool:
        """Whether ``robot``'s picks of ``obj`` (at its current position) failed too often."""
        key = (int(robot), *self.blocked_key(state, obj))
        return self._issued.get(key, 0) >= self.config.max_repeats

    def is_stuck(self, state: WorldState, obj: int) -> bool:
        """Whether every robot's picks of ``obj`` (at its current position) failed too often."""
        return all(self.pair_stuck(state, r, obj) for r in range(state.robots.shape[0]))

    def places_allowed(self, state: WorldState, obj: int, points: np.ndarray) -> np.ndarray:
        """Per place point, whether moving ``obj`` there keeps clear of a livelock.

        False where the move would re-enter a layout entered ``max_layout_entries`` times or
        repeats a move made from this (revisited) layout before
        (:meth:`baselines.history.LayoutHistory.forbidden_places`). All True outside
        :meth:`act` (no layout recorded for ``state``).
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if self._layout < 0 or len(pts) == 0:
            return np.ones(len(pts), dtype=bool)
        cache = state.cache.setdefault("forbidden_places", {})
        bad = cache.get(obj)
        if bad is None:
            bad = self.history.forbidden_places(self._layout, state.objects, state.colors,
                                                int(obj), self.config.max_layout_entries)
            cache[obj] = bad
        if len(bad) == 0:
            return np.ones(len(pts), dtype=bool)
        d = np.linalg.norm(pts[:, None, :] - bad[None, :, :], axis=-1).min(axis=1)
        return d >= self.history.tol

    def move_allowed(self, state: WorldState, obj: int, place: np.ndarray) -> bool:
        """:meth:`places_allowed` for one place point."""
        return bool(self.places_allowed(state, obj, np.asarray(place)[None])[0])

    def safe_tasks(self, state: WorldState, tasks: dict[int, Task]) -> dict[int, Task]:
        """``tasks`` less the moves that would strand a goal (the stranding guard).

        :func:`maner_env.stranding.safe_moves` on the perceived scene: no move is kept that,
        with the others, would leave a misplaced object or open target walled off by placed
        objects. ``tasks`` unchanged when :attr:`BaselineConfig.avoid_stranding` is off.
        Cached per step for the same moves; the stranded goals of the step's state are
        computed once.
        """
        if not self.config.avoid_stranding or self._guard_off or not tasks:
            return tasks
        key = tuple(sorted((r, t.obj, round(float(t.place[0]), 4), round(float(t.place[1]), 4))
                           for r, t in tasks.items()))
        cache = state.cache.setdefault("safe_tasks", {})
        keep = cache.get(key)
        if keep is None:
            now = state.cache.get("stranded_now")
            if now is None:
                now = state.cache["stranded_now"] = stranded_goals(state.scene,
                                                                   state.ctx.success_tol)
            keep = frozenset(safe_moves(state.scene, state.ctx.success_tol,
                                        {r: (t.obj, t.place) for r, t in tasks.items()}, now))
            cache[key] = keep
        return {r: t for r, t in tasks.items() if r in keep}

    def is_safe(self, state: WorldState, task: Task) -> bool:
        """Whether ``task`` alone strands no goal (:meth:`safe_tasks`)."""
        return bool(self.safe_tasks(state, {task.robot: task}))

    def target_task(self, state: WorldState, robot: int, obj: int, target: int) -> Task:
        """A task moving ``obj`` onto ``target`` (place point = the target's pixel centroid)."""
        return Task(robot, int(obj), state.targets[target].copy(),
                    state.target_uv[target].copy(), "target", int(target))

    def spot_task(self, state: WorldState, robot: int, obj: int, spot: np.ndarray,
                  kind: str) -> Task:
        """A task moving ``obj`` to a relocation spot in metres."""
        uv = state.ctx.camera.world_to_pixel(np.asarray(spot, dtype=np.float64))
        return Task(robot, int(obj), np.asarray(spot, dtype=np.float64), uv, kind, -1)

    def park(self, state: WorldState, robot: int, obj: int, routes: Sequence[np.ndarray],
             taken: Sequence[np.ndarray], kind: str,
             avoid: tuple[np.ndarray, float] | None = None) -> Task | None:
        """A task parking ``obj`` at a :func:`relocation_spots` spot (:meth:`choose_spot`).

        Spots are costed from where ``robot`` can stand to pick ``obj`` up, so a spot that only
        the far side of the object reaches (an obstructor in a doorway) is never offered."""
        dm = state.object_distance_map(obj, robot)
        # The spot must leave the object's own reach region free (the robot stands there).
        region = state.pick_region(obj)
        stand = state.grid.cell_to_point(np.argwhere(region))
        routes = [*routes, stand] if len(stand) else list(routes)
        spots, costs = relocation_spots(state, dm, routes, taken, obj,
                                        self.config.spot_clearance, self.config.max_candidates,
                                        avoid)
        allowed = self.places_allowed(state, obj, spots)
        if not allowed.all():
            spots, costs = spots[allowed], costs[allowed]
        if len(spots) == 0:
            return None
        k = self.choose_spot(spots, costs)
        return self.spot_task(state, robot, obj, spots[k], kind)

    # ------------------------------------------------------------------ act
    def act(self, observations: dict[str, Any]) -> dict[str, Any]:
        """One action per agent: pick-place for planned tasks, wait otherwise."""
        agents = list(observations)
        if not agents:
            return {}
        if self.ctx is None:
            if not self.infos:
                raise RuntimeError(f"{type(self).__name__}.act called before reset(infos)")
            self.ctx = EpisodeContext.build(self.infos, observations[agents[0]]["target"])
        ctx = self.ctx
        first = observations[ctx.agents[0]] if ctx.agents[0] in observations else \
            observations[agents[0]]
        current = perceive(np.asarray(first["current"]), ctx.camera, n_robots=len(ctx.agents),
                           robot=ctx.spec)
        poses = np.array([np.asarray(observations[a]["pose"], dtype=np.float64)
                          if a in observations else np.full(3, np.nan) for a in ctx.agents])
        state = WorldState(ctx, current, poses, self.config.satisfied_tol_frac)
        self._update_repeats(state)
        self._layout = self.history.enter(state.objects, state.colors)
        self._clear_for = {}
        try:
            tasks = self.decide(state, [i for i, a in enumerate(ctx.agents) if a in observations])
        finally:
            layout, self._layout = self._layout, -1
        self.history.record(layout, [(state.objects[t.obj], t.place) for t in tasks.values()])
        unsolved = state.objects.shape[0] > 0 and not state.solved()
        self._stalled = self._stalled + 1 if unsolved and not tasks else 0
        self.last_tasks = tasks
        self._record_issued(state, tasks)
        self._last_picks = [state.objects[t.obj].copy() for t in tasks.values()]
        out: dict[str, Any] = {}
        limit = float(ctx.image_size)
        for i, a in enumerate(ctx.agents):
            if a not in observations:
                continue
            t = tasks.get(i)
            if t is None:
                out[a] = wait_action()
            else:
                out[a] = pick_place_action(np.clip(state.obj_uv[t.obj], 0.0, limit),
                                           np.clip(t.place_uv, 0.0, limit))
        return out

    def _record_issued(self, state: WorldState, tasks: dict[int, Task]) -> None:
        """Count the step's picks per (robot, object position) for :meth:`pair_stuck`, and
        the clearings issued for a task σ could not plan: after ``max_clears`` of them the
        blocked (robot, object) pair is stuck, like a pick that keeps failing."""
        for t in tasks.values():
            key = (t.robot, *self.blocked_key(state, t.obj))
            self._issued[key] = self._issued.get(key, 0) + 1
            blocked = self._clear_for.get(t.robot)
            if blocked is not None and t.kind == "clear" and self.config.max_clears:
                self._clears[blocked] = self._clears.get(blocked, 0) + 1
                if self._clears[blocked] >= self.config.max_clears:
                    self._issued[blocked] = max(self._issued.get(blocked, 0),
                                                self.config.max_repeats)

    def _update_repeats(self, state: WorldState) -> None:
        """Forget the repeat count of positions that no longer hold an object."""
        if not self._issued:
            return
        keys = {self.blocked_key(state, j) for j in range(state.objects.shape[0])}
        self._issued = {k: v for k, v in self._issued.items() if k[1:] in keys}
        self._clears = {k: v for k, v in self._clears.items() if k[1:] in keys}

    def decide(self, state: WorldState, robots: Sequence[int]) -> dict[int, Task]:
        """Propose, check with σ, clear obstructions (bounded); escape a stall by search.

        When that leaves every robot waiting on an unsolved scene, :meth:`escape` searches for
        one plannable move instead, so the policy never stands still while a move exists; if
        the stranding guard (:meth:`safe_tasks`) is what left them waiting, the step is decided
        again without it.
        """
        tasks = self._decide(state, robots)
        if tasks or state.solved() or state.objects.shape[0] == 0:
            return tasks
        tasks = self.escape(state, robots)
        if tasks or not self.config.avoid_stranding:
            return tasks
        # The stranding guard left every robot waiting: this step is made without it (a
        # stranded goal can still be served by clearing placed objects; a stall serves none).
        self._guard_off = True
        try:
            return self._decide(state, robots) or self.escape(state, robots)
        finally:
            self._guard_off = False

    def escape(self, state: WorldState, robots: Sequence[int]) -> dict[int, Task]:
        """One σ-checked move when :meth:`propose` and clearing found none (a stall).

        A bounded search (at most :attr:`BaselineConfig.escape_checks` σ checks): misplaced
        objects nearest a robot first; for each, the robots nearest to it; for each pair, the
        object's free same-colour targets first, then relocation spots spread over the cost
        range (nearest, then farther ones). The first move σ plans that keeps clear of the
        livelock guard and of the stranding guard (:meth:`safe_tasks`) is returned
        (robot -> task); ``{}`` when none is found.
        """
        cfg = self.config
        if cfg.escape_checks == 0 or not robots:
            return {}
        budget = self._budget()
        objs = [int(j) for j in state.misplaced if not self.is_stuck(state, int(j))]
        rob = np.asarray(list(robots), dtype=np.int64)
        if not objs:
            return {}
        near = np.linalg.norm(state.objects[objs][:, None, :] - state.robots[rob][None], axis=-1)
        checks = 0
        for oi in np.argsort(near.min(axis=1), kind="stable"):
            obj = objs[int(oi)]
            for ri in np.argsort(near[oi], kind="stable"):
                r = int(rob[ri])
                if self.pair_stuck(state, r, obj):
                    continue
                for task in self._escape_moves(state, r, obj):
                    if checks >= cfg.escape_checks:
                        return {}
                    if not self._off_capped_layouts(state, {r: task}):
                        continue
                    if not self.is_safe(state, task):
                        continue
                    checks += 1
                    check = check_tasks(state, {r: task}, budget,
                                        int(self.rng.integers(2**31 - 1)))
                    self.last_expansions += check.expansions
                    if not check.failed:
                        return {r: task}
        return {}

    def _escape_moves(self, state: WorldState, robot: int, obj: int) -> list[Task]:
        """Candidate moves of :meth:`escape` for one (robot, object) pair, in trial order."""
        out = [self.target_task(state, robot, obj, int(t)) for t in state.free_targets()
               if state.target_colors[t] == state.colors[obj]
               and state.place_ok(state.targets[t], obj, ())
               and self.move_allowed(state, obj, state.targets[t])]
        dm = state.object_distance_map(obj, robot)
        region = state.pick_region(obj)
        stand = state.grid.cell_to_point(np.argwhere(region))
        spots, costs = relocation_spots(state, dm, [stand] if len(stand) else [], (), obj,
                                        self.config.spot_clearance, self.config.max_candidates)
        if len(spots):
            allowed = self.places_allowed(state, obj, spots)
            spots, costs = spots[allowed], costs[allowed]
        if len(spots):
            order = np.argsort(costs, kind="stable")
            picks = np.unique(np.linspace(0, len(order) - 1, 4).round().astype(int))
            out += [self.spot_task(state, robot, obj, spots[order[k]], "clear") for k in picks]
        return out

    def _decide(self, state: WorldState, robots: Sequence[int]) -> dict[int, Task]:
        """Propose, check with σ, replace failed tasks by obstruction clearing (bounded)."""
        cfg = self.config
        self.last_expansions = 0
        if state.solved() or state.objects.shape[0] == 0:
            return {}
        tasks = self.propose(state, list(robots))
        self.move_off_targets(state, [r for r in robots if r not in tasks], tasks)
        budget = self._budget()
        tried_clear: set[int] = set()
        dead: set[int] = set()
        for _call in range(cfg.max_plan_calls):
            if not tasks:
                break
            check = check_tasks(state, tasks, budget, int(self.rng.integers(2**31 - 1)))
            self.last_expansions += check.expansions
            if not check.failed:
                return self._settle(state, tasks, budget, check)
            if budget < state.ctx.planner_budget and all(
                    "budget" in check.reasons.get(r, "") for r in check.failed):
                # Our smaller budget ran out: undecided, not infeasible; the env plans with its
                # own (larger) budget and a pick that keeps failing becomes "stuck".
                return self._settle(state, tasks, budget, check)
            routes = {r: task_route(state, t) for r, t in tasks.items()}
            ok = {r: t for r, t in tasks.items() if r not in check.failed}
            conflict: set[int] = set()
            if cfg.solo_checks and _call == 0 and len(tasks) > 1:
                # Tasks that fail only jointly (the robots block each other) are added back
                # one at a time, the others' first; only tasks that fail alone get clearing.
                alone = {}
                for r in sorted(check.failed):
                    solo = check_tasks(state, {r: tasks[r]}, budget,
                                       int(self.rng.integers(2**31 - 1)))
                    self.last_expansions += solo.expansions
                    alone[r] = not solo.failed
                for r in sorted(r for r in alone if alone[r]):
                    trial = {**ok, r: tasks[r]}
                    joint = check_tasks(state, trial, budget, int(self.rng.integers(2**31 - 1)))
                    self.last_expansions += joint.expansions
                    if not joint.failed:
                        ok = trial
                conflict = {r for r in alone if alone[r] and r not in ok}
                check = PlanCheck(frozenset(r for r in check.failed if r not in ok),
                                  check.reasons, check.expansions)
            busy = {t.obj for t in tasks.values()}
            changed = False
            for r in sorted(check.failed):
                t = tasks[r]
                if t.kind == "clear" or r in conflict:
                    # A clearing move that cannot be planned: the robot waits. A task that
                    # fails only jointly has nothing to clear: it waits or is re-proposed.
                    continue
                route = routes.get(r)
                obs = find_obstructors(route, state.objects, sorted(busy), state.ctx.plan_radius,
                                       state.ctx.spec.object_radius, state.ctx.cell_size)
                obs = [j for j in obs if j not in tried_clear and not self.is_stuck(state, j)]
                taken = [x.place for x in ok.values()]
                keep = [rt for rt in routes.values() if rt is not None]
                # The first obstructor along the route that can be moved somewhere allowed.
                new = None
                for j in obs:
                    new = self.relocate(state, r, j, keep, taken)
                    if new is not None:
                        break
                if new is None:
                    continue
                tried_clear.add(j)
                busy.add(j)
                ok[r] = new
                self._clear_for[r] = (r, *self.blocked_key(state, t.obj))
                changed = True
            # Robots with nothing to clear: drop one of them (they may fail only because of
            # each other) and re-check the rest; another robot may take the dropped object.
            unfixed = sorted(r for r in check.failed if r not in ok)
            if unfixed:
                dead.add(unfixed[-1])
                ok.update({r: tasks[r] for r in unfixed[:-1]})
                changed = True
            idle = [r for r in robots if r not in ok and r not in dead]
            if idle:
                more = self.propose(state, idle, frozenset(x.obj for x in ok.values()),
                                    [x.place for x in ok.values()])
                changed = changed or bool(more)
                ok.update(more)
            tasks = ok
            if not changed:
                break
        return self._settle(state, tasks, budget)

    def _settle(self, state: WorldState, tasks: dict[int, Task], budget: int,
                check: PlanCheck | None = None) -> dict[int, Task]:
        """The step's final tasks: σ-checked again after every drop, never a livelock move.

        Tasks σ fails are dropped and the rest re-checked (a dropped robot waits, and σ treats
        a waiting robot as an obstacle, which can fail the others). Jointly, the moves must
        not re-enter a layout already entered ``max_layout_entries`` times (the last robot's
        task is dropped until they do not) and must strand no goal (:meth:`safe_tasks`).
        ``check`` is a check of ``tasks`` already made.
        """
        undecided = budget < state.ctx.planner_budget
        for _ in range(state.robots.shape[0] + 1):
            kept = self.safe_tasks(state, self._off_capped_layouts(state, tasks))
            if not kept:
                return {}
            if check is None or len(kept) != len(tasks):
                check = check_tasks(state, kept, budget, int(self.rng.integers(2**31 - 1)))
                self.last_expansions += check.expansions
            tasks = kept
            keep = {r: t for r, t in tasks.items() if r not in check.failed
                    or (undecided and "budget" in check.reasons.get(r, ""))}
            if len(keep) == len(tasks):
                return keep
            tasks, check = keep, None
        return {}

    def _off_capped_layouts(self, state: WorldState, tasks: dict[int, Task]
                            ) -> dict[int, Task]:
        """``tasks`` less the last robots' tasks while their joint moves would re-enter a
        layout entered ``max_layout_entries`` times (:class:`LayoutHistory`)."""
        if self._layout < 0 or not tasks:
            return tasks
        out = dict(tasks)
        while out:
            nxt = self.history.predicted(state.objects, state.colors,
                                         {t.obj: t.place for t in out.values()})
            if nxt < 0 or self.history.entries(nxt) < self.config.max_layout_entries:
                break
            del out[max(out)]
        return out

    def move_off_targets(self, state: WorldState, idle: Sequence[int],
                         tasks: dict[int, Task]) -> None:
        """Give idle robots that stand on a free open target a move that takes them away.

        A robot can only move by a pick-place, so it relocates the misplaced object nearest
        to it (one that no task moves; the target's own candidates first) to a spot at least
        ``keep_out + reach`` from the target, where the robot ends the step. Adds to ``tasks``.
        """
        blocked = state.robot_blocked_targets()
        if not blocked:
            return
        busy = {t.obj for t in tasks.values()}
        for t, r in sorted(blocked.items()):
            if r not in idle or r in tasks:
                continue
            cand = [int(j) for j in state.misplaced if int(j) not in busy
                    and not self.is_stuck(state, int(j))]
            if not cand:
                return
            same = [j for j in cand if state.colors[j] == state.target_colors[t]]
            pool = same or cand
            d = np.linalg.norm(state.objects[pool] - state.robots[r], axis=1)
            j = pool[int(np.argmin(d))]
            taken = [x.place for x in tasks.values()]
            avoid = (state.targets[t:t + 1], state.keep_out + state.ctx.spec.reach)
            task = self.park(state, r, j, [], taken, "clear", avoid)
            if task is not None:
                tasks[r] = task
                busy.add(j)

    def relocate(self, state: WorldState, robot: int, obj: int, routes: Sequence[np.ndarray],
                 taken: Sequence[np.ndarray]) -> Task | None:
        """Task moving obstructor ``obj`` out of the way (its own free target if it has one)."""
        if state.object_target[obj] < 0:
            free = [int(t) for t in state.free_targets()
                    if state.target_colors[t] == state.colors[obj]
                    and state.place_ok(state.targets[t], obj, taken)
                    and not walls_off(state, obj, state.targets[t])
                    and self.move_allowed(state, obj, state.targets[t])]
            if free:
                dm = state.reach_cost(state.object_distance_map(obj, robot))
                cells = state.grid.point_to_cell(state.targets[free])
                cost = dm[cells[:, 0], cells[:, 1]]
                if np.isfinite(cost).any():
                    k = int(np.argmin(cost))
                    return self.target_task(state, robot, obj, free[k])
        return self.park(state, robot, obj, routes, taken, "clear")
