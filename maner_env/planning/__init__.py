"""Multi-agent path planning (the paper's σ): grids, distance maps, AA-SIPP(m).

Public API
----------
:class:`GridMap`
    Occupancy grid with cached per-radius machinery (inflation, CSR grid graph, components,
    distance maps, shortest-path ("A*") distances, region goals, line of sight).

Importing this package needs only numpy and scipy.
"""

from maner_env.planning.grid import GridMap

__all__ = ["GridMap"]
