"""Multi-agent path planning (the paper's σ): grids, distance maps, AA-SIPP(m).

Public API
----------
:class:`GridMap`
    Occupancy grid with cached per-radius machinery (inflation, CSR grid graph, components,
    distance maps, shortest-path ("A*") distances, region goals, line of sight).
:func:`plan` -> :class:`PlanResult`
    AA-SIPP(m): prioritized any-angle safe-interval planning of disc robots through goal
    sequences (points or regions) with dwell times, under a wall-clock and/or a deterministic
    expansion budget.
:func:`prepare`
    Build a map's per-radius planning caches once (per episode), outside any time limit.
:func:`validate_paths`
    Independent sampling-based checker of timed paths (collisions, obstacles, speed, goals,
    dwell).
:func:`read_movingai_map`, :func:`read_movingai_scen`, :func:`write_movingai_map`
    MovingAI benchmark files.

Importing this package needs only numpy and scipy.
"""

from maner_env.planning.grid import GridMap
from maner_env.planning.movingai import read_movingai_map, read_movingai_scen, write_movingai_map
from maner_env.planning.prioritized import ORDERINGS, PlanResult, plan
from maner_env.planning.sipp import prepare
from maner_env.planning.validate import validate_paths

__all__ = [
    "ORDERINGS",
    "GridMap",
    "PlanResult",
    "plan",
    "prepare",
    "read_movingai_map",
    "read_movingai_scen",
    "validate_paths",
    "write_movingai_map",
]
