"""Dynamic obstacles for SIPP: exact disc-vs-moving-disc contact windows and a spatial hash.

Higher-priority robots are stored as timed straight *segments*: on ``[t0, t1]`` a robot of
radius ``r`` is at ``p + (t - t0) * v``. A robot that has finished stays at its last point
forever (a segment with ``t1 = inf`` and ``v = 0``).

Two closed-form queries, both exact (no time discretisation):

* :func:`stand_window` - the open time interval during which a disc standing still at a point
  is closer than the contact distance ``R`` to a segment (one quadratic).
* :func:`move_window` - the open interval of *departure times* ``d`` for which a disc leaving
  a point at time ``d`` with constant velocity for ``tau`` seconds comes closer than ``R`` to
  a segment. The set of colliding ``(t, d)`` pairs is the intersection of an ellipse-like
  convex set (``|K + t W - d V| < R``) with a convex polygon (both motions active), so its
  projection on ``d`` is one interval, whose ends are among: the ellipse's extreme points in
  ``d``, and the ends of the polygon edges' chords inside the ellipse.

Touching (distance exactly ``R``) is allowed; the planner shrinks ``R`` by
:data:`CONTACT_SLACK` so that rounding never reports a touching pair as a collision.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from itertools import accumulate
from operator import itemgetter

import numpy as np

__all__ = [
    "CONTACT_SLACK",
    "Segment",
    "SegmentIndex",
    "move_window",
    "stand_window",
    "time_view",
]

INF = math.inf
CONTACT_SLACK = 1e-7
"""Metres subtracted from every contact distance (the validator's tolerance is larger)."""

_EPS_T = 1e-9

# (t0, t1, x0, y0, vx, vy, radius, xmin, xmax, ymin, ymax)
Segment = tuple[float, float, float, float, float, float, float, float, float, float, float]
# (segments sorted by t0, their t0s, running max of their t1s): see time_view
TimeView = tuple[list[Segment], list[float], list[float]]


def make_segment(
    t0: float, t1: float, x0: float, y0: float, x1: float, y1: float, radius: float
) -> Segment:
    """Segment from ``(x0, y0)`` at ``t0`` to ``(x1, y1)`` at ``t1`` (``t1 = inf``: standing)."""
    if t1 == INF or t1 - t0 <= 0.0:
        vx = vy = 0.0
    else:
        vx = (x1 - x0) / (t1 - t0)
        vy = (y1 - y0) / (t1 - t0)
    return (
        t0,
        t1,
        x0,
        y0,
        vx,
        vy,
        radius,
        min(x0, x1),
        max(x0, x1),
        min(y0, y1),
        max(y0, y1),
    )


def stand_window(cx: float, cy: float, r2: float, seg: Segment) -> tuple[float, float] | None:
    """Open time interval when a disc standing at ``(cx, cy)`` touches ``seg`` closer than R.

    Parameters
    ----------
    cx, cy : float
        Standing point.
    r2 : float
        Squared contact distance ``R**2``.
    seg : Segment

    Returns
    -------
    tuple or None
        ``(lo, hi)`` with ``lo < hi``, or ``None`` when they never come closer than ``R``.
    """
    t0, t1, px, py, vx, vy = seg[0], seg[1], seg[2], seg[3], seg[4], seg[5]
    dx = px - cx
    dy = py - cy
    c = dx * dx + dy * dy - r2
    a = vx * vx + vy * vy
    if a == 0.0:
        return (t0, t1) if c < 0.0 else None
    b = dx * vx + dy * vy
    disc = b * b - a * c
    if disc <= 0.0:
        return None
    sq = math.sqrt(disc)
    lo = t0 + (-b - sq) / a
    hi = t0 + (-b + sq) / a
    if lo < t0:
        lo = t0
    if hi > t1:
        hi = t1
    if hi - lo <= _EPS_T:
        return None
    return (lo, hi)


def _chord(
    ax: float,
    ay: float,
    bx: float,
    by: float,
    r2: float,
    dlo: float,
    dhi: float,
    out: list[float],
) -> None:
    """Append the ends of ``{d in [dlo, dhi] : |A - d B|^2 < R^2}`` to ``out``."""
    if dhi < dlo:
        return
    bb = bx * bx + by * by
    aa = ax * ax + ay * ay - r2
    if bb == 0.0:
        if aa < 0.0:
            out.append(dlo)
            out.append(dhi)
        return
    ab = ax * bx + ay * by
    disc = ab * ab - bb * aa
    if disc <= 0.0:
        return
    sq = math.sqrt(disc)
    lo = (ab - sq) / bb
    hi = (ab + sq) / bb
    if lo < dlo:
        lo = dlo
    if hi > dhi:
        hi = dhi
    if lo < hi:
        out.append(lo)
        out.append(hi)


def move_window(
    ux: float,
    uy: float,
    vx_: float,
    vy_: float,
    tau: float,
    r2: float,
    seg: Segment,
) -> tuple[float, float] | None:
    """Open interval of departure times that make a straight move collide with ``seg``.

    The moving disc is at ``(ux, uy) + (t - d) * (vx_, vy_)`` for ``t in [d, d + tau]``.

    Parameters
    ----------
    ux, uy : float
        Departure point.
    vx_, vy_ : float
        Velocity of the move (m/s).
    tau : float
        Duration of the move (s), > 0.
    r2 : float
        Squared contact distance.
    seg : Segment

    Returns
    -------
    tuple or None
        ``(lo, hi)``: every departure ``d`` with ``lo < d < hi`` collides; ``None`` if none do.
    """
    t0, t1, px, py, svx, svy = seg[0], seg[1], seg[2], seg[3], seg[4], seg[5]
    if t1 == INF:
        # The other robot stands still at p from t0 on: only the geometry of our move matters.
        ex = ux - px
        ey = uy - py
        a = vx_ * vx_ + vy_ * vy_
        c = ex * ex + ey * ey - r2
        if a == 0.0:
            return (t0 - tau, INF) if c < 0.0 else None
        b = ex * vx_ + ey * vy_
        disc = b * b - a * c
        if disc <= 0.0:
            return None
        sq = math.sqrt(disc)
        hi = (-b + sq) / a
        lo = (-b - sq) / a
        if hi > tau:
            hi = tau
        if lo < 0.0:
            lo = 0.0
        if hi - lo <= _EPS_T:
            return None
        return (t0 - hi, INF)
    # General case: relative offset at absolute time t is K + t W - d V.
    kx = ux - px + t0 * svx
    ky = uy - py + t0 * svy
    wx = vx_ - svx
    wy = vy_ - svy
    cands: list[float] = []
    # Edges of the parallelogram {d <= t <= d + tau, t0 <= t <= t1} as lines in d.
    # t = d:        A = K,            B = V - W = v
    _chord(kx, ky, svx, svy, r2, t0, t1, cands)
    # t = d + tau:  A = K + tau W,    B = v
    _chord(kx + tau * wx, ky + tau * wy, svx, svy, r2, t0 - tau, t1 - tau, cands)
    # t = t0:       A = K + t0 W,     B = V
    _chord(kx + t0 * wx, ky + t0 * wy, vx_, vy_, r2, t0 - tau, t0, cands)
    # t = t1:       A = K + t1 W,     B = V
    _chord(kx + t1 * wx, ky + t1 * wy, vx_, vy_, r2, t1 - tau, t1, cands)
    # Extreme points of the ellipse in d (where d/dt of the distance vanishes).
    ww = wx * wx + wy * wy
    if ww > 0.0:
        kw = (kx * wx + ky * wy) / ww
        vw = (vx_ * wx + vy_ * wy) / ww
        kpx = kx - kw * wx
        kpy = ky - kw * wy
        vpx = vx_ - vw * wx
        vpy = vy_ - vw * wy
        aa = vpx * vpx + vpy * vpy
        if aa > 1e-18:
            bb = kpx * vpx + kpy * vpy
            cc = kpx * kpx + kpy * kpy - r2
            disc = bb * bb - aa * cc
            if disc > 0.0:
                sq = math.sqrt(disc)
                for d in ((bb - sq) / aa, (bb + sq) / aa):
                    t = d * vw - kw
                    if t0 <= t <= t1 and d <= t <= d + tau:
                        cands.append(d)
    if not cands:
        return None
    lo = min(cands)
    hi = max(cands)
    if hi - lo <= _EPS_T:
        return None
    return (lo, hi)


def move_window_end(
    ux: float,
    uy: float,
    vx_: float,
    vy_: float,
    tau: float,
    r2: float,
    seg: Segment,
) -> float:
    """End of :func:`move_window`'s interval, or ``-inf`` where it returns ``None``.

    Same arithmetic as :func:`move_window` (so the same floats), with the four chord
    computations inlined and no candidate list: the earliest-departure search only needs how
    long a colliding departure must be postponed.
    """
    t1 = seg[1]
    if t1 == INF:
        win = move_window(ux, uy, vx_, vy_, tau, r2, seg)
        return -INF if win is None else win[1]
    t0, _t1, px, py, svx, svy = seg[:6]
    kx = ux - px + t0 * svx
    ky = uy - py + t0 * svy
    wx = vx_ - svx
    wy = vy_ - svy
    lo = INF
    hi = -INF
    # The four parallelogram edges as chords {d in [dlo, dhi] : |A - d B|^2 < R^2}
    # (see _chord): edges t = d and t = d + tau share B = seg velocity, t = t0 and t = t1
    # share B = our velocity.
    bb = svx * svx + svy * svy
    for ax, ay, dlo, dhi in (
        (kx, ky, t0, t1),
        (kx + tau * wx, ky + tau * wy, t0 - tau, t1 - tau),
    ):
        if dhi < dlo:
            continue
        aa = ax * ax + ay * ay - r2
        if bb == 0.0:
            if aa < 0.0:
                if dlo < lo:
                    lo = dlo
                if dhi > hi:
                    hi = dhi
            continue
        ab = ax * svx + ay * svy
        disc = ab * ab - bb * aa
        if disc <= 0.0:
            continue
        sq = math.sqrt(disc)
        clo = (ab - sq) / bb
        chi = (ab + sq) / bb
        if clo < dlo:
            clo = dlo
        if chi > dhi:
            chi = dhi
        if clo < chi:
            if clo < lo:
                lo = clo
            if chi > hi:
                hi = chi
    bb = vx_ * vx_ + vy_ * vy_
    for ax, ay, dlo, dhi in (
        (kx + t0 * wx, ky + t0 * wy, t0 - tau, t0),
        (kx + t1 * wx, ky + t1 * wy, t1 - tau, t1),
    ):
        if dhi < dlo:
            continue
        aa = ax * ax + ay * ay - r2
        if bb == 0.0:
            if aa < 0.0:
                if dlo < lo:
                    lo = dlo
                if dhi > hi:
                    hi = dhi
            continue
        ab = ax * vx_ + ay * vy_
        disc = ab * ab - bb * aa
        if disc <= 0.0:
            continue
        sq = math.sqrt(disc)
        clo = (ab - sq) / bb
        chi = (ab + sq) / bb
        if clo < dlo:
            clo = dlo
        if chi > dhi:
            chi = dhi
        if clo < chi:
            if clo < lo:
                lo = clo
            if chi > hi:
                hi = chi
    ww = wx * wx + wy * wy
    if ww > 0.0:
        kw = (kx * wx + ky * wy) / ww
        vw = (vx_ * wx + vy_ * wy) / ww
        kpx = kx - kw * wx
        kpy = ky - kw * wy
        vpx = vx_ - vw * wx
        vpy = vy_ - vw * wy
        aa = vpx * vpx + vpy * vpy
        if aa > 1e-18:
            bb = kpx * vpx + kpy * vpy
            cc = kpx * kpx + kpy * kpy - r2
            disc = bb * bb - aa * cc
            if disc > 0.0:
                sq = math.sqrt(disc)
                for d in ((bb - sq) / aa, (bb + sq) / aa):
                    t = d * vw - kw
                    if t0 <= t <= t1 and d <= t <= d + tau:
                        if d < lo:
                            lo = d
                        if d > hi:
                            hi = d
    if hi < lo or hi - lo <= _EPS_T:
        return -INF
    return hi


class SegmentIndex:
    """Spatial hash of timed segments (higher-priority robots), queried by bounding box.

    Parameters
    ----------
    bucket : float
        Side of a hash bucket in metres.
    pad : float
        Every segment is registered in all buckets its bounding box, grown by ``pad``, touches
        (use the largest contact distance so that a query for a point finds every segment that
        can come within contact of it).
    hashed : bool, default True
        Keep the buckets. ``False``: only :attr:`segments` (and :meth:`by_time`) are kept, for
        the compiled search, which rebuilds the same buckets from the segments itself; the
        spatial queries (``near_*``) then raise ``ValueError``.
    """

    def __init__(self, bucket: float, pad: float, hashed: bool = True) -> None:
        if not (bucket > 0):
            raise ValueError(f"bucket must be > 0, got {bucket!r}")
        self.bucket = float(bucket)
        self.pad = float(pad)
        self.hashed = bool(hashed)
        # Purely spatial buckets: the searches test time spans exactly themselves, which is
        # cheaper than keeping space-time buckets up to date for the few short-move queries.
        self._cells: dict[tuple[int, int], list[Segment]] = {}
        self.segments: list[Segment] = []
        self._by_time: TimeView | None = None
        # Unhashed: the segments also as rows of a float array (same order), for the kernel.
        self._rows = np.empty((0 if hashed else 64, 11))
        self._n = 0

    def copy(self) -> SegmentIndex:
        """An independent index holding the same segments (segments are shared, immutable)."""
        out = SegmentIndex(self.bucket, self.pad, self.hashed)
        out._cells = {k: list(v) for k, v in self._cells.items()}
        out.segments = list(self.segments)
        out._rows = self._rows.copy()
        out._n = self._n
        return out

    def rows(self) -> np.ndarray:
        """:attr:`segments` as an ``(n, 11)`` float64 array (a read-only view; same order)."""
        if self.hashed:
            out = np.asarray(self.segments, dtype=np.float64).reshape(-1, 11)
        else:
            out = self._rows[: self._n]
        out = out.view()
        out.setflags(write=False)
        return out

    def near_point_during(self, x: float, y: float, t0: float, t1: float) -> Sequence[Segment]:
        """Segments whose padded box may contain ``(x, y)`` and whose time span meets
        ``[t0, t1]`` (callers still test times exactly)."""
        return [
            s for s in self.near_point(x, y) if s[0] <= t1 and s[1] >= t0
        ]

    def add(self, seg: Segment) -> None:
        """Register one segment."""
        if not self.hashed:
            if self._n == self._rows.shape[0]:
                grown = np.empty((2 * self._rows.shape[0], 11))
                grown[: self._n] = self._rows[: self._n]
                self._rows = grown
            self._rows[self._n] = seg
            self._n += 1
            self.segments.append(seg)
            self._by_time = None
            return
        inv = 1.0 / self.bucket
        p = self.pad
        i0 = math.floor((seg[7] - p) * inv)
        i1 = math.floor((seg[8] + p) * inv)
        j0 = math.floor((seg[9] - p) * inv)
        j1 = math.floor((seg[10] + p) * inv)
        cells = self._cells
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                key = (i, j)
                lst = cells.get(key)
                if lst is None:
                    cells[key] = [seg]
                else:
                    lst.append(seg)
        self.segments.append(seg)
        self._by_time = None

    def remove(self, seg: Segment) -> None:
        """Unregister a segment added earlier (the very same tuple object)."""
        inv = 1.0 / self.bucket
        p = self.pad
        i0 = math.floor((seg[7] - p) * inv)
        i1 = math.floor((seg[8] + p) * inv)
        j0 = math.floor((seg[9] - p) * inv)
        j1 = math.floor((seg[10] + p) * inv)

        def drop(lst: list[Segment] | None) -> int:
            if lst is not None:
                for n, s in enumerate(lst):
                    if s is seg:
                        del lst[n]
                        return n
            return -1

        if self.hashed:
            for i in range(i0, i1 + 1):
                for j in range(j0, j1 + 1):
                    drop(self._cells.get((i, j)))
        k = drop(self.segments)
        if not self.hashed and k >= 0:
            self._rows[k : self._n - 1] = self._rows[k + 1 : self._n]
            self._n -= 1
        self._by_time = None

    def extend(self, segs: Iterable[Segment]) -> None:
        """Register several segments."""
        for s in segs:
            self.add(s)

    def by_time(self) -> tuple[TimeView, TimeView]:
        """Every segment, for queries selected by time rather than by place (cached until the
        next :meth:`add` / :meth:`remove`).

        Returns two disjoint ``(segments, t0s, t1max)`` views whose union is
        :attr:`segments`: the segments lasting at most :data:`SHORT_SPAN` seconds, then the
        longer ones (waits, final rests). Each is sorted by start time, with the start times
        and the running maximum of the end times, so the segments whose time span can meet
        ``[ta, tb]`` form the slice ``[bisect_right(t1max, ta), bisect_left(t0s, tb))``.
        Splitting keeps the running maximum of the short view close to its start times.
        """
        view = self._by_time
        if view is None:
            short: list[Segment] = []
            long_: list[Segment] = []
            for s in self.segments:
                (short if s[1] - s[0] <= SHORT_SPAN else long_).append(s)
            view = (time_view(short), time_view(long_))
            self._by_time = view
        return view

    def near_point(self, x: float, y: float) -> Sequence[Segment]:
        """Segments whose padded bounding box may contain ``(x, y)``."""
        if not self.hashed:
            raise ValueError("near_point needs a SegmentIndex built with hashed=True")
        inv = 1.0 / self.bucket
        return self._cells.get((math.floor(x * inv), math.floor(y * inv)), _EMPTY)

    def near_line(
        self, ax: float, ay: float, bx: float, by: float, spacing: float = 0.0
    ) -> Sequence[Segment]:
        """Segments whose padded bounding box may meet the segment ``ab`` (deduplicated).

        Walks the buckets that ``ab`` crosses (a grid traversal, Amanatides & Woo), so every
        segment that comes within ``pad`` of some point of ``ab`` is returned and a long
        diagonal query touches ``O(length / bucket)`` buckets instead of its bounding box.
        ``spacing`` is accepted for backward compatibility and ignored (the walk is exact).
        """
        if not self.hashed:
            raise ValueError("near_line needs a SegmentIndex built with hashed=True")
        inv = 1.0 / self.bucket
        fx = ax * inv
        fy = ay * inv
        gx = bx * inv
        gy = by * inv
        i = math.floor(fx)
        j = math.floor(fy)
        i1 = math.floor(gx)
        j1 = math.floor(gy)
        cells = self._cells
        if i == i1 and j == j1:
            return cells.get((i, j), _EMPTY)
        dx = gx - fx
        dy = gy - fy
        if dx > 0.0:
            si, tdx = 1, 1.0 / dx
            tmx = (i + 1 - fx) * tdx
        elif dx < 0.0:
            si, tdx = -1, -1.0 / dx
            tmx = (fx - i) * tdx
        else:
            si, tdx, tmx = 0, INF, INF
        if dy > 0.0:
            sj, tdy = 1, 1.0 / dy
            tmy = (j + 1 - fy) * tdy
        elif dy < 0.0:
            sj, tdy = -1, -1.0 / dy
            tmy = (fy - j) * tdy
        else:
            sj, tdy, tmy = 0, INF, INF
        # Deduplicate by identity; dict.update over zip(map(id, ...)) runs the loop in C and
        # keeps first-seen order, like assigning found[id(s)] = s one by one.
        found: dict[int, Segment] = {}
        get = cells.get
        upd = found.update
        lst = get((i, j))
        if lst:
            upd(zip(map(id, lst), lst, strict=True))
        for _ in range(abs(i1 - i) + abs(j1 - j)):
            if j == j1 or (i != i1 and tmx < tmy):
                i += si
                tmx += tdx
            else:
                j += sj
                tmy += tdy
            lst = get((i, j))
            if lst:
                upd(zip(map(id, lst), lst, strict=True))
        return list(found.values())

    def near_box(
        self, xmin: float, xmax: float, ymin: float, ymax: float
    ) -> Sequence[Segment]:
        """Segments whose padded bounding box may meet the box (deduplicated)."""
        if not self.hashed:
            raise ValueError("near_box needs a SegmentIndex built with hashed=True")
        inv = 1.0 / self.bucket
        i0 = math.floor(xmin * inv)
        i1 = math.floor(xmax * inv)
        j0 = math.floor(ymin * inv)
        j1 = math.floor(ymax * inv)
        cells = self._cells
        if i0 == i1 and j0 == j1:
            return cells.get((i0, j0), _EMPTY)
        seen: set[int] = set()
        out: list[Segment] = []
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                for s in cells.get((i, j), _EMPTY):
                    k = id(s)
                    if k not in seen:
                        seen.add(k)
                        out.append(s)
        return out


_EMPTY: tuple[Segment, ...] = ()

SHORT_SPAN = 2.5
"""Seconds; segments lasting longer go to the second view of :meth:`SegmentIndex.by_time`."""

_by_t0 = itemgetter(0)


def time_view(segs: Iterable[Segment]) -> TimeView:
    """``(segments sorted by start time, their start times, running max of their end times)``.

    The segments whose time span can meet ``[ta, tb]`` (``t1 > ta`` and ``t0 < tb``) all lie
    in the slice ``[bisect_right(t1max, ta), bisect_left(t0s, tb))`` (callers still test each).
    """
    srt = sorted(segs, key=_by_t0)
    return srt, [q[0] for q in srt], list(accumulate([q[1] for q in srt], max))
