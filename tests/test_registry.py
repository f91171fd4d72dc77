"""Policy registry: registration, lazy import strings, token resolution, clear errors."""

from __future__ import annotations

import subprocess
import sys

import pytest

import maner_agents
from maner_agents.policy import BasePolicy, Policy, is_privileged
from maner_agents.registry import (
    SB3_ENTRY_POINT,
    PolicyError,
    PolicyRegistry,
    PolicySpec,
    load_factory,
)


class KwPolicy(BasePolicy):
    """A test policy that records its keyword arguments."""

    def __init__(self, horizon: int = 1, label: str = "x") -> None:
        super().__init__()
        self.horizon = horizon
        self.label = label

    def act(self, observations: dict) -> dict:
        return {a: None for a in observations}


def make_kw(**kwargs: object) -> KwPolicy:
    return KwPolicy(**kwargs)  # type: ignore[arg-type]


def broken_factory() -> None:
    raise RuntimeError("never called")


ENTRY = f"{__name__}:KwPolicy"


def test_builtin_names_are_registered_without_importing_them() -> None:
    names = maner_agents.list_policies()
    for name in ("random", "greedy", "maner", "maner-k1", "maner-no-pick", "maner-no-place",
                 "oracle", "wait"):
        assert name in names
    assert maner_agents.registry.spec("random").entry_point.startswith("baselines.random_classical")
    assert maner_agents.registry.spec("maner-k1").kwargs_dict == {"variant": "k1"}


