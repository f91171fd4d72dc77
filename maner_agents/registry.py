"""Policy registry: names -> import strings, so that ``import maner_agents`` stays light.

Entries are *import strings* ``"module.path:factory"``; nothing is imported until a policy is
made. ``factory(**kwargs)`` must return an object implementing :class:`~maner_agents.policy.Policy`
(a class or a function both work).

>>> from maner_agents import register, make, list_policies
>>> register("my-policy", "mypkg.policies:NearestFirst", horizon=3)   # doctest: +SKIP
>>> policy = make("my-policy", horizon=5)                              # doctest: +SKIP

Built-in names
--------------
``random``, ``greedy``
    The paper's Classical (Random) and Classical (Greedy) baselines (:mod:`baselines`).
``maner``, ``maner-k1``, ``maner-no-pick``, ``maner-no-place``
    MANER and its Table IV ablations (:mod:`maner_agents.maner.policy`, ``variant=`` keyword).
``maner-oracle``
    PRIVILEGED: MANER's pipeline driven by ground-truth labels instead of networks.
``maner-oracle-pick``, ``maner-oracle-place``
    PRIVILEGED diagnostics: labels for Φ_pick only, or for Φ_feas / Φ_qual only (the networks
    do the other stage), to split the gap between ``maner`` and ``maner-oracle``.
``oracle``
    PRIVILEGED scripted oracle reading the ground-truth scene (:mod:`maner_agents.oracle`).
``wait``
    Always waits (a null policy; useful to check the harness).
``witness``
    PRIVILEGED: replays the witness of a certified scene (``certified=True``,
    :mod:`maner_agents.witness`): 100 % solved, an upper reference for DT.

Command-line tokens (:func:`resolve`)
-------------------------------------
``NAME``                 a registered name;
``module.path:attr``     an ad-hoc factory, labelled ``attr``;
``LABEL=module.path:attr`` the same with an explicit label;
``sb3:PATH.zip``         a stable-baselines3 model through the RL adapter
                         (:data:`SB3_ENTRY_POINT`), labelled ``sb3:<file stem>``;
``NAME[key=value,...]``  any of the above with keyword arguments for its factory (values
                         parsed like ``--env`` values, else strings), e.g.
                         ``mine=maner[weights=runs/cpu]`` (retrained weights) or
                         ``maner[alpha=0.7]``; labelled ``NAME_<hash>`` unless given a label.

Third-party packages can also publish policies through the ``maner_agents.policies`` entry-point
group (``name = "module:factory"``); explicit :func:`register` calls take precedence.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.metadata
import json
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "SB3_ENTRY_POINT",
    "PolicyError",
    "PolicyRegistry",
    "PolicySpec",
    "list_policies",
    "load_factory",
    "make",
    "register",
    "resolve",
    "spec",
]

#: Factory of the stable-baselines3 adapter used for ``sb3:PATH.zip`` tokens (``path=`` keyword).
SB3_ENTRY_POINT = "maner_agents.rl.sb3_policy:SB3Policy"

#: Entry-point group scanned for third-party policies.
ENTRY_POINT_GROUP = "maner_agents.policies"

_ENTRY_RE = re.compile(r"^[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*:[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*$")
_NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-:]*$")


class PolicyError(ValueError):
    """A policy name, import string or factory that cannot be used (the message says why)."""


def _freeze_kwargs(kwargs: Mapping[str, Any]) -> tuple[tuple[str, Any], ...]:
    try:
        json.dumps(dict(kwargs), sort_keys=True)
    except TypeError as exc:
        raise PolicyError(
            f"policy keyword arguments must be JSON-serialisable (they are stored in run.json and "
            f"sent to worker processes): {exc}"
        ) from None
    return tuple(sorted(kwargs.items()))


@dataclass(frozen=True)
class PolicySpec:
    """Everything needed to build a policy in any process.

    Attributes
    ----------
    name : str
        Registry name / result label.
    entry_point : str
        ``"module.path:attr"`` of the factory.
    kwargs : tuple of (str, value)
        Default keyword arguments (JSON-serialisable), sorted by key.
    description : str
        One line for ``maner list``.
    """

    name: str
    entry_point: str
    kwargs: tuple[tuple[str, Any], ...] = field(default=())
    description: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME_RE.match(self.name):
            raise PolicyError(
                f"policy name must be a non-empty string of letters, digits and '_-.:', "
                f"got {self.name!r}"
            )
        if not isinstance(self.entry_point, str) or not _ENTRY_RE.match(self.entry_point):
            raise PolicyError(
                f"policy {self.name!r}: entry point must look like 'package.module:factory', "
                f"got {self.entry_point!r}"
            )

    @property
    def kwargs_dict(self) -> dict[str, Any]:
        """The default keyword arguments as a dict."""
        return dict(self.kwargs)

    def with_kwargs(self, **kwargs: Any) -> PolicySpec:
        """A copy with ``kwargs`` merged over the defaults."""
        merged = {**self.kwargs_dict, **kwargs}
        return PolicySpec(self.name, self.entry_point, _freeze_kwargs(merged), self.description)

    def load(self) -> Any:
        """Import and return the factory (raises :class:`PolicyError` naming the import string)."""
        return load_factory(self.entry_point, self.name)

    def make(self, **kwargs: Any) -> Any:
        """Build the policy: ``factory(**{**defaults, **kwargs})``."""
        factory = self.load()
        merged = {**self.kwargs_dict, **kwargs}
        try:
            return factory(**merged)
        except TypeError as exc:
            raise PolicyError(
                f"policy {self.name!r} ({self.entry_point}) rejected its keyword arguments "
                f"{sorted(merged)}: {exc}"
            ) from exc

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe form (stored in ``run.json`` and in each episode record)."""
        return {"name": self.name, "entry_point": self.entry_point, "kwargs": self.kwargs_dict}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> PolicySpec:
        """Inverse of :meth:`to_dict`."""
        return cls(str(d["name"]), str(d["entry_point"]), _freeze_kwargs(d.get("kwargs", {})),
                   str(d.get("description", "")))


