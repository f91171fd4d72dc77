"""The policy protocol every benchmarked policy implements.

A policy controls *all* robots of one environment (the paper's π is centralised): each macro-step
it receives the per-robot observations of :func:`maner_env.parallel_env` and returns one action
per robot in the env's action format (per robot: wait, or a pick point and a place point in
image pixels; see :mod:`maner_env.parallel`).

Life cycle, as driven by the benchmark harness (:mod:`maner_agents.bench.runner`)::

    policy = factory(**kwargs)                   # once per episode (fresh state, no leaks)
    policy.reset(infos, seed=episode_seed)       # the env's reset infos, keyed by agent
    if policy.requires_privileged_scene:         # oracles only
        policy.set_scene(env.unwrapped.scene)
    while episode running:
        if policy.requires_privileged_scene:
            policy.set_scene(env.unwrapped.scene)
        actions = policy.act(observations)       # timed: this is the inference time IT
        observations, ... = env.step(actions)
    policy.close()

Policies never receive ``env.unwrapped.scene`` (the privileged ground truth) unless they declare
``requires_privileged_scene = True``; such policies are oracles and are labelled as such in
``maner list``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, Protocol, runtime_checkable

__all__ = ["BasePolicy", "Policy", "PrivilegedPolicy", "is_privileged"]


@runtime_checkable
class Policy(Protocol):
    """Structural type of a benchmarkable policy.

    Attributes
    ----------
    name : str
        Human-readable name (used in logs; the benchmark labels results with the registry name).
    requires_privileged_scene : bool
        ``True`` only for oracles that read the ground-truth :class:`~maner_env.scene.Scene`.
        Non-oracle policies may omit the attribute (treated as ``False``).
    """

    name: str

    def reset(self, infos: dict[str, dict[str, Any]], seed: int | None = None) -> None:
        """Start a new episode.

        Parameters
        ----------
        infos : dict
            The env's reset infos keyed by agent name (camera calibration, agent index, robot
            spec, env config; see :mod:`maner_env.parallel`).
        seed : int or None
            Episode seed; a stochastic policy derives its ``np.random.Generator`` from it so
            that episodes reproduce.
        """
        ...

    def act(self, observations: dict[str, Any]) -> dict[str, Any]:
        """Return one action per agent (all agents in ``observations``)."""
        ...


@runtime_checkable
class PrivilegedPolicy(Policy, Protocol):
    """A policy that is handed the ground-truth scene (an oracle)."""

    requires_privileged_scene: bool

    def set_scene(self, scene: Any) -> None:
        """Receive the current ground-truth :class:`~maner_env.scene.Scene` (read-only)."""
        ...


class BasePolicy(ABC):
    """Convenience base class implementing the optional parts of :class:`Policy`.

    Subclasses implement :meth:`act` and usually :meth:`reset` (call ``super().reset`` to keep
    :attr:`infos` and :attr:`seed`).

    Attributes
    ----------
    name : str
        Defaults to the class name.
    requires_privileged_scene : bool
        ``False``; oracles set it to ``True`` and implement :meth:`set_scene`.
    """

    name: str = ""
    requires_privileged_scene: bool = False

    def __init__(self) -> None:
        if not self.name:
            self.name = type(self).__name__
        self.infos: dict[str, dict[str, Any]] = {}
        self.seed: int | None = None

    def reset(self, infos: dict[str, dict[str, Any]], seed: int | None = None) -> None:
        """Store the reset infos and the seed (see :meth:`Policy.reset`)."""
        self.infos = dict(infos)
        self.seed = seed

    @abstractmethod
    def act(self, observations: dict[str, Any]) -> dict[str, Any]:
        """Return one action per agent (see :meth:`Policy.act`)."""

    def set_scene(self, scene: Any) -> None:
        """Receive the ground-truth scene; only called when ``requires_privileged_scene``."""
        raise NotImplementedError(
            f"{type(self).__name__} sets requires_privileged_scene but does not implement set_scene"
        )

    def close(self) -> None:  # noqa: B027 - optional hook, deliberately a no-op
        """Release resources (default: nothing)."""


def is_privileged(policy: object) -> bool:
    """Whether the harness must hand ``policy`` the ground-truth scene."""
    return bool(getattr(policy, "requires_privileged_scene", False))
