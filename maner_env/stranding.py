"""Stranded goals: the rule for "this move walls a goal off for good".

Policies never move an object that already lies on a target of its colour, so the placed
objects are the lasting part of the clutter: misplaced objects can still be cleared out of a
passage, placed ones are not. A goal is *stranded* when that lasting clutter cuts it off:

    On the planning grid of the static map and the *placed* objects only (objects matched to a
    same-coloured target within ``tolerance``, :func:`maner_env.matching.match_targets`), at
    the bare robot radius (as :func:`maner_env.certify.dead_end_objects`), a misplaced object
    is stranded when no robot's free component
    meets both its pick region and the place region of an open target of its colour; an open
    target is stranded when no robot's component meets both its place region and the pick
    region of a misplaced object of its colour. Regions are the env's
    (:func:`maner_env.rules.reach_region`).

A stranded goal can only be served again by taking a placed object off its target. The
classical baselines refuse a step whose moves would strand a goal that is not stranded now
(:func:`safe_moves` on their perceived scene), which is how a sort arc filled in the wrong
order stops walling one side of the arena off from the other.

This differs from :func:`maner_env.certify.dead_end_objects` (the harness's diagnosis of an
unsolved episode), which keeps every floor object and the robots on the grid: there an object
behind a misplaced object in a doorway is a dead end until the doorway is cleared, here it is
not stranded.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from maner_env.matching import match_targets
from maner_env.rules import planning_grid, reach_region
from maner_env.scene import Scene

__all__ = ["Stranded", "safe_moves", "stranded_goals"]


@dataclass(frozen=True)
class Stranded:
    """Stranded goals of one state (:func:`stranded_goals`).

    Attributes
    ----------
    objects : tuple of int
        Misplaced objects no robot can carry to an open target of their colour.
    targets : tuple of int
        Open targets no robot can bring a misplaced object of their colour to.
    """

    objects: tuple[int, ...]
    targets: tuple[int, ...]

    def __len__(self) -> int:
        return len(self.objects) + len(self.targets)

    def adds_to(self, before: Stranded) -> bool:
        """Whether this state strands a goal that ``before`` did not."""
        return bool(set(self.objects) - set(before.objects)
                    or set(self.targets) - set(before.targets))


def _moves_arg(scene: Scene, moves: Any) -> dict[int, tuple[int, np.ndarray]]:
    """Validate a ``{robot: (object, place_xy)}`` mapping against ``scene``."""
    if moves is None:
        return {}
    if not isinstance(moves, Mapping):
        raise ValueError(f"moves must be a mapping robot -> (object, (x, y)), got "
                         f"{type(moves).__name__}")
    n_r = len(scene.robot_poses)
    n_o = len(scene.object_positions)
    out: dict[int, tuple[int, np.ndarray]] = {}
    for r, mv in moves.items():
        try:
            o, xy = mv
            o = int(o)
            xy = np.asarray(xy, dtype=np.float64).reshape(2)
            r = int(r)
        except (TypeError, ValueError):
            raise ValueError(f"moves[{r!r}] must be (object index, (x, y)), got {mv!r}") from None
        if not 0 <= r < n_r:
            raise ValueError(f"moves: robot {r} out of range 0..{n_r - 1}")
        if not 0 <= o < n_o:
            raise ValueError(f"moves[{r}]: object {o} out of range 0..{n_o - 1}")
        if not np.isfinite(xy).all():
            raise ValueError(f"moves[{r}]: place point {xy.tolist()} is not finite")
        out[r] = (o, xy)
    return out


def stranded_goals(scene: Scene, tolerance: float,
                   moves: Mapping[int, tuple[int, Any]] | None = None) -> Stranded:
    """The stranded goals (module docstring) of ``scene``, or of the state ``moves`` lead to.

    Parameters
    ----------
    scene : Scene
        The current state (ground truth, or a policy's perceived scene).
    tolerance : float
        The env's ``success_tol`` (metres): which objects count as placed.
    moves : mapping, optional
        ``{robot: (object index, (x, y) place point)}``, predicted without stepping the env:
        each moved object at its place point, its robot at the free cell of the place
        point's reach region nearest to where it stands (where σ stops), the others where
        they are.

    Returns
    -------
    Stranded

    Raises
    ------
    ValueError
        ``tolerance`` not a finite float >= 0, or a move naming a robot or object that
        ``scene`` does not have, or a non-finite place point.
    """
    tol = float(tolerance)
    if not (np.isfinite(tol) and tol >= 0):
        raise ValueError(f"tolerance must be a finite float >= 0 (m), got {tolerance!r}")
    plan = _moves_arg(scene, moves)
    spec = scene.robot
    rad = float(spec.radius)
    pos = np.asarray(scene.object_positions, dtype=np.float64).reshape(-1, 2).copy()
    robots = np.asarray(scene.robot_poses, dtype=np.float64)[:, :2].copy()
    for o, xy in plan.values():
        pos[o] = xy
    o_col = np.asarray(scene.object_colors, dtype=np.int64)
    tgt = np.asarray(scene.target_positions, dtype=np.float64).reshape(-1, 2)
    t_col = np.asarray(scene.target_colors, dtype=np.int64)
    match = match_targets(pos, o_col, tgt, t_col, tolerance=tol)
    grid, _ = planning_grid(scene.occupancy, scene.cell_size, spec,
                            pos[match.object_target >= 0])
    comps = grid.components(rad)
    for r, (_o, xy) in plan.items():
        cells = np.argwhere(reach_region(grid, spec, xy, rad))
        if len(cells):
            pts = grid.cell_to_point(cells)
            robots[r] = pts[int(np.argmin(np.linalg.norm(pts - robots[r], axis=1)))]
    cs = grid.cell_size
    h, w = grid.shape
    robot_labels: set[int] = set()
    for x, y in robots:
        if not (np.isfinite(x) and np.isfinite(y)):
            continue
        r0 = min(max(int(y // cs), 0), h - 1)
        c0 = min(max(int(x // cs), 0), w - 1)
        win = comps[max(r0 - 2, 0):r0 + 3, max(c0 - 2, 0):c0 + 3]
        robot_labels |= set(np.unique(win[win > 0]).tolist())

    def labels(xy: np.ndarray) -> set[int]:
        return (set(np.unique(comps[reach_region(grid, spec, xy, rad)]).tolist()) - {0}
                ) & robot_labels

    mis = np.flatnonzero(match.object_target < 0)
    opn = np.flatnonzero(match.target_object < 0)
    o_lab = {int(o): labels(pos[o]) for o in mis}
    t_lab = {int(t): labels(tgt[t]) for t in opn}
    live_o: set[int] = set()
    live_t: set[int] = set()
    for o, lo in o_lab.items():
        if not lo:
            continue
        for t, lt in t_lab.items():
            if t_col[t] == o_col[o] and lo & lt:
                live_o.add(o)
                live_t.add(t)
    return Stranded(tuple(sorted(set(o_lab) - live_o)), tuple(sorted(set(t_lab) - live_t)))


def safe_moves(scene: Scene, tolerance: float, moves: Mapping[int, tuple[int, Any]],
               now: Stranded | None = None) -> dict[int, tuple[int, np.ndarray]]:
    """The moves of ``moves`` that together strand no goal that is not stranded now.

    All of them when their joint prediction (:func:`stranded_goals`) adds no stranded goal;
    otherwise, in robot order, each move that adds none alone, kept while the prediction of
    the growing subset adds none.

    Parameters
    ----------
    scene, tolerance, moves
        As in :func:`stranded_goals` (``moves`` required).
    now : Stranded, optional
        ``stranded_goals(scene, tolerance)`` when the caller already has it (a policy that
        asks about several move sets of one state computes it once).

    Returns
    -------
    dict
        ``{robot: (object, place)}``, a subset of ``moves`` (possibly empty).
    """
    plan = _moves_arg(scene, moves)
    if not plan:
        return {}
    if now is None:
        now = stranded_goals(scene, tolerance)
    if not stranded_goals(scene, tolerance, plan).adds_to(now):
        return plan
    if len(plan) == 1:  # its joint prediction is its prediction alone
        return {}
    keep: dict[int, tuple[int, np.ndarray]] = {}
    for r in sorted(plan):
        if stranded_goals(scene, tolerance, {r: plan[r]}).adds_to(now):
            continue
        trial = {**keep, r: plan[r]}
        if len(trial) == 1 or not stranded_goals(scene, tolerance, trial).adds_to(now):
            keep = trial
    return keep
