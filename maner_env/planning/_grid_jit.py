"""numba-compiled grid preparation for :class:`~maner_env.planning.grid.GridMap` (imported on
first use; see :mod:`maner_env.planning._jit`).

Each kernel returns exactly what the scipy path returns:

* :func:`corner_sq_distance` - the squared Euclidean distance transform (integers, exact) that
  ``GridMap.clearance`` takes the square root of (scipy's transform is exact too);
* :func:`grid_graph` - the CSR arrays of ``GridMap.graph`` (rows in order, sorted columns);
* :func:`dijkstra_min` - multi-source Dijkstra distances. On positive weights the distances
  are the unique solution of ``d[v] = min_u fl(d[u] + w(u, v))`` (``d = 0`` on the sources),
  so every correct Dijkstra returns the same floats, whatever its queue.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_BIG = np.int64(1) << np.int64(60)


@njit(cache=True)
def corner_sq_distance(blocked: np.ndarray) -> np.ndarray:
    """Squared distance from each cell centre to the nearest blocked half-cell corner.

    The lattice is ``GridMap._build_clearance``'s: cells split into 2 x 2 half-cells, padded by
    one blocked ring; a corner is a feature when it touches a blocked half-cell. Returns the
    ``(H, W)`` int64 squared distances (in half-cell units) at the centres ``(2r+1, 2c+1)``.
    """
    h, w = blocked.shape
    H = 2 * h + 2  # padded half-cell grid
    W = 2 * w + 2
    up = np.ones((H, W), np.bool_)
    for r in range(h):
        for c in range(w):
            b = blocked[r, c]
            up[2 * r + 1, 2 * c + 1] = b
            up[2 * r + 2, 2 * c + 1] = b
            up[2 * r + 1, 2 * c + 2] = b
            up[2 * r + 2, 2 * c + 2] = b
    Hc = H - 1
    Wc = W - 1
    feat = np.empty((Hc, Wc), np.bool_)
    for i in range(Hc):
        for j in range(Wc):
            feat[i, j] = up[i, j] or up[i + 1, j] or up[i, j + 1] or up[i + 1, j + 1]
    # Pass 1: per lattice column, squared distance to the nearest feature in that column.
    f = np.empty((Hc, Wc), np.int64)
    for j in range(Wc):
        last = -1
        for i in range(Hc):
            if feat[i, j]:
                last = i
            f[i, j] = (i - last) if last >= 0 else _BIG
        last = -1
        for i in range(Hc - 1, -1, -1):
            if feat[i, j]:
                last = i
            if last >= 0 and last - i < f[i, j]:
                f[i, j] = last - i
        for i in range(Hc):
            d = f[i, j]
            f[i, j] = d * d if d < _BIG else _BIG
    # Pass 2 (Felzenszwalb-Huttenlocher lower envelope) on the centre rows only.
    out = np.empty((h, w), np.int64)
    v = np.empty(Wc, np.int64)
    z = np.empty(Wc + 1)
    for r in range(h):
        i = 2 * r + 1
        k = -1
        for q in range(Wc):
            fq = f[i, q]
            if fq >= _BIG:
                continue
            if k < 0:
                k = 0
                v[0] = q
                z[0] = -np.inf
                z[1] = np.inf
                continue
            while True:
                p = v[k]
                s = ((fq + q * q) - (f[i, p] + p * p)) / (2.0 * q - 2.0 * p)
                if s <= z[k]:
                    k -= 1
                    if k < 0:
                        break
                else:
                    break
            if k < 0:
                k = 0
                v[0] = q
                z[0] = -np.inf
                z[1] = np.inf
            else:
                k += 1
                v[k] = q
                z[k] = s
                z[k + 1] = np.inf
        k2 = 0
        for c in range(w):
            q = 2 * c + 1
            while z[k2 + 1] < q:
                k2 += 1
            p = v[k2]
            out[r, c] = (q - p) * (q - p) + f[i, p]
    return out


@njit(cache=True)
def grid_graph(free: np.ndarray, s: float):
    """CSR ``(indptr, indices, data)`` of the 8-connected graph over ``free`` (no corner
    cutting), columns sorted: ``GridMap._build_graph``'s matrix."""
    h, w = free.shape
    n = h * w
    indptr = np.zeros(n + 1, np.int32)
    indices = np.empty(8 * n, np.int32)
    data = np.empty(8 * n)
    d = math.sqrt(2.0) * s
    k = 0
    for r in range(h):
        for c in range(w):
            if free[r, c]:
                for dr in (-1, 0, 1):
                    rr = r + dr
                    if rr < 0 or rr >= h:
                        continue
                    for dc in (-1, 0, 1):
                        cc = c + dc
                        if (dr == 0 and dc == 0) or cc < 0 or cc >= w or not free[rr, cc]:
                            continue
                        if dr != 0 and dc != 0:
                            if not (free[r, cc] and free[rr, c]):
                                continue
                            data[k] = d
                        else:
                            data[k] = s
                        indices[k] = rr * w + cc
                        k += 1
            indptr[r * w + c + 1] = k
    return indptr, indices[:k].copy(), data[:k].copy()


@njit(cache=True)
def dijkstra_min(indptr: np.ndarray, indices: np.ndarray, data: np.ndarray,
                 sources: np.ndarray) -> np.ndarray:
    """Distance from the nearest source to every node (``inf``: unreachable).

    Binary heap in two arrays (keys, nodes) with lazy deletion; at most one entry per edge.
    """
    n = indptr.shape[0] - 1
    dist = np.full(n, np.inf)
    done = np.zeros(n, np.bool_)
    cap = max(16, sources.shape[0] + indices.shape[0] + 1)
    hk = np.empty(cap)
    hv = np.empty(cap, np.int64)
    size = 0
    for s in sources:
        if dist[s] > 0.0:
            dist[s] = 0.0
            hk[size] = 0.0
            hv[size] = s
            size += 1
    while size > 0:
        du = hk[0]
        u = hv[0]
        size -= 1
        if size > 0:  # move the last entry to the root and sift it down
            k = hk[size]
            x = hv[size]
            i = 0
            while True:
                c = 2 * i + 1
                if c >= size:
                    break
                if c + 1 < size and hk[c + 1] < hk[c]:
                    c += 1
                if hk[c] < k:
                    hk[i] = hk[c]
                    hv[i] = hv[c]
                    i = c
                else:
                    break
            hk[i] = k
            hv[i] = x
        if done[u]:
            continue
        done[u] = True
        for q in range(indptr[u], indptr[u + 1]):
            v = indices[q]
            nd = du + data[q]
            if nd < dist[v]:
                dist[v] = nd
                i = size  # push and sift up
                size += 1
                while i > 0:
                    p = (i - 1) >> 1
                    if hk[p] > nd:
                        hk[i] = hk[p]
                        hv[i] = hv[p]
                        i = p
                    else:
                        break
                hk[i] = nd
                hv[i] = v
    return dist
