"""numba-compiled search of :func:`maner_env.planning.sipp.sipp` (imported on first use).

:func:`search` runs the same search as the pure-Python loop of ``sipp`` (same queue keys and
tie-breaks, same node order, same arithmetic: ``math.hypot`` is CPython's algorithm, see
:func:`py_hypot`), so it returns the same plans. The Python side (``sipp``) still resolves the
special locations (off-centre starts and point goals), the heuristic and the path
reconstruction; this module gets flat arrays:

* ``xs, ys`` - every location's coordinates (cell centres, then the special points);
* ``indptr, indices, gdata`` - the grid graph for the robot's radius (CSR over cells) and
  ``ext_ptr, ext_v, ext_d`` the extra links of the special points (CSR over locations);
* ``h_all`` - ``(legs, locations)`` heuristic, ``goal_mask`` - ``(legs, locations)`` goal sets;
* ``segs`` - the higher-priority robots' segments (``(n, 11)``: ``make_segment`` fields), with
  the spatial hash's bucket side and pad: the hash and its time views (``SegmentIndex.add``,
  ``SegmentIndex.by_time``, ``time_view``) are rebuilt here from the segments, with the same
  bucket keys, so every query sees the same segment sets.

Differences from the Python loop: the wall-clock limit is checked every 64 units of work
instead of every 4, on ``clock_gettime(CLOCK_MONOTONIC)`` (a search that runs out of time
stops a few microseconds later); nothing else. POSIX only (Linux, macOS): elsewhere
``MANER_NUMBA=0``.
"""

from __future__ import annotations

import heapq
import math
import sys

import numba
import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic
from numba.typed import Dict

INF = math.inf
_EPS = 1e-9
_EPS_T = 1e-9
SHORT_SPAN = 2.5  # constraints.SHORT_SPAN (checked by the tests)

# Result codes of search().
FOUND = 0
NO_PATH = 1
EXPANSIONS = 2
TIME_UP = 3
START_BLOCKED = 4
UNREACHABLE = 5

_DBL_MIN = 2.2250738585072014e-308


@njit(cache=True, inline="always")
def _dl_mul(x: float, y: float) -> tuple[float, float]:
    # Dekker's exact product (CPython's dl_mul).
    t = x * 134217729.0
    xh = t - (t - x)
    xl = x - xh
    t = y * 134217729.0
    yh = t - (t - y)
    yl = y - yh
    p = xh * yh
    q = xh * yl + xl * yh
    z = p + q
    zz = p - z + q + xl * yl
    return z, zz


@njit(cache=True)
def py_hypot(a: float, b: float) -> float:
    """``math.hypot(a, b)`` bit for bit as CPython computes it (``vector_norm``; numba's own
    ``math.hypot`` is libm's, which differs in the last bit for about 1 input in 200)."""
    a = abs(a)
    b = abs(b)
    mx = a if a > b else b
    if math.isinf(mx):
        return mx
    if math.isnan(a) or math.isnan(b):
        return math.nan
    if mx == 0.0:
        return mx
    _m, e = math.frexp(mx)
    if e < -1023:
        return _DBL_MIN * py_hypot(a / _DBL_MIN, b / _DBL_MIN)
    scale = math.ldexp(1.0, -e)
    csum = 1.0
    frac1 = 0.0
    frac2 = 0.0
    x = a * scale
    hi, lo = _dl_mul(x, x)
    s = csum + hi
    z = s - csum
    csum = s
    frac1 += lo
    frac2 += hi - z
    x = b * scale
    hi, lo = _dl_mul(x, x)
    s = csum + hi
    z = s - csum
    csum = s
    frac1 += lo
    frac2 += hi - z
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _dl_mul(-h, h)
    s = csum + hi
    z = s - csum
    csum = s
    frac1 += lo
    frac2 += hi - z
    x = csum - 1.0 + (frac1 + frac2)
    h += x / (2.0 * h)
    return h / scale


