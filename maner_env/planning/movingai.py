"""Readers (and a map writer) for the MovingAI benchmark formats (movingai.com/benchmarks).

``.map``::

    type octile
    height H
    width W
    map
    <H lines of W characters>

Passable: ``.`` ``G`` ``S``; blocked: ``@`` ``O`` ``T`` ``W``. ``.scen``: a ``version 1``
line, then tab/space separated ``bucket map width height start_x start_y goal_x goal_y
optimal_length`` rows, ``x`` = column and ``y`` = row, 0-based. With ``cell_size = 1`` a cell
``(x, y)`` becomes the point ``(x + 0.5, y + 0.5)`` metres.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from maner_env.planning.grid import GridMap

__all__ = ["read_movingai_map", "read_movingai_scen", "write_movingai_map"]

_PASSABLE = frozenset(".GS")
_BLOCKED = frozenset("@OTW")

Point = tuple[float, float]


def read_movingai_map(path: str | os.PathLike[str], cell_size: float = 1.0) -> GridMap:
    """Read a MovingAI ``.map`` file.

    Parameters
    ----------
    path : str or PathLike
        The ``.map`` file.
    cell_size : float, default 1.0
        Cell side in metres.

    Returns
    -------
    GridMap

    Raises
    ------
    ValueError
        If the file is malformed (message names the file and the line).
    """
    p = Path(path)
    lines = p.read_text().splitlines()
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].strip() != "map":
        parts = lines[i].split()
        if len(parts) != 2:
            raise ValueError(f"{p}: line {i + 1}: expected 'key value' header, got {lines[i]!r}")
        header[parts[0].lower()] = parts[1]
        i += 1
    if i == len(lines):
        raise ValueError(f"{p}: no 'map' line")
    for key in ("type", "height", "width"):
        if key not in header:
            raise ValueError(f"{p}: missing '{key}' header line")
    try:
        h, w = int(header["height"]), int(header["width"])
    except ValueError as exc:
        raise ValueError(f"{p}: height/width must be integers, got {header}") from exc
    if h < 1 or w < 1:
        raise ValueError(f"{p}: height and width must be >= 1, got {h}x{w}")
    rows = [ln.rstrip("\r\n") for ln in lines[i + 1 :]]
    while rows and rows[-1].strip() == "":
        rows.pop()
    if len(rows) != h:
        raise ValueError(f"{p}: expected {h} map rows, got {len(rows)}")
    blocked = np.zeros((h, w), dtype=bool)
    for r, row in enumerate(rows):
        if len(row) != w:
            raise ValueError(f"{p}: line {i + 2 + r}: expected {w} characters, got {len(row)}")
        bad = set(row) - _PASSABLE - _BLOCKED
        if bad:
            raise ValueError(f"{p}: line {i + 2 + r}: unknown map characters {sorted(bad)}")
        blocked[r] = [ch in _BLOCKED for ch in row]
    return GridMap(blocked, cell_size)


def read_movingai_scen(
    path: str | os.PathLike[str], cell_size: float = 1.0
) -> list[tuple[Point, Point]]:
    """Read a MovingAI ``.scen`` file into ``(start, goal)`` pairs of cell-centre points.

    Parameters
    ----------
    path : str or PathLike
        The ``.scen`` file.
    cell_size : float, default 1.0
        Cell side in metres.

    Returns
    -------
    list of ((x, y), (x, y))
        Start and goal per row, metres.

    Raises
    ------
    ValueError
        If the file is malformed (message names the file and the line).
    """
    p = Path(path)
    lines = p.read_text().splitlines()
    if not lines or not lines[0].lower().startswith("version"):
        raise ValueError(f"{p}: line 1: expected 'version 1', got {lines[:1]!r}")
    out: list[tuple[Point, Point]] = []
    for n, ln in enumerate(lines[1:], start=2):
        if not ln.strip():
            continue
        parts = ln.split("\t") if "\t" in ln else ln.split()
        if len(parts) != 9:
            raise ValueError(f"{p}: line {n}: expected 9 fields, got {len(parts)}")
        try:
            w, h = int(parts[2]), int(parts[3])
            sx, sy, gx, gy = (int(v) for v in parts[4:8])
            float(parts[8])
        except ValueError as exc:
            raise ValueError(f"{p}: line {n}: non-numeric field in {ln!r}") from exc
        for name, v, hi in (("start_x", sx, w), ("start_y", sy, h), ("goal_x", gx, w),
                            ("goal_y", gy, h)):
            if not 0 <= v < hi:
                raise ValueError(f"{p}: line {n}: {name}={v} outside [0, {hi})")
        out.append(
            (
                ((sx + 0.5) * cell_size, (sy + 0.5) * cell_size),
                ((gx + 0.5) * cell_size, (gy + 0.5) * cell_size),
            )
        )
    return out


def write_movingai_map(grid: GridMap, path: str | os.PathLike[str]) -> None:
    """Write ``grid`` as a MovingAI ``.map`` file (``@`` blocked, ``.`` free)."""
    h, w = grid.shape
    rows = ["".join("@" if b else "." for b in row) for row in grid.blocked]
    text = f"type octile\nheight {h}\nwidth {w}\nmap\n" + "\n".join(rows) + "\n"
    Path(path).write_text(text)
