"""The paper's classical baselines (section V-A), working from observations only.

:class:`~baselines.random_classical.RandomClassical` (registry name ``random``)
    Classical (Random): a multi-agent variant of Krontiris & Bekris — random object per robot,
    closest unoccupied target, obstructors relocated to randomly sampled free regions.
:class:`~baselines.greedy_classical.GreedyClassical` (registry name ``greedy``)
    Classical (Greedy): Hungarian matching on shortest-path distances, Hungarian robot
    assignment, obstructors relocated to the closest free regions.

Both share the classical core, one module per part:

:mod:`baselines.config`
    :class:`~baselines.config.BaselineConfig`, the shared keywords.
:mod:`baselines.grids`
    Perceived static occupancy, the env's planning grid, static-map routes.
:mod:`baselines.world`
    World state: the episode context, the perceived scene of a step and its assessment, tasks.
:mod:`baselines.feasibility`
    σ checks of a step's tasks (planned jointly, the way the env plans them).
:mod:`baselines.clearing`
    Clearing and relocation: obstructors of a route, relocation spots, wall-off test.
:mod:`baselines.policy`
    :class:`~baselines.policy.ClassicalPolicy`, the macro-step skeleton both subclass.

Configured by :class:`~baselines.config.BaselineConfig` keywords::

    from maner_agents import make
    policy = make("greedy", plan_budget=20000)
"""

from baselines.config import BaselineConfig
from baselines.greedy_classical import GreedyClassical
from baselines.policy import ClassicalPolicy
from baselines.random_classical import RandomClassical

__all__ = ["BaselineConfig", "ClassicalPolicy", "GreedyClassical", "RandomClassical"]