@intrinsic
def _clock_gettime(typingctx, clock, buf):
    """``clock_gettime(clock, buf.ctypes)`` (POSIX), called by symbol name so that the
    compiled code stays cacheable (a ctypes pointer would not be)."""
    sig = types.int32(clock, buf)

    def codegen(context, builder, signature, args):
        arr = context.make_array(signature.args[1])(context, builder, value=args[1])
        ptr = builder.bitcast(arr.data, ir.IntType(8).as_pointer())
        clk = builder.trunc(args[0], ir.IntType(32))
        fnty = ir.FunctionType(ir.IntType(32), [ir.IntType(32), ir.IntType(8).as_pointer()])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "clock_gettime")
        return builder.call(fn, [clk, ptr])

    return sig, codegen


CLOCK_MONOTONIC = 6 if sys.platform == "darwin" else 1


@njit(cache=True)
def now(clock: int) -> float:
    """Monotonic clock in seconds (``sipp`` converts its deadline to this clock)."""
    buf = np.zeros(2, np.int64)
    _clock_gettime(clock, buf)
    return buf[0] + buf[1] * 1e-9


# ---------------------------------------------------------------------------- segment views
@njit(cache=True)
def _grow(segs: np.ndarray, rel: float) -> np.ndarray:
    """sipp's ``grown``: fields 6-12 = rr, box grown by rr, rr * rr, squared speed."""
    n = segs.shape[0]
    g = np.empty((n, 13))
    for k in range(n):
        rr = rel + segs[k, 6]
        for f in range(6):
            g[k, f] = segs[k, f]
        g[k, 6] = rr
        g[k, 7] = segs[k, 7] - rr
        g[k, 8] = segs[k, 8] + rr
        g[k, 9] = segs[k, 9] - rr
        g[k, 10] = segs[k, 10] + rr
        g[k, 11] = rr * rr
        g[k, 12] = segs[k, 4] * segs[k, 4] + segs[k, 5] * segs[k, 5]
    return g


@njit(cache=True)
def _views(segs: np.ndarray, bucket: float, pad: float, xs: np.ndarray, ys: np.ndarray):
    """Spatial-hash buckets as time views, each location's bucket view, the two global views.

    Returns ``(view_ptr, view_seg, view_t0, view_t1max, loc_view, g_lo, g_hi, btab)``: view
    ``k`` holds segment rows ``view_seg[view_ptr[k]:view_ptr[k+1]]`` sorted by start time, their
    start times and the running maximum of their end times; ``loc_view[loc]`` is the view of
    the location's bucket (``-1``: empty bucket); views ``g_lo .. g_hi - 1`` are the non-empty
    ones of ``SegmentIndex.by_time`` (short segments, then long ones); ``btab`` is
    ``[imin, jmin, ni, nj]`` followed by the bucket table (view per bucket ``(i, j)`` at
    ``(i - imin) * nj + (j - jmin)``, ``-1`` when empty).
    """
    n = segs.shape[0]
    inv = 1.0 / bucket
    p = pad
    n_loc = xs.shape[0]
    loc_view = np.full(n_loc, -1, np.int64)
    if n == 0:
        z = np.zeros(1, np.int64)
        return (z, np.zeros(0, np.int64), np.zeros(0), np.zeros(0), loc_view, 0, 0,
                np.zeros(4, np.int64))
    i0 = np.empty(n, np.int64)
    i1 = np.empty(n, np.int64)
    j0 = np.empty(n, np.int64)
    j1 = np.empty(n, np.int64)
    for k in range(n):
        i0[k] = math.floor((segs[k, 7] - p) * inv)
        i1[k] = math.floor((segs[k, 8] + p) * inv)
        j0[k] = math.floor((segs[k, 9] - p) * inv)
        j1[k] = math.floor((segs[k, 10] + p) * inv)
    imin = i0.min()
    jmin = j0.min()
    ni = i1.max() - imin + 1
    nj = j1.max() - jmin + 1
    count = np.zeros(ni * nj + 1, np.int64)
    for k in range(n):
        for i in range(i0[k], i1[k] + 1):
            for j in range(j0[k], j1[k] + 1):
                count[(i - imin) * nj + (j - jmin) + 1] += 1
    start = np.cumsum(count)
    members = np.empty(start[-1], np.int64)
    fill = start[:-1].copy()
    for k in range(n):
        for i in range(i0[k], i1[k] + 1):
            for j in range(j0[k], j1[k] + 1):
                c = (i - imin) * nj + (j - jmin)
                members[fill[c]] = k
                fill[c] += 1
    table = np.full(ni * nj, -1, np.int64)
    n_views = 0
    for c in range(ni * nj):
        if start[c + 1] > start[c]:
            table[c] = n_views
            n_views += 1
    short = 0
    for k in range(n):
        if segs[k, 1] - segs[k, 0] <= SHORT_SPAN:
            short += 1
    g_lo = n_views
    n_views += (1 if short > 0 else 0) + (1 if short < n else 0)
    total = members.shape[0] + n
    view_ptr = np.zeros(n_views + 1, np.int64)
    view_seg = np.empty(total, np.int64)
    pos = 0
    v = 0
    for c in range(ni * nj):
        a = start[c]
        b = start[c + 1]
        if b > a:
            grp = members[a:b]
            order = np.argsort(segs[grp, 0], kind="mergesort")
            for q in range(b - a):
                view_seg[pos + q] = grp[order[q]]
            pos += b - a
            v += 1
            view_ptr[v] = pos
    for want_short in (True, False):
        cnt = 0
        for k in range(n):
            if (segs[k, 1] - segs[k, 0] <= SHORT_SPAN) == want_short:
                cnt += 1
        if cnt == 0:
            continue
        grp = np.empty(cnt, np.int64)
        q = 0
        for k in range(n):
            if (segs[k, 1] - segs[k, 0] <= SHORT_SPAN) == want_short:
                grp[q] = k
                q += 1
        order = np.argsort(segs[grp, 0], kind="mergesort")
        for q in range(cnt):
            view_seg[pos + q] = grp[order[q]]
        pos += cnt
        v += 1
        view_ptr[v] = pos
    view_t0 = np.empty(pos)
    view_t1max = np.empty(pos)
    for w in range(n_views):
        run = -INF
        for q in range(view_ptr[w], view_ptr[w + 1]):
            s = view_seg[q]
            view_t0[q] = segs[s, 0]
            t1 = segs[s, 1]
            if t1 > run:
                run = t1
            view_t1max[q] = run
    for loc in range(n_loc):
        i = math.floor(xs[loc] * inv) - imin
        j = math.floor(ys[loc] * inv) - jmin
        if 0 <= i < ni and 0 <= j < nj:
            loc_view[loc] = table[i * nj + j]
    btab = np.empty(4 + ni * nj, np.int64)
    btab[0] = imin
    btab[1] = jmin
    btab[2] = ni
    btab[3] = nj
    btab[4:] = table
    return view_ptr, view_seg[:pos], view_t0, view_t1max, loc_view, g_lo, n_views, btab


