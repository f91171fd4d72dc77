"""Plain-JSON facts of a stable-baselines3 model zip, read without unpickling anything.

Shared by the benchmark adapter (:mod:`maner_agents.rl.sb3_policy`, which picks the algorithm
class from them) and :func:`maner_agents.rl.maner_sb3.load_maner_ppo` (which rebuilds the policy
from the stored keyword arguments); both import it from here, so neither imports the other.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

__all__ = ["read_model_meta"]


def read_model_meta(path: str | Path) -> dict[str, Any]:
    """Plain-JSON facts of an SB3 zip, without unpickling anything.

    Returns
    -------
    dict
        ``policy_module`` (module of the serialised policy class) and
        ``policy_kwargs`` when it is stored as plain JSON (else ``None``).

    Raises
    ------
    ValueError
        If ``path`` is not a readable SB3 zip.
    """
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"sb3 model file not found: {p}")
    try:
        with zipfile.ZipFile(p) as zf:
            data = json.loads(zf.read("data").decode("utf-8"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{p} is not a stable-baselines3 model zip: {exc}") from None
    pc = data.get("policy_class") or {}
    pk = data.get("policy_kwargs")
    plain = isinstance(pk, dict) and ":serialized:" not in pk
    return {"policy_module": str(pc.get("__module__", "")),
            "policy_kwargs": pk if plain else None}
