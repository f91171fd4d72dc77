"""An independent checker for timed multi-robot paths.

It shares no collision code with the planner: it samples the piecewise-linear paths finely and
measures distances directly (disc vs cell squares, disc vs disc), so a planner bug cannot hide
behind the same bug in the check.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from maner_env.planning.grid import GridMap

__all__ = ["validate_paths"]


def _broadcast(value: Any, m: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(m, float(arr))
    if arr.shape != (m,):
        raise ValueError(f"{name} must be a float or one float per path ({m}), got {value!r}")
    return arr


def _is_scalar(x: Any) -> bool:
    return bool(np.isscalar(x) or (isinstance(x, np.ndarray) and x.ndim == 0))


def _dwell_table(dwell: Any, goals: Sequence[Sequence[Any]]) -> list[np.ndarray]:
    m = len(goals)
    per = [dwell] * m if _is_scalar(dwell) else list(dwell)
    if len(per) != m:
        raise ValueError(f"dwell must be a float or one entry per path ({m}), got {dwell!r}")
    out = []
    for i, (d, g) in enumerate(zip(per, goals, strict=True)):
        # Per-path entries one at a time: ragged dwell ([[], [2, 2]]) never becomes one array.
        try:
            arr = np.asarray(d, dtype=np.float64)
            out.append(np.full(len(g), float(arr)) if arr.ndim == 0 else arr.reshape(len(g)))
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"dwell[{i}] must be a float or one float per goal ({len(g)}), got {d!r}"
            ) from exc
    return out


def _box_clearance(grid: GridMap, pts: np.ndarray, reach: float) -> np.ndarray:
    """Distance from each point to the nearest blocked cell square or the map border."""
    s = grid.cell_size
    h, w = grid.shape
    ext_w, ext_h = w * s, h * s
    border = np.minimum.reduce([pts[:, 0], pts[:, 1], ext_w - pts[:, 0], ext_h - pts[:, 1]])
    k = int(math.ceil(reach / s)) + 1
    off = np.arange(-k, k + 1)
    dr, dc = np.meshgrid(off, off, indexing="ij")
    dr = dr.ravel()
    dc = dc.ravel()
    base_r = np.floor(pts[:, 1] / s).astype(np.int64)
    base_c = np.floor(pts[:, 0] / s).astype(np.int64)
    best = border.copy()
    chunk = 4096
    for a in range(0, len(pts), chunk):
        rr = base_r[a : a + chunk, None] + dr[None, :]
        cc = base_c[a : a + chunk, None] + dc[None, :]
        inside = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
        blk = np.zeros(rr.shape, dtype=bool)
        blk[inside] = grid.blocked[rr[inside], cc[inside]]
        if not blk.any():
            continue
        x = pts[a : a + chunk, 0:1]
        y = pts[a : a + chunk, 1:2]
        gx = np.maximum(np.maximum(cc * s - x, x - (cc + 1) * s), 0.0)
        gy = np.maximum(np.maximum(rr * s - y, y - (rr + 1) * s), 0.0)
        d = np.where(blk, np.hypot(gx, gy), np.inf).min(axis=1)
        best[a : a + chunk] = np.minimum(best[a : a + chunk], d)
    return best


def _goal_test(grid: GridMap, goal: Any, tol: float) -> Any:
    """Return a function ``(N, 2) points -> (N,) bool`` telling which points satisfy ``goal``."""
    arr = np.asarray(goal)
    s = grid.cell_size
    h, w = grid.shape
    if arr.dtype == np.bool_:
        mask = arr

        def in_mask(p: np.ndarray) -> np.ndarray:
            r = np.floor(p[:, 1] / s).astype(np.int64)
            c = np.floor(p[:, 0] / s).astype(np.int64)
            ok = (r >= 0) & (r < h) & (c >= 0) & (c < w)
            out = np.zeros(len(p), dtype=bool)
            out[ok] = mask[r[ok], c[ok]]
            return out

        return in_mask
    pts = np.asarray(goal, dtype=np.float64)
    if pts.shape == (2,):
        gx, gy = float(pts[0]), float(pts[1])
        return lambda p: np.hypot(p[:, 0] - gx, p[:, 1] - gy) <= tol
    mask = np.zeros(grid.shape, dtype=bool)
    r = np.clip(np.floor(pts[:, 1] / s).astype(np.int64), 0, h - 1)
    c = np.clip(np.floor(pts[:, 0] / s).astype(np.int64), 0, w - 1)
    mask[r, c] = True
    return _goal_test(grid, mask, tol)


def validate_paths(
    grid: GridMap,
    paths: Sequence[np.ndarray],
    radius: float | Sequence[float],
    speed: float | Sequence[float],
    starts: Sequence[Sequence[float]],
    goals: Sequence[Sequence[Any]],
    dwell: float | Sequence[Any] = 0.0,
    tol: float = 1e-6,
    samples_per_radius: int = 20,
) -> list[str]:
    """Check timed paths independently of the planner; return the violations found.

    Parameters
    ----------
    grid : GridMap
    paths : sequence of np.ndarray
        Per robot a ``(K, 3)`` array of ``t, x, y`` rows; linear in between; the robot stays
        at the last row forever.
    radius, speed : float or sequence of float
        Per-robot (or shared) radius and speed limit.
    starts : sequence of (x, y)
    goals : sequence of sequences
        Same format as :func:`~maner_env.planning.plan` (points, bool masks, (K, 2) points).
    dwell : float or sequence
        Same format as :func:`~maner_env.planning.plan`.
    tol : float, default 1e-6
        Distance tolerance in metres (penetration, start/goal match).
    samples_per_radius : int, default 20
        Sampling density: a robot moves at most ``radius / samples_per_radius`` between
        samples.

    Returns
    -------
    list of str
        Human-readable violations; empty when the paths are valid.
    """
    m = len(paths)
    errors: list[str] = []
    if len(starts) != m or len(goals) != m:
        return [f"got {m} paths, {len(starts)} starts and {len(goals)} goal lists"]
    radii = _broadcast(radius, m, "radius")
    speeds = _broadcast(speed, m, "speed")
    dwells = _dwell_table(dwell, goals)
    arrs: list[np.ndarray] = []
    for i, p in enumerate(paths):
        a = np.asarray(p, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != 3 or len(a) == 0:
            errors.append(f"robot {i}: path must be a non-empty (K, 3) array, got {a.shape}")
            a = np.array([[0.0, *np.asarray(starts[i], dtype=np.float64)]])
        elif not np.isfinite(a).all():
            errors.append(f"robot {i}: path contains NaN or inf")
            a = np.array([[0.0, *np.asarray(starts[i], dtype=np.float64)]])
        arrs.append(a)
    for i, a in enumerate(arrs):
        t = a[:, 0]
        if abs(t[0]) > 1e-9:
            errors.append(f"robot {i}: path starts at t={t[0]:.6g}, not 0")
        dt = np.diff(t)
        if (dt <= 0).any():
            k = int(np.argmax(dt <= 0))
            errors.append(f"robot {i}: times not increasing at row {k + 1} (t={t[k + 1]:.6g})")
            continue
        if np.hypot(*(a[0, 1:] - np.asarray(starts[i], dtype=np.float64))) > tol:
            errors.append(f"robot {i}: path starts at {a[0, 1:].tolist()}, not at its start")
        if len(a) > 1:
            v = np.hypot(np.diff(a[:, 1]), np.diff(a[:, 2])) / dt
            if (v > speeds[i] * (1 + 1e-6) + 1e-9).any():
                k = int(np.argmax(v))
                errors.append(
                    f"robot {i}: speed {v[k]:.6g} m/s > limit {speeds[i]:.6g} on segment {k}"
                )
        # static obstacles: sample each segment finely in space
        step = radii[i] / samples_per_radius
        pts = [a[:1, 1:]]
        for k in range(len(a) - 1):
            seg_len = math.hypot(a[k + 1, 1] - a[k, 1], a[k + 1, 2] - a[k, 2])
            n = max(int(math.ceil(seg_len / step)), 1)
            u = np.linspace(0.0, 1.0, n + 1)[1:, None]
            pts.append(a[k, 1:] + u * (a[k + 1, 1:] - a[k, 1:]))
        allp = np.concatenate(pts)
        clear = _box_clearance(grid, allp, radii[i])
        if (clear < radii[i] - tol).any():
            k = int(np.argmin(clear))
            errors.append(
                f"robot {i}: disc overlaps an obstacle or the border at {allp[k].tolist()} "
                f"(clearance {clear[k]:.6g} < radius {radii[i]:.6g})"
            )
        # goals in order, with dwell
        gl = list(goals[i])
        if not gl:
            if (np.hypot(a[:, 1] - a[0, 1], a[:, 2] - a[0, 2]) > tol).any():
                errors.append(f"robot {i}: has no goals but moves")
            continue
        tests = [_goal_test(grid, g, tol) for g in gl]
        cur_t = 0.0
        cur_k = 0
        for k, test in enumerate(tests):
            ok = test(a[:, 1:])
            found = -1
            for j in range(cur_k, len(a)):
                if not ok[j] or a[j, 0] < cur_t - 1e-9:
                    continue
                end = a[j, 0] + dwells[i][k]
                later = (a[:, 0] > a[j, 0]) & (a[:, 0] <= end + 1e-9)
                still = np.hypot(a[later, 1] - a[j, 1], a[later, 2] - a[j, 2]) <= tol
                nxt = np.searchsorted(a[:, 0], end + 1e-9)
                if nxt < len(a):
                    px = np.interp(end, a[:, 0], a[:, 1])
                    py = np.interp(end, a[:, 0], a[:, 2])
                    stays = math.hypot(px - a[j, 1], py - a[j, 2]) <= tol
                else:
                    stays = True
                if still.all() and stays:
                    found = j
                    break
            if found < 0:
                errors.append(
                    f"robot {i}: does not reach goal {k} (in order, staying {dwells[i][k]:g} s)"
                )
                break
            cur_t = a[found, 0] + dwells[i][k]
            cur_k = found
        if not tests[-1](a[-1:, 1:])[0]:
            errors.append(f"robot {i}: does not end at its last goal")
    # robot-robot: sample all paths on one fine common time grid
    if m > 1:
        horizon = max(float(a[-1, 0]) for a in arrs)
        dt = float(np.min(radii)) / (float(np.max(speeds)) * samples_per_radius)
        grid_t = np.arange(0.0, horizon + dt, dt)
        tt = np.union1d(grid_t, np.concatenate([a[:, 0] for a in arrs]))
        xs = np.stack([np.interp(tt, a[:, 0], a[:, 1]) for a in arrs])
        ys = np.stack([np.interp(tt, a[:, 0], a[:, 2]) for a in arrs])
        for i in range(m):
            for j in range(i + 1, m):
                d = np.hypot(xs[i] - xs[j], ys[i] - ys[j])
                lim = radii[i] + radii[j] - tol
                if (d < lim).any():
                    k = int(np.argmin(d))
                    errors.append(
                        f"robots {i} and {j}: {d[k]:.6g} m apart at t={tt[k]:.6g} "
                        f"(< {radii[i] + radii[j]:.6g})"
                    )
    return errors