# ---------------------------------------------------------------------------- windows
@njit(cache=True)
def _move_window_inf_end(ux, uy, vx_, vy_, tau, r2, px, py) -> float:
    # constraints.move_window for a standing segment (t1 = inf): its end is inf, or -inf
    # where it returns None.
    ex = ux - px
    ey = uy - py
    a = vx_ * vx_ + vy_ * vy_
    c = ex * ex + ey * ey - r2
    if a == 0.0:
        return INF if c < 0.0 else -INF
    b = ex * vx_ + ey * vy_
    disc = b * b - a * c
    if disc <= 0.0:
        return -INF
    sq = math.sqrt(disc)
    hi = (-b + sq) / a
    lo = (-b - sq) / a
    if hi > tau:
        hi = tau
    if lo < 0.0:
        lo = 0.0
    if hi - lo <= _EPS_T:
        return -INF
    return INF


@njit(cache=True)
def _window_end(ux, uy, vx_, vy_, tau, r2, g, s) -> float:
    """constraints.move_window_end (same arithmetic) for grown segment row ``s``."""
    t1 = g[s, 1]
    if t1 == INF:
        return _move_window_inf_end(ux, uy, vx_, vy_, tau, r2, g[s, 2], g[s, 3])
    t0 = g[s, 0]
    px = g[s, 2]
    py = g[s, 3]
    svx = g[s, 4]
    svy = g[s, 5]
    kx = ux - px + t0 * svx
    ky = uy - py + t0 * svy
    wx = vx_ - svx
    wy = vy_ - svy
    lo = INF
    hi = -INF
    bb = svx * svx + svy * svy
    for e in range(2):
        if e == 0:
            ax = kx
            ay = ky
            dlo = t0
            dhi = t1
        else:
            ax = kx + tau * wx
            ay = ky + tau * wy
            dlo = t0 - tau
            dhi = t1 - tau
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
    for e in range(2):
        if e == 0:
            ax = kx + t0 * wx
            ay = ky + t0 * wy
            dlo = t0 - tau
            dhi = t0
        else:
            ax = kx + t1 * wx
            ay = ky + t1 * wy
            dlo = t1 - tau
            dhi = t1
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
                for e in range(2):
                    d = (bb - sq) / aa if e == 0 else (bb + sq) / aa
                    t = d * vw - kw
                    if t0 <= t <= t1 and d <= t <= d + tau:
                        if d < lo:
                            lo = d
                        if d > hi:
                            hi = d
    if hi < lo or hi - lo <= _EPS_T:
        return -INF
    return hi


