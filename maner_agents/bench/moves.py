"""The env's move accounting in episode records (issue 12: what each pick-place achieved).

The env counts, per robot, how its pick-place attempts ended (module docstring of
:mod:`maner_env.parallel`, "Move accounting"). :func:`read_moves` puts them into the record as
team totals:

``moves_to_target``, ``moves_elsewhere``, ``moves_failed``
    Attempts whose object ended matched to a target of its colour / picked and put down but on
    no target (parking, relocation) / that moved nothing (no pick or no placement); together
    they are every pick-place attempt of the episode (:func:`move_attempts`).
``moves_off_target``, ``moves_retarget``
    The part of ``moves_elsewhere`` that took an object off a target it satisfied, and the part
    of ``moves_to_target`` whose object already satisfied a target (moved from one target to
    another, or back onto its own: no progress).
``action_status_counts``
    ``{status: robot-steps}`` over every action status of the env (summing to
    ``steps * n_agents``).
``moves_by_robot``
    One ``{moves_to_target, moves_elsewhere, moves_failed, moves_off_target, moves_retarget}``
    per robot (its own ``infos[agent]``), in agent order.

They come from the episode-end ``infos`` (``team_*`` keys). An episode that ended before the
env did (time limit, policy error, invalid action) gets the counts so far from
``env.unwrapped.move_counts``. Records of envs without the accounting, and records written
before it existed, lack these fields (readers treat them as missing, never as zero).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from maner_agents.bench.results import plain_values

__all__ = ["MOVE_FIELDS", "ROBOT_MOVE_FIELDS", "move_attempts", "read_moves"]

#: Per-robot move counts of the env (``infos[agent]`` keys; ``moves_by_robot`` entries).
ROBOT_MOVE_FIELDS: tuple[str, ...] = (
    "moves_to_target", "moves_elsewhere", "moves_failed", "moves_off_target", "moves_retarget",
)

#: Record fields of the env's move accounting: team totals (episode-end info ``team_<field>``).
MOVE_FIELDS: tuple[str, ...] = ROBOT_MOVE_FIELDS + ("action_status_counts",)


def move_attempts(record: Mapping[str, Any]) -> int | None:
    """Pick-place attempts of one record (to target + elsewhere + failed), ``None`` when the
    record lacks a count (e.g. written before the env's move accounting existed)."""
    values = [record.get(k) for k in ("moves_to_target", "moves_elsewhere", "moves_failed")]
    if any(isinstance(v, bool) or not isinstance(v, int | float) for v in values):
        return None
    return int(sum(values))


def read_moves(env: Any, last_infos: Mapping[str, Any] | None, record: dict[str, Any]) -> None:
    """Copy the env's move accounting into ``record`` (module docstring): from the episode-end
    infos, else live from ``env.unwrapped.move_counts``; nothing for an env without it. Never
    raises: a failure is noted as ``moves_error``."""
    infos = last_infos if isinstance(last_infos, Mapping) else {}
    agents = list(getattr(env, "possible_agents", None) or infos)
    per_agent = [infos.get(a) for a in agents]
    try:
        if per_agent and all(isinstance(i, Mapping) and "team_moves_to_target" in i
                             for i in per_agent):
            team = {k: per_agent[0][f"team_{k}"] for k in MOVE_FIELDS
                    if f"team_{k}" in per_agent[0]}
            robots = [{k: i[k] for k in ROBOT_MOVE_FIELDS if k in i} for i in per_agent]
        else:
            counts = getattr(getattr(env, "unwrapped", env), "move_counts", None)
            if not callable(counts):
                return
            team = {k: v for k, v in counts().items() if k in MOVE_FIELDS}
            robots = []
            for r in range(len(agents)):
                mine = counts(r)
                robots.append({k: mine[k] for k in ROBOT_MOVE_FIELDS if k in mine})
    except Exception as exc:  # informative only; never fail the episode
        text = f"{type(exc).__name__}: {exc}"
        record["moves_error"] = text[:500]
        return
    record.update({k: plain_values(v) for k, v in team.items()})
    record["moves_by_robot"] = plain_values(robots)
