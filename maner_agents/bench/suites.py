"""Benchmark suites: which policies run on which env configurations, how many seeded episodes.

A :class:`Suite` is a frozen description; :meth:`Suite.configs` expands the cross product of
``agents`` x ``objects`` into env configurations (keyword dicts for
:func:`maner_env.parallel_env`) and :func:`episode_seed` derives the seed of episode ``i`` of a
configuration from the base seed and the configuration only — never from the policy — so every
policy meets the same scenes and comparisons are paired.

Built-in suites (paper section V):

``quick``
    The README's main job: MANER vs the classical baselines on a few small seeded episodes
    (about a minute on 2 cores). Indicative only: 3 episodes per configuration do not separate
    the policies at 95 % confidence (``tables.md`` and the console say which pairs they do not).
``standard``
    The quick configurations with 20 episodes each: enough to separate the policies on SR or DT
    (paired 95 % intervals, :mod:`maner_agents.bench.separation`). Its 120 s cap is on the CPU
    time of ``policy.act`` (``time_limit_clock="cpu"``), so that a loaded machine does not turn
    slow episodes into ``time_limit`` failures.
``table1-2``
    Tables I and II: 2 and 3 robots x 8, 12, 16 objects, 50 episodes each, mixed tasks.
``table3``
    Table III: 4 robots x 8, 12, 16, 24 objects (generalisation), MANER.
``ablation``
    Table IV: 3 robots x 12 objects, MANER and its ablations.

``quick``, ``standard``, ``table1-2``, ``table3`` and ``ablation`` run on certified scenes
(``certified=True``, :mod:`maner_env.certify`): every episode comes with a witness that solves
it, so every failure is the policy's. ``--env certified=False`` reproduces the paper's
uncertified setting (and the seeds and scenes of earlier releases, see :meth:`Suite.configs`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from maner_agents.literals import parse_assignment

__all__ = ["SUITES", "Suite", "config_key", "episode_seed", "get_suite", "list_suites"]

#: Paper's cap on a policy's planning (inference) time per episode, seconds (section V).
PAPER_TIME_LIMIT_S = 120.0


def config_key(config: Mapping[str, Any]) -> str:
    """Canonical string of an env configuration (sorted-key compact JSON)."""
    return json.dumps(dict(config), sort_keys=True, separators=(",", ":"), default=_json_default)


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    raise TypeError(f"env config value {value!r} of type {type(value).__name__} is not JSON-safe")


def episode_seed(base_seed: int, config: Mapping[str, Any], index: int) -> int:
    """Seed of episode ``index`` of ``config`` (a non-negative int below 2**31).

    Derived with :class:`numpy.random.SeedSequence` from ``base_seed``, a SHA-256 digest of
    :func:`config_key` and ``index``: stable across processes, machines and Python versions,
    and independent of the policy.
    """
    if int(base_seed) != base_seed or base_seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {base_seed!r}")
    if int(index) != index or index < 0:
        raise ValueError(f"episode index must be a non-negative int, got {index!r}")
    digest = hashlib.sha256(config_key(config).encode()).digest()
    words = [int.from_bytes(digest[i:i + 4], "little") for i in range(0, 16, 4)]
    ss = np.random.SeedSequence([int(base_seed), *words, int(index)])
    return int(ss.generate_state(1, dtype=np.uint32)[0] >> 1)


@dataclass(frozen=True)
class Suite:
    """A benchmark suite.

    Attributes
    ----------
    name : str
        Suite name (``maner bench --suite NAME``).
    description : str
        One line for ``maner list``.
    policies : tuple of str
        Policy tokens (registry names or import strings; see :func:`maner_agents.registry.resolve`).
    agents : tuple of int
        Numbers of robots; the suite runs the cross product with ``objects``.
    objects : tuple of int
        Numbers of objects.
    episodes : int
        Seeded episodes per configuration (the same seeds for every policy).
    seed : int
        Base seed.
    env : tuple of (str, value)
        Extra env config keywords applied to every configuration (e.g. ``("task", "mixed")``).
    time_limit_s : float
        Cap on a policy's cumulative inference time per episode (paper: 120 s).
    time_limit_clock : {"wall", "cpu"}
        Clock of ``time_limit_s``: wall time (default) or process CPU time of ``policy.act``
        (the paper's "1 CPU" budget; robust to a loaded machine).
    tables : tuple of str
        Paper tables this suite reproduces (``"I"``, ``"II"``, ``"III"``, ``"IV"``).
    reference : str or None
        Policy the paired ratios are computed against (default: ``maner`` if present, else the
        first policy).
    """

    name: str
    description: str = ""
    policies: tuple[str, ...] = ("maner", "greedy", "random")
    agents: tuple[int, ...] = (2,)
    objects: tuple[int, ...] = (8,)
    episodes: int = 10
    seed: int = 0
    env: tuple[tuple[str, Any], ...] = field(default=(("task", "mixed"),))
    time_limit_s: float = PAPER_TIME_LIMIT_S
    time_limit_clock: str = "wall"
    tables: tuple[str, ...] = ()
    reference: str | None = None

    def __post_init__(self) -> None:
        if not self.policies:
            raise ValueError("policies must name at least one policy")
        if len(set(self.policies)) != len(self.policies):
            raise ValueError(f"policies must be distinct, got {list(self.policies)}")
        for label, values in (("agents", self.agents), ("objects", self.objects)):
            if not values or any(int(v) != v or v < 1 for v in values):
                raise ValueError(f"{label} must be a non-empty tuple of ints >= 1, got {values!r}")
        if int(self.episodes) != self.episodes or self.episodes < 1:
            raise ValueError(f"episodes must be an int >= 1, got {self.episodes!r}")
        if int(self.seed) != self.seed or self.seed < 0:
            raise ValueError(f"seed must be an int >= 0, got {self.seed!r}")
        if not (self.time_limit_s > 0):
            raise ValueError(f"time_limit_s must be > 0, got {self.time_limit_s!r}")
        for key, _ in self.env:
            if key in ("n_agents", "n_objects"):
                raise ValueError(f"env must not set {key!r}; use agents/objects instead")
        if self.time_limit_clock not in ("wall", "cpu"):
            raise ValueError(f"time_limit_clock must be 'wall' or 'cpu', got "
                             f"{self.time_limit_clock!r}")
        bad = set(self.tables) - {"I", "II", "III", "IV"}
        if bad:
            raise ValueError(f"tables must be among I, II, III, IV, got {sorted(bad)}")

    @property
    def env_dict(self) -> dict[str, Any]:
        """The extra env keywords as a dict."""
        return dict(self.env)

    @property
    def reference_policy(self) -> str:
        """The reference policy label for paired ratios."""
        if self.reference is not None:
            return self.reference
        return "maner" if "maner" in self.policies else self.policies[0]

    def configs(self) -> list[dict[str, Any]]:
        """Env configurations: ``agents`` x ``objects`` (agents-major), extra keywords merged.

        ``certified=False`` is left out of the configuration (it is the env's default), so an
        uncertified run keeps the configuration keys, hence the seeds and scenes, of the
        releases before certified scenes.
        """
        extra = {k: v for k, v in self.env_dict.items() if not (k == "certified" and v is False)}
        return [{"n_agents": int(a), "n_objects": int(o), **extra}
                for a in self.agents for o in self.objects]

    def seeds(self, config: Mapping[str, Any]) -> list[int]:
        """Episode seeds of one configuration (the same for every policy)."""
        return [episode_seed(self.seed, config, i) for i in range(self.episodes)]

    def n_episodes(self) -> int:
        """Total episodes of the suite (policies x configs x episodes)."""
        return len(self.policies) * len(self.agents) * len(self.objects) * self.episodes

    def override(self, **changes: Any) -> Suite:
        """A copy with the non-``None`` ``changes`` applied; ``env`` entries are merged."""
        changes = {k: v for k, v in changes.items() if v is not None}
        if "env" in changes:
            merged = {**self.env_dict, **dict(changes["env"])}
            changes["env"] = tuple(sorted(merged.items()))
        for key in ("policies", "agents", "objects", "tables"):
            if key in changes:
                changes[key] = tuple(changes[key])
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe form (part of ``run.json``)."""
        return {
            "name": self.name,
            "policies": list(self.policies),
            "agents": list(self.agents),
            "objects": list(self.objects),
            "episodes": self.episodes,
            "seed": self.seed,
            "env": self.env_dict,
            "time_limit_s": self.time_limit_s,
            "time_limit_clock": self.time_limit_clock,
            "tables": list(self.tables),
            "reference": self.reference_policy,
        }


SUITES: Mapping[str, Suite] = {
    s.name: s
    for s in (
        Suite(
            "quick",
            "MANER vs Classical (Greedy/Random): 2 and 3 robots x 8 objects, 3 episodes each "
            "(indicative only: too few to separate the policies; see 'standard')",
            policies=("maner", "greedy", "random"), agents=(2, 3), objects=(8,), episodes=3,
            env=(("task", "mixed"), ("certified", True)), tables=("I", "II"),
        ),
        Suite(
            "standard",
            "MANER vs Classical (Greedy/Random): 2 and 3 robots x 8 objects, 20 episodes each "
            "(separates the policies at 95 % confidence on SR or DT; CPU-clock time limit)",
            policies=("maner", "greedy", "random"), agents=(2, 3), objects=(8,), episodes=20,
            time_limit_clock="cpu", env=(("task", "mixed"), ("certified", True)),
            tables=("I", "II"),
        ),
        Suite(
            "table1-2",
            "paper Tables I-II: 2, 3 robots x 8, 12, 16 objects x 50 episodes, mixed tasks",
            policies=("random", "greedy", "maner"), agents=(2, 3), objects=(8, 12, 16),
            episodes=50, env=(("task", "mixed"), ("certified", True)), tables=("I", "II"),
        ),
        Suite(
            "table3",
            "paper Table III: 4 robots x 8, 12, 16, 24 objects x 50 episodes (generalisation)",
            policies=("maner",), agents=(4,), objects=(8, 12, 16, 24), episodes=50,
            env=(("task", "mixed"), ("certified", True)), tables=("III",),
        ),
        Suite(
            "ablation",
            "paper Table IV: 3 robots x 12 objects x 50 episodes, MANER ablations",
            policies=("maner", "maner-k1", "maner-no-pick", "maner-no-place"), agents=(3,),
            objects=(12,), episodes=50, env=(("task", "mixed"), ("certified", True)),
            tables=("IV",),
        ),
    )
}


def get_suite(name: str) -> Suite:
    """The built-in suite ``name``.

    Raises
    ------
    ValueError
        Unknown name (the message lists the suites).
    """
    try:
        return SUITES[name]
    except KeyError:
        raise ValueError(f"unknown suite {name!r}; choose one of {', '.join(SUITES)}") from None


def list_suites() -> list[str]:
    """Names of the built-in suites."""
    return list(SUITES)


def parse_env_overrides(items: Iterable[str]) -> dict[str, Any]:
    """Parse ``KEY=VALUE`` strings; values are JSON-ish literals.

    ``6.0`` -> float, ``3`` -> int, ``true``/``True`` -> bool, ``[4.5,5.5]`` or ``(4.5, 5.5)``
    -> list, ``null``/``None`` -> None, anything else -> the bare string (``task=sort``).

    Raises
    ------
    ValueError
        An item without ``=`` or with an empty key.
    """
    out: dict[str, Any] = {}
    for item in items:
        kv = parse_assignment(item)
        if kv is None:
            raise ValueError(f"--env expects KEY=VALUE, got {item!r}")
        key, value = kv
        if not key.isidentifier():
            raise ValueError(f"--env key must be an identifier, got {key!r}")
        out[key] = value
    return out