@njit(cache=True)
def _intervals(loc, xs, ys, g, loc_view, view_ptr, view_seg, iv_off, iv_cnt, iv_s, iv_e):
    """Safe intervals of ``loc`` appended to ``iv_s/iv_e`` (sipp's ``intervals``)."""
    if iv_off[loc] >= 0:
        return
    x = xs[loc]
    y = ys[loc]
    w = loc_view[loc]
    lo_l = [0.0]
    hi_l = [0.0]
    lo_l.pop()
    hi_l.pop()
    if w >= 0:
        for q in range(view_ptr[w], view_ptr[w + 1]):
            s = view_seg[q]
            xlo = g[s, 7]
            xhi = g[s, 8]
            ylo = g[s, 9]
            yhi = g[s, 10]
            if xlo > x or xhi < x or ylo > y or yhi < y:
                continue
            t0 = g[s, 0]
            t1 = g[s, 1]
            dx = g[s, 2] - x
            dy = g[s, 3] - y
            c = dx * dx + dy * dy - g[s, 11]
            a = g[s, 12]
            if a == 0.0:
                if c < 0.0:
                    lo_l.append(t0)
                    hi_l.append(t1)
                continue
            b = dx * g[s, 4] + dy * g[s, 5]
            disc = b * b - a * c
            if disc <= 0.0:
                continue
            sq = math.sqrt(disc)
            lo = t0 + (-b - sq) / a
            hi = t0 + (-b + sq) / a
            if lo < t0:
                lo = t0
            if hi > t1:
                hi = t1
            if hi - lo <= _EPS_T:
                continue
            lo_l.append(lo)
            hi_l.append(hi)
    iv_off[loc] = len(iv_s)
    nw = len(lo_l)
    if nw == 0:
        iv_s.append(0.0)
        iv_e.append(INF)
        iv_cnt[loc] = 1
        return
    los = np.empty(nw)
    his = np.empty(nw)
    for k in range(nw):
        los[k] = lo_l[k]
        his[k] = hi_l[k]
    # (lo, hi) tuple sort; windows with equal lo merge the same in any order.
    order = np.argsort(los, kind="mergesort")
    cur = 0.0
    cnt = 0
    for k in range(nw):
        lo = los[order[k]]
        hi = his[order[k]]
        if lo > cur + _EPS:
            iv_s.append(cur)
            iv_e.append(lo)
            cnt += 1
        if hi > cur:
            cur = hi
    if cur < INF:
        iv_s.append(cur)
        iv_e.append(INF)
        cnt += 1
    iv_cnt[loc] = cnt


