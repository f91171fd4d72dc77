"""The agent side of MANER gym: policy protocol and registry, perception, MANER, the benchmark.

Importing this package is light (no torch, no baselines): policies are named by import strings
and loaded on first use.

>>> import maner_agents
>>> "maner" in maner_agents.list_policies()
True

Public API
----------
:class:`Policy`, :class:`BasePolicy`
    The protocol every benchmarked policy implements (:mod:`maner_agents.policy`).
:func:`register`, :func:`make`, :func:`list_policies`
    The policy registry (:mod:`maner_agents.registry`).
:mod:`maner_agents.bench`
    The benchmark harness behind ``maner bench`` (suites, runner, results, tables, plots).

Importing the package registers the decision-level RL view ``"maner_agents/RearrangeManer-v0"``
with ``gymnasium.register`` (:mod:`maner_agents.rl.decision_env`: per robot, one of MANER's
Algorithm 1 candidates; candidate 0 is Algorithm 1's own choice). The env module (torch, the
networks) is imported only when the env is made.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _version

from maner_agents.policy import BasePolicy, Policy, PrivilegedPolicy
from maner_agents.registry import PolicyError, PolicySpec, list_policies, make, register

#: Gymnasium id of the decision-level view (:mod:`maner_agents.rl.decision_env`).
DECISION_ENV_ID = "maner_agents/RearrangeManer-v0"


def _register() -> None:
    import gymnasium
    from gymnasium.envs.registration import WrapperSpec

    if DECISION_ENV_ID not in gymnasium.registry:
        # Outermost wrapper forwarding action_masks() (maner_env.central.ActionMasksForwarded).
        masks = WrapperSpec("ActionMasksForwarded", "maner_env.central:ActionMasksForwarded", {})
        gymnasium.register(DECISION_ENV_ID,
                           entry_point="maner_agents.rl.decision_env:RearrangeManerEnv",
                           additional_wrappers=(masks,))


_register()

try:
    __version__ = _version("maner-gym")
except PackageNotFoundError:  # running from a source checkout that is not installed
    __version__ = "0.1.0"

__all__ = [
    "DECISION_ENV_ID",
    "BasePolicy",
    "Policy",
    "PolicyError",
    "PolicySpec",
    "PrivilegedPolicy",
    "__version__",
    "list_policies",
    "make",
    "register",
]
