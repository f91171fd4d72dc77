"""Recipe of MANER's training data (:mod:`maner_agents.maner.datagen`): :class:`DatagenConfig`
(sizes, scene knobs, label constants, seed) and :func:`datagen_preset` (the recipe matching a
network preset)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from maner_env.config import TASKS, EnvConfig

from .config import NetConfig, preset
from .label_config import LabelConfig

__all__ = ["DatagenConfig", "datagen_preset", "parse_label_overrides"]


@dataclass(frozen=True)
class DatagenConfig:
    """Sizes and knobs of one dataset (all networks share the states).

    Attributes
    ----------
    n_envs : int
        Number of environments (static arenas) ``N`` (paper: 600).
    configs_per_env : int
        Configurations per environment ``K`` (paper: 20).
    envs_per_shard : int
        Environments per shard (the unit of parallel work and of resume).
    n_agents : tuple of int
        Robot counts, one drawn per environment (paper training: 2, 3).
    n_objects : tuple of int
        Object counts, one drawn per configuration (paper: 8, 12, 16).
    task : str
        ``"mixed"`` (shuffle / sort / random 40 / 30 / 30) or one task.
    image_size : int
        Render resolution of ``Z_t`` / ``Z_T`` (the env's ``image_size``).
    net_size, patch_size : int
        Network input side and patch side (from the preset's :class:`NetConfig`).
    intermediate_prob : float
        Probability that a configuration becomes a mid-episode state.
    max_placed_fraction : float
        Largest fraction of objects already at targets in a mid-episode state.
    displaced_prob : float
        Probability that a misplaced object of a mid-episode state sits at a random spot.
    argmax_pick_prob : float
        Probability that a robot's pick for the feas/qual samples is its label's best object.
    labels : LabelConfig
        Distance -> score constants.
    seed : int
        Base seed of the shard seeds.
    """

    n_envs: int = 600
    configs_per_env: int = 20
    envs_per_shard: int = 2
    n_agents: tuple[int, ...] = (2, 3)
    n_objects: tuple[int, ...] = (8, 12, 16)
    task: str = "mixed"
    image_size: int = 480
    net_size: int = 480
    patch_size: int = 20
    intermediate_prob: float = 0.7
    max_placed_fraction: float = 0.9
    displaced_prob: float = 0.2
    argmax_pick_prob: float = 0.5
    labels: LabelConfig = field(default_factory=LabelConfig)
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("n_envs", "configs_per_env", "envs_per_shard"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"DatagenConfig.{name} must be an int >= 1, got {v!r}")
        for name, lo, hi in (("n_agents", 1, 6), ("n_objects", 1, 32)):
            v = tuple(getattr(self, name))
            object.__setattr__(self, name, v)
            if not v or any(isinstance(x, bool) or not isinstance(x, int) or not lo <= x <= hi
                            for x in v):
                raise ValueError(
                    f"DatagenConfig.{name} must be a non-empty tuple of ints in [{lo}, {hi}], "
                    f"got {v!r}"
                )
        if self.task not in ("mixed", *TASKS):
            raise ValueError(f"DatagenConfig.task must be 'mixed' or one of {TASKS}, "
                             f"got {self.task!r}")
        EnvConfig(image_size=self.image_size)  # validates the range
        NetConfig(image_size=self.net_size, patch_size=self.patch_size, d_model=8, heads=1)
        for name in ("intermediate_prob", "max_placed_fraction", "displaced_prob",
                     "argmax_pick_prob"):
            v = getattr(self, name)
            if not (0.0 <= v <= 1.0):
                raise ValueError(f"DatagenConfig.{name} must be in [0, 1], got {v!r}")
        if not isinstance(self.labels, LabelConfig):
            raise ValueError(f"DatagenConfig.labels must be a LabelConfig, got {self.labels!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"DatagenConfig.seed must be an int >= 0, got {self.seed!r}")

    @property
    def n_shards(self) -> int:
        """Number of shards per network."""
        return math.ceil(self.n_envs / self.envs_per_shard)

    @property
    def grid_size(self) -> int:
        """Label side ``H_l``."""
        return self.net_size // self.patch_size

    @property
    def shard_capacity(self) -> int:
        """Upper bound of samples per shard (the writers' ``shard_size``)."""
        return self.envs_per_shard * self.configs_per_env * max(self.n_agents)

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe form (stored in the manifests; inverse of :meth:`from_dict`)."""
        out = dataclasses.asdict(self)
        out["n_agents"] = list(self.n_agents)
        out["n_objects"] = list(self.n_objects)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DatagenConfig:
        """Inverse of :meth:`to_dict` (ignores ``datagen_version``); unknown keys raise."""
        data = {k: v for k, v in data.items() if k != "datagen_version"}
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ValueError(f"unknown DatagenConfig keys {sorted(unknown)}")
        kw = dict(data)
        if isinstance(kw.get("labels"), dict):
            kw["labels"] = LabelConfig(**kw["labels"])
        for k in ("n_agents", "n_objects"):
            if k in kw:
                kw[k] = tuple(kw[k])
        return cls(**kw)


def parse_label_overrides(tokens: list[str] | tuple[str, ...] | None,
                          base: LabelConfig | None = None) -> LabelConfig:
    """A :class:`LabelConfig` from ``KEY=VALUE`` command-line tokens (``--labels``).

    Values are literals (:func:`maner_agents.literals.parse_literal`); keys are
    :class:`LabelConfig` fields, e.g. ``["route_factor=1.0"]`` or ``["mode=paper"]``.

    Raises
    ------
    ValueError
        A token without ``=``, an unknown field (the message lists the allowed ones) or a value
        :class:`LabelConfig` rejects.
    """
    from maner_agents.literals import parse_assignment

    base = LabelConfig() if base is None else base
    names = [f.name for f in dataclasses.fields(LabelConfig)]
    over: dict[str, Any] = {}
    for tok in tokens or ():
        kv = parse_assignment(tok)
        if kv is None:
            raise ValueError(f"label override {tok!r} is not KEY=VALUE (e.g. route_factor=1.0)")
        key, value = kv
        if key not in names:
            raise ValueError(f"unknown label field {key!r}; allowed: {names}")
        default = getattr(base, key)
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        over[key] = value
    return dataclasses.replace(base, **over)


def datagen_preset(name: str, **overrides: Any) -> DatagenConfig:
    """Dataset recipe matching a network preset.

    ``"paper"``: 600 x 20 at 480 x 480 (p = 20). ``"cpu"``: 1,000 x 20 = 20,000 states at
    96 x 96 (p = 4), about 50,000 Φ_pick and 40,000 Φ_feas / Φ_qual samples (issue 13: ten times
    the 2,000 states the first shipped weights saw). ``overrides`` replace fields.
    """
    net = preset(name).net  # validates the name
    if name == "paper":
        base = DatagenConfig(net_size=net.image_size, patch_size=net.patch_size)
    else:
        base = DatagenConfig(n_envs=1000, configs_per_env=20, net_size=net.image_size,
                             patch_size=net.patch_size)
    return dataclasses.replace(base, **overrides)