@njit(cache=True)
def _earliest(ux, uy, vx, vy, tau, d, dhi, wids, nw, g, view_ptr, view_seg, view_t0,
              view_t1max) -> float:
    """sipp's ``earliest``: earliest collision-free departure in ``[d, dhi]`` over the views
    ``wids[:nw]`` (a segment met in two views counts once more, which cannot change a
    maximum)."""
    if nw == 0:
        return d if d <= dhi else INF
    ex = ux + vx * tau
    ey = uy + vy * tau
    if ux <= ex:
        xmin = ux
        xmax = ex
    else:
        xmin = ex
        xmax = ux
    if uy <= ey:
        ymin = uy
        ymax = ey
    else:
        ymin = ey
        ymax = uy
    while d <= dhi:
        tend = d + tau
        nd = d
        for wi in range(nw):
            w = wids[wi]
            a0 = view_ptr[w]
            a1 = view_ptr[w + 1]
            lo = a0 + np.searchsorted(view_t1max[a0:a1], d, side="right")
            hi = a0 + np.searchsorted(view_t0[a0:a1], tend, side="left")
            for q in range(lo, hi):
                s = view_seg[q]
                t0 = g[s, 0]
                t1 = g[s, 1]
                if t1 <= d:
                    continue
                if g[s, 7] > xmax or g[s, 8] < xmin or g[s, 9] > ymax or g[s, 10] < ymin:
                    continue
                svx = g[s, 4]
                svy = g[s, 5]
                rr2 = g[s, 11]
                ta = t0 if t0 > d else d
                tb = t1 if t1 < tend else tend
                ax_ = ux - d * vx - g[s, 2] + t0 * svx
                ay_ = uy - d * vy - g[s, 3] + t0 * svy
                wx = vx - svx
                wy = vy - svy
                ww = wx * wx + wy * wy
                t = ta if ww == 0.0 else -(ax_ * wx + ay_ * wy) / ww
                if t < ta:
                    t = ta
                elif t > tb:
                    t = tb
                qx = ax_ + t * wx
                qy = ay_ + t * wy
                if qx * qx + qy * qy >= rr2:
                    continue
                we = _window_end(ux, uy, vx, vy, tau, rr2, g, s)
                if we > nd:
                    nd = we
        if nd == d:
            return d
        if nd == INF:
            return INF
        d = nd
    return INF