def test_import_maner_agents_is_light() -> None:
    code = ("import sys, maner_agents; maner_agents.list_policies(); "
            "bad = [m for m in ('torch', 'baselines', 'maner_agents.bench', 'matplotlib', "
            "'maner_env.parallel') if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_register_and_make_with_default_and_override_kwargs() -> None:
    reg = PolicyRegistry()
    reg.register("kw", ENTRY, horizon=3, description="test")
    p = reg.make("kw")
    assert isinstance(p, KwPolicy) and p.horizon == 3 and p.label == "x"
    p = reg.make("kw", horizon=5, label="y")
    assert (p.horizon, p.label) == (5, "y")
    assert isinstance(p, Policy)
    assert [s.name for s in reg.list()] == ["kw"]


def test_module_level_register_make() -> None:
    maner_agents.register("test-kw-policy", f"{__name__}:make_kw", overwrite=True, horizon=2)
    assert "test-kw-policy" in maner_agents.list_policies()
    assert maner_agents.make("test-kw-policy").horizon == 2


def test_duplicate_registration_needs_overwrite() -> None:
    reg = PolicyRegistry()
    reg.register("kw", ENTRY)
    reg.register("kw", ENTRY)  # identical: fine
    with pytest.raises(PolicyError, match="already registered"):
        reg.register("kw", f"{__name__}:make_kw")
    reg.register("kw", f"{__name__}:make_kw", overwrite=True)
    assert reg.spec("kw").entry_point.endswith(":make_kw")


def test_unknown_name_lists_registered_policies() -> None:
    reg = PolicyRegistry()
    reg.register("alpha", ENTRY)
    with pytest.raises(PolicyError, match=r"unknown policy 'beta'.*alpha"):
        reg.make("beta")


def test_unimportable_module_error_names_policy_and_import_string() -> None:
    reg = PolicyRegistry()
    reg.register("ghost", "no_such_pkg_xyz.mod:Factory")
    with pytest.raises(PolicyError) as err:
        reg.make("ghost")
    msg = str(err.value)
    assert "'ghost'" in msg and "no_such_pkg_xyz.mod:Factory" in msg


def test_missing_attribute_and_bad_kwargs_errors() -> None:
    with pytest.raises(PolicyError, match="has no attribute 'Nope'"):
        load_factory(f"{__name__}:Nope", "p")
    reg = PolicyRegistry()
    reg.register("kw", ENTRY, bogus=1)
    with pytest.raises(PolicyError, match="rejected its keyword arguments"):
        reg.make("kw")


@pytest.mark.parametrize("entry", ["nocolon", "a.b:", ":x", "a b:c", "a.b:c d"])
def test_malformed_entry_points_rejected(entry: str) -> None:
    with pytest.raises(PolicyError, match="entry point"):
        PolicySpec("p", entry)


@pytest.mark.parametrize("name", ["", " x", "a/b", "a b"])
def test_malformed_names_rejected(name: str) -> None:
    with pytest.raises(PolicyError, match="policy name"):
        PolicySpec(name, ENTRY)


def test_kwargs_must_be_json_serialisable() -> None:
    reg = PolicyRegistry()
    with pytest.raises(PolicyError, match="JSON"):
        reg.register("kw", ENTRY, obj=object())


def test_resolve_tokens() -> None:
    reg = PolicyRegistry()
    reg.register("kw", ENTRY, horizon=4)
    assert reg.resolve("kw").name == "kw"
    adhoc = reg.resolve(f"{__name__}:make_kw")
    assert adhoc.name == "make_kw" and adhoc.entry_point == f"{__name__}:make_kw"
    labelled = reg.resolve(f"mine={__name__}:KwPolicy")
    assert labelled.name == "mine"
    relabelled = reg.resolve("other=kw")
    assert relabelled.name == "other" and relabelled.kwargs_dict == {"horizon": 4}
    sb3 = reg.resolve("sb3:models/ppo_run.zip")
    assert sb3.name == "sb3:ppo_run" and sb3.entry_point == SB3_ENTRY_POINT
    assert sb3.kwargs_dict == {"path": "models/ppo_run.zip"}
    with pytest.raises(PolicyError, match=".zip"):
        reg.resolve("sb3:model.pkl")
    with pytest.raises(PolicyError, match="non-empty"):
        reg.resolve("  ")


def test_resolve_tokens_with_bracketed_kwargs() -> None:
    reg = PolicyRegistry()
    reg.register("kw", ENTRY, horizon=4)
    spec = reg.resolve("mine=kw[horizon=7,label=runs/a-b]")
    assert spec.name == "mine" and spec.entry_point == ENTRY
    assert spec.kwargs_dict == {"horizon": 7, "label": "runs/a-b"}  # int parsed, path kept
    policy = load_factory(spec.entry_point)(**spec.kwargs_dict)
    assert (policy.horizon, policy.label) == (7, "runs/a-b")
    # default label: the base name and a short hash of the keywords (stable, distinct)
    a, b = reg.resolve("kw[horizon=7]"), reg.resolve("kw[horizon=8]")
    assert a.name.startswith("kw_") and a.name != b.name
    assert reg.resolve("kw[horizon=7]").name == a.name
    assert reg.resolve("kw[flag=True]").kwargs_dict == {"horizon": 4, "flag": True}
    adhoc = reg.resolve(f"{__name__}:KwPolicy[horizon=2]")
    assert adhoc.entry_point == f"{__name__}:KwPolicy" and adhoc.kwargs_dict == {"horizon": 2}
    for bad in ("kw[horizon]", "kw[]", "kw[1x=2]"):
        with pytest.raises(PolicyError, match="NAME\\[key=value|empty keyword"):
            reg.resolve(bad)


def test_spec_round_trip_and_make() -> None:
    spec = PolicySpec("kw", ENTRY, (("horizon", 7),))
    again = PolicySpec.from_dict(spec.to_dict())
    assert again == spec
    assert again.make().horizon == 7
    assert spec.with_kwargs(label="z").make().label == "z"


def test_privileged_flag() -> None:
    from maner_agents.oracle import OraclePolicy, WaitPolicy

    assert is_privileged(OraclePolicy()) and not is_privileged(WaitPolicy())
    assert not is_privileged(KwPolicy())
    with pytest.raises(NotImplementedError):
        KwPolicy().set_scene(None)
    with pytest.raises(ValueError, match="park_clearance"):
        OraclePolicy(park_clearance=-1)
