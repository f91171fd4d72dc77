"""Numeric inner loops, compiled with numba when it is installed (pure Python otherwise).

numba is imported lazily, on the first planning call that needs a kernel, and compiled with
``cache=True`` so later processes load the machine code from ``__pycache__``; importing
:mod:`maner_env.planning` never imports numba.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import numpy as np

__all__ = ["line_of_sight_kernel"]


def _line_of_sight(
    clear: np.ndarray,
    w: int,
    h: int,
    cs: float,
    ax: float,
    ay: float,
    bx: float,
    by: float,
    radius: float,
) -> bool:
    """Conservative swept-disc line of sight from the clearance map.

    Samples the segment every half cell; a sample ``p`` in cell ``c`` is safe when
    ``clear[c] - |p - centre(c)| - spacing / 2 >= radius`` (triangle inequality), so ``True``
    is always safe; close to walls a few valid lines are refused.
    """
    length = math.hypot(bx - ax, by - ay)
    n = max(int(math.ceil(length / (0.5 * cs))), 1)
    half = 0.5 * length / n
    for k in range(n + 1):
        px = ax + (bx - ax) * k / n
        py = ay + (by - ay) * k / n
        r = min(max(int(py // cs), 0), h - 1)
        c = min(max(int(px // cs), 0), w - 1)
        cl = clear[r * w + c] - math.hypot(px - (c + 0.5) * cs, py - (r + 0.5) * cs)
        if cl - half < radius:
            return False
    return True


@functools.cache
def line_of_sight_kernel() -> Callable[..., bool]:
    """The compiled line-of-sight kernel (numba ``njit(cache=True)``), or the Python one."""
    try:
        import numba
    except ImportError:  # pragma: no cover - numba is optional
        return _line_of_sight
    return numba.njit(cache=True, nogil=True)(_line_of_sight)