@njit(cache=True)
def _line_of_sight(a, b, xs, ys, clear, cs, h_, w_, radius, min_step) -> bool:
    """sipp's ``line_of_sight`` (sphere tracing over the clearance map)."""
    ax = xs[a]
    ay = ys[a]
    bx = xs[b]
    by = ys[b]
    length = py_hypot(bx - ax, by - ay)
    if length > 0.0:
        ux = (bx - ax) / length
        uy = (by - ay) / length
        s_ = 0.0
        while True:
            px = ax + ux * s_
            py = ay + uy * s_
            r = int(py // cs)
            c = int(px // cs)
            if r < 0 or c < 0 or r >= h_ or c >= w_:
                return False
            if s_ >= length:
                break
            k = r * w_ + c
            step = clear[k] - py_hypot(px - xs[k], py - ys[k]) - radius
            if step < min_step:
                return False
            s_ += step
            if s_ > length:
                s_ = length
    return True


# ---------------------------------------------------------------------------- search
@njit(cache=True)
def _grow_keys(best, closed, need):
    n = best.shape[0]
    while n < need:
        n *= 2
    b = np.full(n, INF)
    c = np.zeros(n, np.bool_)
    b[: best.shape[0]] = best
    c[: closed.shape[0]] = closed
    return b, c


@njit(cache=True)
def _arrivals(src, t_src, e_src, v, dist, out_j, out_t, xs, ys, inv_speed, step_max, g,
              loc_view, view_ptr, view_seg, view_t0, view_t1max, g_lo, g_hi, btab, inv, wids,
              iv_off, iv_cnt, iv_s, iv_e):
    """sipp's ``arrivals``: earliest arrival in each safe interval of ``v`` moving straight
    from ``src`` (appended to ``out_j``, ``out_t``).

    The segments a move is checked against: a grid move, its start's bucket (as in sipp); a
    long (any-angle) move, the buckets that cover its bounding box when they are at most 16
    (every segment whose grown box meets the move's box is registered in one of them, so the
    earliest departure is the same as over every segment), else every segment by time (as in
    sipp)."""
    tau = dist * inv_speed
    ux = xs[src]
    uy = ys[src]
    vx = (xs[v] - ux) / tau
    vy = (ys[v] - uy) / tau
    t_first = t_src + tau
    e_tau = e_src + tau
    _intervals(v, xs, ys, g, loc_view, view_ptr, view_seg, iv_off, iv_cnt, iv_s, iv_e)
    nw = 0
    if dist > step_max:
        ni = btab[2]
        nj = btab[3]
        i0 = max(math.floor(min(ux, xs[v]) * inv) - btab[0], 0)
        i1 = min(math.floor(max(ux, xs[v]) * inv) - btab[0], ni - 1)
        j0 = max(math.floor(min(uy, ys[v]) * inv) - btab[1], 0)
        j1 = min(math.floor(max(uy, ys[v]) * inv) - btab[1], nj - 1)
        if i1 >= i0 and j1 >= j0:
            if (i1 - i0 + 1) * (j1 - j0 + 1) <= 16:
                for i in range(i0, i1 + 1):
                    for j in range(j0, j1 + 1):
                        w = btab[4 + i * nj + j]
                        if w >= 0:
                            wids[nw] = w
                            nw += 1
            else:
                for w in range(g_lo, g_hi):
                    wids[nw] = w
                    nw += 1
    else:
        w = loc_view[src]
        if w >= 0:
            wids[0] = w
            nw = 1
    o = iv_off[v]
    for j in range(iv_cnt[v]):
        js = iv_s[o + j]
        je = iv_e[o + j]
        if je < t_first:
            continue
        if js > e_tau:
            break
        dlo = t_src if js - tau < t_src else js - tau
        dhi = e_src if e_src < je - tau else je - tau
        if dhi < dlo:
            continue
        d = _earliest(ux, uy, vx, vy, tau, dlo, dhi, wids, nw, g, view_ptr, view_seg,
                      view_t0, view_t1max)
        if d <= dhi:
            out_j.append(j)
            out_t.append(d + tau)


@njit(cache=True)
def search(xs, ys, ncell, indptr, indices, gdata, ext_ptr, ext_v, ext_d, h_all, goal_mask,
           dwell, segs, bucket, pad, clear, cs, h_, w_, radius, rel, inv_speed, any_angle,
           wgt, start_loc, exp0, max_exp, deadline, clock):
    """The SIPP search of ``sipp`` (see the module docstring).

    Returns ``(code, expansions, chain_loc, chain_g, chain_kind)``; the chain (root to goal
    node) is filled when ``code == FOUND``.
    """
    n_loc = xs.shape[0]
    n_legs = h_all.shape[0]
    g = _grow(segs, rel)
    view_ptr, view_seg, view_t0, view_t1max, loc_view, g_lo, g_hi, btab = _views(
        segs, bucket, pad, xs, ys)
    inv = 1.0 / bucket
    wids = np.empty(max(16, g_hi - g_lo), np.int64)
    iv_off = np.full(n_loc, -1, np.int64)
    iv_cnt = np.zeros(n_loc, np.int64)
    iv_s = [0.0]
    iv_e = [0.0]
    iv_s.pop()
    iv_e.pop()
    step_max = math.sqrt(2.0) * cs + 1e-9
    min_step = 0.25 * cs
    exp = exp0
    timed = deadline < INF
    empty = np.zeros(0, np.int64)
    emptyf = np.zeros(0)

    _intervals(start_loc, xs, ys, g, loc_view, view_ptr, view_seg, iv_off, iv_cnt, iv_s, iv_e)
    o = iv_off[start_loc]
    if iv_cnt[start_loc] == 0 or iv_s[o] > 0.0:
        return START_BLOCKED, exp, empty, emptyf, empty
    h0 = h_all[0, start_loc]
    if h0 == INF:
        return UNREACHABLE, exp, empty, emptyf, empty

    # nodes: location, interval, leg, arrival g, parent, kind (0 move, 1 goal, 2 root)
    n_l = [start_loc]
    n_iv = [0]
    n_leg = [0]
    n_g = [0.0]
    n_par = [-1]
    n_kind = [2]
    # best arrival / closed flag per (location, interval, leg), indexed by the interval's
    # position in iv_s times the legs (every key is made after its location's intervals are
    # known, and the arrays grow with iv_s).
    best = np.full(max(64, 2 * len(iv_s) * n_legs), INF)
    closed = np.zeros(best.shape[0], np.bool_)
    best[iv_off[start_loc] * n_legs] = 0.0  # key (start_loc, 0, 0)
    los_cache = Dict.empty(numba.int64, numba.int64)
    via_off = Dict.empty(numba.int64, numba.int64)
    via_cnt = Dict.empty(numba.int64, numba.int64)
    via_j = [0]
    via_t = [0.0]
    via_j.pop()
    via_t.pop()
    heap = [(wgt * h0, 0.0, 0, 0, 0, 0.0, 0.0)]
    n_edges = 0
    out_j = [0]
    out_t = [0.0]
    par_j = [0]
    par_t = [0.0]
    c_j = [0]
    c_t = [0.0]
    c_p = [0]

    while len(heap) > 0:
        item = heapq.heappop(heap)
        nid = item[2]
        if nid < 0:
            exp += 1
            if max_exp >= 0 and exp > max_exp:
                return EXPANSIONS, max_exp, empty, emptyf, empty
            if timed and (exp & 63) == 0 and now(clock) >= deadline:
                return TIME_UP, exp, empty, emptyf, empty
            src = item[3]
            v = item[4]
            dist = item[5]
            t_opt = item[6]
            leg = n_leg[src]
            if iv_off[v] >= 0:
                o = iv_off[v]
                useless = True
                for j in range(iv_cnt[v] - 1, -1, -1):
                    if iv_e[o + j] < t_opt:
                        break
                    k0 = (iv_off[v] + j) * n_legs + leg
                    if not closed[k0] and best[k0] > t_opt:
                        useless = False
                        break
                if useless:
                    continue
            # ---- evaluate(src, v, dist)
            loc = n_l[src]
            iv = n_iv[src]
            gg = n_g[src]
            par = n_par[src]
            kind = n_kind[src]
            hv = h_all[leg, v]
            par_j.clear()
            par_t.clear()
            if par >= 0 and kind == 0 and any_angle:
                vk = par * n_loc + v
                if vk in via_off:
                    oo = via_off[vk]
                    for q in range(via_cnt[vk]):
                        par_j.append(via_j[oo + q])
                        par_t.append(via_t[oo + q])
                else:
                    ploc = n_l[par]
                    if v != ploc:
                        lk = ploc * n_loc + v if ploc < v else v * n_loc + ploc
                        if lk in los_cache:
                            res = los_cache[lk] == 1
                        else:
                            res = _line_of_sight(ploc, v, xs, ys, clear, cs, h_, w_, radius,
                                                 min_step)
                            los_cache[lk] = np.int64(1) if res else np.int64(0)
                        if res:
                            pe = iv_e[iv_off[ploc] + n_iv[par]]
                            _arrivals(ploc, n_g[par], pe, v,
                                      py_hypot(xs[v] - xs[ploc], ys[v] - ys[ploc]),
                                      par_j, par_t, xs, ys, inv_speed, step_max, g, loc_view,
                                      view_ptr, view_seg, view_t0, view_t1max, g_lo, g_hi,
                                      btab, inv, wids,
                                      iv_off, iv_cnt, iv_s, iv_e)
                    via_off[vk] = len(via_j)
                    via_cnt[vk] = len(par_j)
                    for q in range(len(par_j)):
                        via_j.append(par_j[q])
                        via_t.append(par_t[q])
            else:
                par = -1
            n_via = len(par_j)
            j_first = -1
            if n_via > 0:
                t_here = gg + dist * inv_speed
                ov = iv_off[v]
                j_first = -1
                for j in range(iv_cnt[v]):
                    if iv_e[ov + j] >= t_here:
                        j_first = j
                        break
            c_j.clear()
            c_t.clear()
            c_p.clear()
            if n_via > 0 and par_j[0] == j_first:
                for q in range(n_via):
                    c_j.append(par_j[q])
                    c_t.append(par_t[q])
                    c_p.append(par)
            else:
                e = iv_e[iv_off[loc] + iv]
                out_j.clear()
                out_t.clear()
                _arrivals(loc, gg, e, v, dist, out_j, out_t, xs, ys, inv_speed, step_max, g,
                          loc_view, view_ptr, view_seg, view_t0, view_t1max, g_lo, g_hi,
                          btab, inv, wids,
                          iv_off, iv_cnt, iv_s, iv_e)
                for q in range(len(out_j)):
                    c_j.append(out_j[q])
                    c_t.append(out_t[q])
                    c_p.append(src)
                n_own = len(c_j)
                for q in range(n_via):
                    jq = par_j[q]
                    found = -1
                    for i in range(n_own):
                        if c_j[i] == jq:
                            found = i
                            break
                    if found < 0:
                        c_j.append(jq)
                        c_t.append(par_t[q])
                        c_p.append(par)
                    elif par_t[q] <= c_t[found] + _EPS:
                        c_t[found] = par_t[q]
                        c_p[found] = par
            need = len(iv_s) * n_legs
            if need > best.shape[0]:
                best, closed = _grow_keys(best, closed, need)
            for q in range(len(c_j)):
                j = c_j[q]
                ta = c_t[q]
                k2 = (iv_off[v] + j) * n_legs + leg
                if ta >= best[k2] or closed[k2]:
                    continue
                best[k2] = ta
                heapq.heappush(heap, (ta + wgt * hv, hv, len(n_l), 0, 0, 0.0, 0.0))
                n_l.append(v)
                n_iv.append(j)
                n_leg.append(leg)
                n_g.append(ta)
                n_par.append(c_p[q])
                n_kind.append(0)
            continue
        # ---- node expansion
        loc = n_l[nid]
        iv = n_iv[nid]
        leg = n_leg[nid]
        gg = n_g[nid]
        par = n_par[nid]
        kind = n_kind[nid]
        key = (iv_off[loc] + iv) * n_legs + leg
        if closed[key]:
            continue
        closed[key] = True
        exp += 1
        if max_exp >= 0 and exp > max_exp:
            return EXPANSIONS, max_exp, empty, emptyf, empty
        if timed and (exp & 63) == 0 and now(clock) >= deadline:
            return TIME_UP, exp, empty, emptyf, empty
        e = iv_e[iv_off[loc] + iv]
        if goal_mask[leg, loc]:
            if leg == n_legs - 1:
                if e == INF:
                    n = 0
                    q = nid
                    while q >= 0:
                        n += 1
                        q = n_par[q]
                    cl = np.empty(n, np.int64)
                    cg = np.empty(n)
                    ck = np.empty(n, np.int64)
                    q = nid
                    for k in range(n - 1, -1, -1):
                        cl[k] = n_l[q]
                        cg[k] = n_g[q]
                        ck[k] = n_kind[q]
                        q = n_par[q]
                    return FOUND, exp, cl, cg, ck
            else:
                gt = gg + dwell[leg]
                if gt <= e:
                    k2 = (iv_off[loc] + iv) * n_legs + leg + 1
                    if gt < best[k2]:
                        hv = h_all[leg + 1, loc]
                        if hv < INF:
                            best[k2] = gt
                            heapq.heappush(heap, (gt + wgt * hv, hv, len(n_l), 0, 0, 0.0, 0.0))
                            n_l.append(loc)
                            n_iv.append(iv)
                            n_leg.append(leg + 1)
                            n_g.append(gt)
                            n_par.append(nid)
                            n_kind.append(1)
        if not any_angle or kind != 0:
            par = -1
        pg = INF
        px_ = 0.0
        py_ = 0.0
        if par >= 0:
            ploc = n_l[par]
            pg = n_g[par]
            px_ = xs[ploc]
            py_ = ys[ploc]
        if loc < ncell:
            a0 = indptr[loc]
            a1 = indptr[loc + 1]
        else:
            a0 = 0
            a1 = 0
        b0 = ext_ptr[loc]
        b1 = ext_ptr[loc + 1]
        for q in range(a0, a1 + (b1 - b0)):
            if q < a1:
                v = indices[q]
                dist = gdata[q]
            else:
                v = ext_v[b0 + q - a1]
                dist = ext_d[b0 + q - a1]
            hv = h_all[leg, v]
            if hv == INF:
                continue
            t_opt = gg + dist * inv_speed
            if pg < t_opt:
                t_par = pg + py_hypot(xs[v] - px_, ys[v] - py_) * inv_speed
                if t_par < t_opt:
                    t_opt = t_par
            if iv_off[v] >= 0:
                ov = iv_off[v]
                nv = iv_cnt[v]
                j0 = -1
                for j in range(nv):
                    if iv_e[ov + j] >= t_opt:
                        j0 = j
                        break
                if j0 < 0:
                    continue
                if j0 == nv - 1:
                    k0 = (iv_off[v] + j0) * n_legs + leg
                    if closed[k0] or best[k0] <= t_opt:
                        continue
            n_edges += 1
            heapq.heappush(heap, (t_opt + wgt * hv, hv, -n_edges, nid, v, dist, t_opt))
    return NO_PATH, exp, empty, emptyf, empty
