"""The paper's own numbers (MANER, Gupta et al., section V), for reference rows in tables/plots.

Policy labels are this package's registry names. Values are transcribed from the paper's
Tables I-IV; the paper reports means only (no intervals), over 50 episodes per configuration.
"""

from __future__ import annotations

__all__ = ["PAPER_NAMES", "TABLE_I", "TABLE_II", "TABLE_III", "TABLE_IV"]

#: Display names the paper uses for our registry names.
PAPER_NAMES: dict[str, str] = {
    "random": "Classical (Random)",
    "greedy": "Classical (Greedy)",
    "maner": "MANER (Ours)",
    "maner-k1": "w/ Region Proposal (k = 1)",
    "maner-no-pick": "w/o Object Selection",
    "maner-no-place": "w/o Region Proposal",
}

#: Table I: SR (%) averaged over 2 and 3 agents, by number of objects.
TABLE_I: dict[str, dict[int, float]] = {
    "random": {8: 76.25, 12: 65.33, 16: 48.12},
    "greedy": {8: 77.63, 12: 66.41, 16: 53.06},
    "maner": {8: 81.25, 12: 76.33, 16: 75.93},
}

#: Table II: (DT m, CT s) by policy, number of objects, number of agents.
TABLE_II: dict[str, dict[tuple[int, int], tuple[float, float]]] = {
    # key: (n_objects, n_agents)
    "random": {(8, 2): (41.1, 144.7), (8, 3): (38.4, 97.7), (12, 2): (64.5, 218.4),
               (12, 3): (68.2, 166.5), (16, 2): (77.2, 265.8), (16, 3): (59.9, 144.7)},
    "greedy": {(8, 2): (35.2, 117.4), (8, 3): (32.1, 85.3), (12, 2): (51.0, 176.8),
               (12, 3): (59.6, 160.5), (16, 2): (65.1, 231.6), (16, 3): (50.4, 123.0)},
    "maner": {(8, 2): (24.6, 82.3), (8, 3): (24.4, 57.4), (12, 2): (36.6, 116.4),
              (12, 3): (37.5, 87.5), (16, 2): (48.1, 159.8), (16, 3): (39.0, 98.1)},
}

#: Table III: MANER with 4 agents: (SR %, DT m, CT s) by number of objects.
TABLE_III: dict[str, dict[tuple[int, int], tuple[float, float, float]]] = {
    "maner": {(8, 4): (82.5, 25.9, 52.6), (12, 4): (77.16, 37.4, 73.8),
              (16, 4): (73.5, 48.5, 107.6), (24, 4): (68.83, 65.2, 154.6)},
}

#: Table IV: ablations with 3 agents and 12 objects: (SR %, DT m, CT s).
TABLE_IV: dict[str, tuple[float, float, float]] = {
    "maner": (79.9, 35.2, 89.9),
    "maner-k1": (72.5, 40.12, 99.1),
    "maner-no-pick": (69.5, 38.4, 96.6),
    "maner-no-place": (28.87, 58.5, 168.1),
}
TABLE_IV_CONFIG: tuple[int, int] = (12, 3)  # (n_objects, n_agents)