def load_factory(entry_point: str, name: str | None = None) -> Any:
    """Import ``"module.path:attr"`` and return the attribute.

    Raises
    ------
    PolicyError
        If the module cannot be imported or lacks the attribute; the message names the policy
        and the import string (and the underlying exception).
    """
    label = f"policy {name!r}" if name else "policy"
    if ":" not in entry_point:
        raise PolicyError(f"{label}: import string {entry_point!r} must be 'module.path:factory'")
    module_name, _, attr_path = entry_point.partition(":")
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as exc:
        raise PolicyError(
            f"{label} cannot be imported from {entry_point!r}: {type(exc).__name__}: {exc}"
        ) from exc
    except Exception as exc:  # an import-time bug in the policy's own module
        raise PolicyError(
            f"{label}: importing {module_name!r} (for {entry_point!r}) raised "
            f"{type(exc).__name__}: {exc}"
        ) from exc
    for part in attr_path.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise PolicyError(
                f"{label}: module {module_name!r} has no attribute {attr_path!r} "
                f"(import string {entry_point!r})"
            ) from None
    if not callable(obj):
        raise PolicyError(f"{label}: {entry_point!r} is not callable")
    return obj


class PolicyRegistry:
    """A name -> :class:`PolicySpec` table.

    The package keeps one default instance behind :func:`register`, :func:`make`,
    :func:`spec`, :func:`list_policies` and :func:`resolve` (like Gymnasium's env registry);
    tests and embedders can build their own.
    """

    def __init__(self, specs: Mapping[str, PolicySpec] | None = None) -> None:
        self._specs: dict[str, PolicySpec] = dict(specs or {})
        self._entry_points_loaded = False

    def register(self, name: str, entry_point: str, *, description: str = "",
                 overwrite: bool = False, **default_kwargs: Any) -> PolicySpec:
        """Register ``name`` -> ``entry_point`` with default keyword arguments.

        Raises
        ------
        PolicyError
            If ``name`` is taken (and ``overwrite`` is False) or the strings are malformed.
        """
        new = PolicySpec(name, entry_point, _freeze_kwargs(default_kwargs), description)
        self._load_entry_points()
        old = self._specs.get(name)
        if old is not None and not overwrite and old != new:
            raise PolicyError(
                f"policy {name!r} is already registered as {old.entry_point!r}; "
                f"pass overwrite=True to replace it"
            )
        self._specs[name] = new
        return new

    def _load_entry_points(self) -> None:
        if self._entry_points_loaded:
            return
        self._entry_points_loaded = True
        try:
            eps = importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)
        except Exception:  # broken metadata must not break the registry
            return
        for ep in eps:
            if ep.name not in self._specs:
                try:
                    self._specs[ep.name] = PolicySpec(ep.name, ep.value, (), "entry point")
                except PolicyError:
                    continue

    def spec(self, name: str) -> PolicySpec:
        """The :class:`PolicySpec` registered as ``name``.

        Raises
        ------
        PolicyError
            Unknown name (the message lists the registered names).
        """
        self._load_entry_points()
        try:
            return self._specs[name]
        except KeyError:
            known = ", ".join(sorted(self._specs))
            raise PolicyError(
                f"unknown policy {name!r}; registered policies: {known}. Use 'module.path:factory' "
                f"for an unregistered policy"
            ) from None

    def make(self, name: str, **kwargs: Any) -> Any:
        """Build the policy registered as ``name`` with ``kwargs`` over its defaults."""
        return self.spec(name).make(**kwargs)

    def list(self) -> list[PolicySpec]:
        """All registered specs, sorted by name."""
        self._load_entry_points()
        return [self._specs[k] for k in sorted(self._specs)]

    def resolve(self, token: str) -> PolicySpec:
        """Turn a command-line policy token into a :class:`PolicySpec` (see module docstring)."""
        if not isinstance(token, str) or not token.strip():
            raise PolicyError(f"policy token must be a non-empty string, got {token!r}")
        token = token.strip()
        label: str | None = None
        head = token.split("[", 1)[0]
        if "=" in head:
            label, _, token = token.partition("=")
            label = label.strip()
            token = token.strip()
        if token.endswith("]") and "[" in token:
            base, _, args = token[:-1].partition("[")
            kwargs = _parse_kwargs(args, token)
            spec = self.resolve(base)
            if label is None:
                digest = hashlib.sha1(json.dumps(kwargs, sort_keys=True).encode()).hexdigest()
                label = f"{spec.name}_{digest[:6]}"
            return PolicySpec(label, spec.entry_point,
                              _freeze_kwargs({**spec.kwargs_dict, **kwargs}), spec.description)
        if token.startswith("sb3:"):
            path = token[len("sb3:"):]
            if not path.endswith(".zip"):
                raise PolicyError(f"sb3 policy path must end with .zip, got {path!r}")
            label = label or f"sb3:{Path(path).stem}"
            return PolicySpec(label, SB3_ENTRY_POINT, _freeze_kwargs({"path": path}),
                              "stable-baselines3 model")
        if ":" in token and _ENTRY_RE.match(token):
            label = label or token.rsplit(":", 1)[1].rsplit(".", 1)[-1]
            return PolicySpec(label, token, (), "ad-hoc import string")
        found = self.spec(token)
        if label and label != found.name:
            return PolicySpec(label, found.entry_point, found.kwargs, found.description)
        return found


