"""Command-line values as Python literals (``--env key=value``, ``--labels key=value`` and
``NAME[key=value]`` tokens).

One parser for all users: the benchmark suites (:func:`maner_agents.bench.suites.
parse_env_overrides`), the policy registry (:func:`maner_agents.registry.resolve`) and the data
generator's label overrides (:func:`maner_agents.maner.datagen_config.parse_label_overrides`);
it sits here, below them, so none imports another.
"""

from __future__ import annotations

import json
from typing import Any

__all__ = ["parse_assignment", "parse_literal"]


def parse_literal(raw: str) -> Any:
    """A command-line value as a Python literal.

    ``true``/``false`` (any case) -> bool, ``null``/``none`` -> ``None``, then JSON, then a
    Python literal (tuples become lists); anything else stays the string itself.

    Parameters
    ----------
    raw : str
        The value text (already stripped).

    Returns
    -------
    Any
    """
    import ast

    lowered = raw.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    if lowered in ("null", "none"):
        return None
    try:
        return json.loads(raw)
    except json.JSONDecodeError:
        pass
    try:
        value = ast.literal_eval(raw)
    except (ValueError, SyntaxError):
        return raw
    if isinstance(value, tuple):
        return list(value)
    return value


def parse_assignment(item: str) -> tuple[str, Any] | None:
    """One ``KEY=VALUE`` token as ``(key, parse_literal(value))``, both stripped.

    Returns ``None`` when the token has no ``=`` or an empty key; the caller words the error
    (each names its own flag). Whether the key is allowed is also the caller's check.
    """
    key, sep, raw = str(item).partition("=")
    key = key.strip()
    if not sep or not key:
        return None
    return key, parse_literal(raw.strip())
