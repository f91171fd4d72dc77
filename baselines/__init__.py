"""The paper's classical baselines (section V-A), working from observations only.

:class:`~baselines.random_classical.RandomClassical` (registry name ``random``)
    Classical (Random): a multi-agent variant of Krontiris & Bekris — random object per robot,
    closest unoccupied target, obstructors relocated to randomly sampled free regions.
:class:`~baselines.greedy_classical.GreedyClassical` (registry name ``greedy``)
    Classical (Greedy): Hungarian matching on shortest-path distances, Hungarian robot
    assignment, obstructors relocated to the closest free regions.

Both share :mod:`baselines.common` (perception, the env's planning grid, σ feasibility checks,
obstruction detection, relocation spots) and are configured by
:class:`~baselines.common.BaselineConfig` keywords::

    from maner_agents import make
    policy = make("greedy", plan_budget=20000)
"""

from baselines.common import BaselineConfig, ClassicalPolicy
from baselines.greedy_classical import GreedyClassical
from baselines.random_classical import RandomClassical

__all__ = ["BaselineConfig", "ClassicalPolicy", "GreedyClassical", "RandomClassical"]