def _parse_kwargs(text: str, token: str) -> dict[str, Any]:
    """``key=value,key=value`` of a ``NAME[...]`` token; values are parsed like ``--env``
    values (:func:`maner_agents.literals.parse_literal`: numbers, true/false, null/None,
    quoted strings; anything else, e.g. a path, stays a string)."""
    from maner_agents.literals import parse_assignment

    out: dict[str, Any] = {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        kv = parse_assignment(item)
        if kv is None or not kv[0].isidentifier():
            raise PolicyError(
                f"policy token {token!r}: expected NAME[key=value,...], got item {item!r}"
            )
        out[kv[0]] = kv[1]
    if not out:
        raise PolicyError(f"policy token {token!r}: empty keyword list in [...]")
    return out


def _builtin_registry() -> PolicyRegistry:
    reg = PolicyRegistry()
    reg.register("random", "baselines.random_classical:make_policy",
                 description="Classical (Random): search-based, random relocation of blockers")
    reg.register("greedy", "baselines.greedy_classical:make_policy",
                 description="Classical (Greedy): Hungarian matching on A* distances")
    reg.register("maner", "maner_agents.maner.policy:make_policy",
                 description="MANER (paper Algorithm 1) with the shipped weights")
    reg.register("maner-k1", "maner_agents.maner.policy:make_policy", variant="k1",
                 description="MANER ablation: one region per agent-object pair (k = 1)")
    reg.register("maner-no-pick", "maner_agents.maner.policy:make_policy", variant="no-pick",
                 description="MANER ablation: without the object selection network")
    reg.register("maner-no-place", "maner_agents.maner.policy:make_policy", variant="no-place",
                 description="MANER ablation: without the region proposal networks")
    reg.register("maner-oracle", "maner_agents.maner.policy:make_policy", variant="oracle",
                 description="PRIVILEGED MANER pipeline on ground-truth labels (no networks)")
    reg.register("maner-oracle-pick", "maner_agents.maner.policy:make_policy",
                 variant="oracle-pick",
                 description="PRIVILEGED diagnostic: labels for Φ_pick, networks for the regions")
    reg.register("maner-oracle-place", "maner_agents.maner.policy:make_policy",
                 variant="oracle-place",
                 description="PRIVILEGED diagnostic: network Φ_pick, labels for the regions")
    reg.register("oracle", "maner_agents.oracle:OraclePolicy",
                 description="PRIVILEGED scripted oracle: reads the ground-truth scene")
    reg.register("wait", "maner_agents.oracle:WaitPolicy",
                 description="null policy: every robot always waits")
    reg.register("witness", "maner_agents.witness:WitnessPolicy",
                 description="PRIVILEGED: replays a certified scene's witness (certified=True)")
    return reg


_DEFAULT_REGISTRY = _builtin_registry()


def register(name: str, entry_point: str, *, description: str = "", overwrite: bool = False,
             **default_kwargs: Any) -> PolicySpec:
    """Register a policy in the default registry (see :meth:`PolicyRegistry.register`).

    Parameters
    ----------
    name : str
        Name used by :func:`make` and ``maner bench --policies``.
    entry_point : str
        ``"module.path:factory"``; imported lazily.
    description : str
        One line for ``maner list``.
    overwrite : bool
        Replace an existing registration of ``name``.
    **default_kwargs
        JSON-serialisable keyword arguments passed to the factory.

    Notes
    -----
    Benchmark workers receive the full :class:`PolicySpec`, so registrations made in the main
    process work with every backend.
    """
    return _DEFAULT_REGISTRY.register(name, entry_point, description=description,
                                      overwrite=overwrite, **default_kwargs)


def make(name: str, **kwargs: Any) -> Any:
    """Build the policy registered as ``name`` (``kwargs`` override its defaults)."""
    return _DEFAULT_REGISTRY.make(name, **kwargs)


def spec(name: str) -> PolicySpec:
    """The :class:`PolicySpec` registered as ``name``."""
    return _DEFAULT_REGISTRY.spec(name)


def list_policies() -> list[str]:
    """Registered policy names, sorted."""
    return [s.name for s in _DEFAULT_REGISTRY.list()]


def list_specs() -> list[PolicySpec]:
    """Registered :class:`PolicySpec` objects, sorted by name."""
    return _DEFAULT_REGISTRY.list()


def resolve(token: str) -> PolicySpec:
    """Resolve a command-line policy token against the default registry."""
    return _DEFAULT_REGISTRY.resolve(token)
