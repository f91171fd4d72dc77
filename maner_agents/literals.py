"""Command-line values as Python literals (``--env key=value`` and ``NAME[key=value]`` tokens).

One parser for both users: the benchmark suites (:func:`maner_agents.bench.suites.
parse_env_overrides`) and the policy registry (:func:`maner_agents.registry.resolve`); it sits
here, below both, so neither imports the other.
"""

from __future__ import annotations

import json
from typing import Any

__all__ = ["parse_literal"]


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
