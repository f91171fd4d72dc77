"""Switch between the numba-compiled planner kernels and the pure-Python reference path.

The compiled kernels (:mod:`maner_env.planning._sipp_jit`, :mod:`maner_env.planning._grid_jit`)
import numba, so they are imported only on the first planning call that uses them: importing
``maner_env`` (or ``maner_env.planning``) never loads numba. The first call of each kernel in a
fresh install compiles it (a few seconds) and caches the machine code under the package's
``__pycache__`` (``@njit(cache=True)``); later processes load it from there.

Set ``MANER_NUMBA=0`` (or numba's own ``NUMBA_DISABLE_JIT=1``) to run the pure-Python path,
which gives the same plans; it is also used when numba is not installed. The variables are read
on every planning call, so a process may switch between the two paths (the paired benchmark in
``benchmarks/planner.py`` does).
"""

from __future__ import annotations

import importlib.util
import os
import sys

__all__ = ["jit_enabled"]


def jit_enabled() -> bool:
    """Whether the numba kernels are used (``MANER_NUMBA`` not ``0``, numba JIT not disabled,
    numba installed)."""
    if os.environ.get("MANER_NUMBA", "1").strip() == "0":
        return False
    if os.environ.get("NUMBA_DISABLE_JIT", "0").strip() not in ("", "0"):
        return False
    return _numba_installed()


def _numba_installed() -> bool:
    if "numba" in sys.modules:
        return True
    try:
        return importlib.util.find_spec("numba") is not None
    except (ImportError, ValueError):  # pragma: no cover - broken installs
        return False
