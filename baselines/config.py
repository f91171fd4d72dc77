"""Configuration of the classical baselines: :class:`BaselineConfig` (frozen, validated)."""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["BaselineConfig"]


@dataclass(frozen=True)
class BaselineConfig:
    """Knobs shared by both classical baselines (all searches are count-bounded).

    Attributes
    ----------
    plan_budget : int or None
        σ node expansions per feasibility check; ``None`` uses the env's ``planner_budget``
        from the reset infos (the budget the env itself plans with).
    max_plan_calls : int
        Feasibility checks (σ calls) per macro-step; robots still unplanned after them wait.
    max_candidates : int
        Largest number of relocation spots considered per obstructor (spots are sub-sampled
        on a regular lattice first, so the choice is deterministic).
    spot_clearance : float
        Smallest distance (m) between a relocation spot and any target (so parked objects do
        not become new obstructions of the goals).
    satisfied_tol_frac : float
        A target counts as satisfied when a same-coloured object is perceived within
        ``satisfied_tol_frac * success_tol`` of it (margin for perception error).
    max_repeats : int
        A pick of an object that was issued this many times without the object moving is
        skipped from then on (it is stuck, e.g. the env's planner keeps failing on it).
    detour_penalty : float
        Metres added to a shortest-path distance measured on the static map when the
        cluttered map has no path (the pair needs clearing first; greedy matching cost).
    max_layout_entries : int
        Livelock guard (:class:`baselines.history.LayoutHistory`): the policy never makes a
        move that would take the objects back into a layout the episode already entered this
        many times, and on a revisited layout it does not repeat a move made there before.
    layout_tol : float
        Two object layouts are the same when every object is within this distance (m) of a
        same-coloured object of the other.
    escape_checks : int
        σ checks the stall escape (:meth:`baselines.policy.ClassicalPolicy.escape`) may spend
        in a macro-step where proposal and clearing left every robot waiting (0: no escape).
    max_clears : int
        Obstruction clearings issued for one robot's task on one object (while the object
        stays put) before that (robot, object) pair counts as stuck, as after ``max_repeats``
        failed picks: when moving its route's obstructors does not make the task plannable,
        what blocks it is something else (often the robot that clears, parked in the
        corridor) and clearing again only shuffles objects (0: unbounded).
    solo_checks : bool
        When σ fails a step's tasks jointly, check each failed task alone (one σ call each):
        those σ plans alone are added back one at a time while the joint plan holds, and only
        those it cannot plan alone get obstruction clearing (``False``: clear for every failed
        task, the earlier rule).
    avoid_stranding : bool
        Stranding guard: no move is made that would strand a goal
        (:func:`maner_env.stranding.safe_moves` on the perceived scene: a misplaced object or
        open target that placed objects would wall off from every robot, e.g. a sort arc
        filled in an order that closes a wall between one colour's objects and its targets);
        Greedy then takes another pair, Random the robot's next object, and a robot with no
        safe move waits; a step in which the guard leaves every robot waiting is decided
        without it (``False``: the earlier rule, only :func:`baselines.clearing.walls_off` per
        move).
    """

    plan_budget: int | None = 40_000
    max_plan_calls: int = 4
    max_candidates: int = 400
    spot_clearance: float = 0.3
    satisfied_tol_frac: float = 0.8
    max_repeats: int = 3
    detour_penalty: float = 5.0
    max_layout_entries: int = 2
    layout_tol: float = 0.05
    escape_checks: int = 12
    max_clears: int = 3
    solo_checks: bool = True
    avoid_stranding: bool = True

    def __post_init__(self) -> None:
        if self.plan_budget is not None and (
            isinstance(self.plan_budget, bool) or int(self.plan_budget) != self.plan_budget
            or self.plan_budget < 1
        ):
            raise ValueError(f"plan_budget must be None or an int >= 1, got {self.plan_budget!r}")
        for name, lo in (("max_plan_calls", 1), ("max_candidates", 1), ("max_repeats", 1),
                        ("max_layout_entries", 1), ("escape_checks", 0),
                        ("max_clears", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or int(v) != v or v < lo:
                raise ValueError(f"{name} must be an int >= {lo}, got {v!r}")
        for name in ("solo_checks", "avoid_stranding"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        if not (math.isfinite(self.spot_clearance) and self.spot_clearance >= 0):
            raise ValueError(
                f"spot_clearance must be a float >= 0 (m), got {self.spot_clearance!r}")
        if not (0.0 < self.satisfied_tol_frac <= 1.0):
            raise ValueError(
                f"satisfied_tol_frac must be in (0, 1], got {self.satisfied_tol_frac!r}"
            )
        if not (math.isfinite(self.detour_penalty) and self.detour_penalty >= 0):
            raise ValueError(
                f"detour_penalty must be a float >= 0 (m), got {self.detour_penalty!r}")
        if not (math.isfinite(self.layout_tol) and self.layout_tol > 0):
            raise ValueError(f"layout_tol must be a float > 0 (m), got {self.layout_tol!r}")

