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
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _version

from maner_agents.policy import BasePolicy, Policy, PrivilegedPolicy
from maner_agents.registry import PolicyError, PolicySpec, list_policies, make, register

try:
    __version__ = _version("maner-gym")
except PackageNotFoundError:  # running from a source checkout that is not installed
    __version__ = "0.1.0"

__all__ = [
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
