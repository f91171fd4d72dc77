"""GridMap: geometry conventions, inflation, graph, distance maps, regions, line of sight."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from maner_env.planning import GridMap


def _brute_clearance(blocked: np.ndarray, s: float) -> np.ndarray:
    h, w = blocked.shape
    br, bc = np.nonzero(blocked)
    out = np.zeros((h, w))
    for r in range(h):
        for c in range(w):
            cx, cy = (c + 0.5) * s, (r + 0.5) * s
            d = min(cx, cy, w * s - cx, h * s - cy)
            if br.size:
                dx = np.maximum(np.abs(cx - (bc + 0.5) * s) - s / 2, 0)
                dy = np.maximum(np.abs(cy - (br + 0.5) * s) - s / 2, 0)
                d = min(d, float(np.hypot(dx, dy).min()))
            out[r, c] = 0.0 if blocked[r, c] else d
    return out


def test_conventions_point_cell_roundtrip() -> None:
    g = GridMap(np.zeros((4, 6), dtype=bool), cell_size=0.5)
    assert g.shape == (4, 6)
    assert g.extent == (3.0, 2.0)
    assert g.point_to_cell([(0.3, 1.2)]).tolist() == [[2, 0]]
    assert g.cell_to_point([(2, 0)]).tolist() == [[0.25, 1.25]]
    assert g.index_to_point(g.point_to_index([(2.9, 1.9)])).tolist() == [[2.75, 1.75]]
    with pytest.raises(ValueError, match="points"):
        g.point_to_cell([(3.0, 0.1)])
    with pytest.raises(ValueError, match="points"):
        g.point_to_cell([(np.nan, 0.1)])


def test_bad_constructor_arguments() -> None:
    with pytest.raises(ValueError, match="blocked"):
        GridMap(np.zeros((3, 3), dtype=int))
    with pytest.raises(ValueError, match="blocked"):
        GridMap(np.zeros(3, dtype=bool))
    with pytest.raises(ValueError, match="cell_size"):
        GridMap(np.zeros((3, 3), dtype=bool), cell_size=0.0)
    with pytest.raises(ValueError, match="radius"):
        GridMap(np.zeros((3, 3), dtype=bool)).inflated(-1.0)


@settings(max_examples=25, deadline=None)
@given(
    st.integers(1, 12),
    st.integers(1, 12),
    st.floats(0.05, 0.6),
    st.integers(0, 2**31 - 1),
)
def test_clearance_and_inflation_are_exact(h: int, w: int, density: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    blocked = rng.random((h, w)) < density
    s = 0.25
    g = GridMap(blocked, s)
    np.testing.assert_allclose(g.clearance(), _brute_clearance(blocked, s), atol=1e-12)
    for radius in (0.1, 0.125, 0.3):
        expect = _brute_clearance(blocked, s) < radius - 1e-9
        np.testing.assert_array_equal(g.inflated(radius), expect)
    assert g.inflated(0.3) is g.inflated(0.3)  # cached per radius


def test_graph_no_corner_cutting_and_distances() -> None:
    b = np.zeros((3, 3), dtype=bool)
    b[0, 1] = True
    g = GridMap(b, 1.0)
    # radius small enough that only the blocked cell itself is inflated
    gr = g.graph(0.4)
    i00, i11 = 0, 4
    assert gr[i00, i11] == 0  # diagonal (0,0)->(1,1) would cut the corner of (0,1)
    assert gr[3, 7] == pytest.approx(math.sqrt(2))  # (1,0)->(2,1) fine
    d = g.distance_map((0.5, 0.5), 0.4)
    assert d[0, 2] == pytest.approx(4.0)  # around (0,1): both diagonals would cut its corner
    assert np.isinf(d[0, 1])
    assert (gr != gr.T).nnz == 0


def test_distance_maps_walled_off_and_multisource() -> None:
    b = np.zeros((10, 10), dtype=bool)
    b[:, 5] = True
    g = GridMap(b, 0.1)
    d = g.distance_map((0.25, 0.25), 0.04)
    assert np.isinf(d[:, 6:]).all() and np.isfinite(d[:, :5]).all()
    comps = g.components(0.04)
    assert comps[0, 0] != comps[0, 9] and comps[0, 5] == 0
    multi = g.distance_map([(0.05, 0.05), (0.95, 0.95)], 0.04)
    assert multi[9, 9] == 0 and multi[0, 0] == 0 and np.isfinite(multi).sum() == 90
    maps = g.distance_maps([(0.05, 0.05), (0.95, 0.95)], 0.04)
    np.testing.assert_allclose(np.minimum(maps[0], maps[1]), multi)
    mask = np.zeros((10, 10), dtype=bool)
    mask[9, 0] = True
    np.testing.assert_allclose(g.distance_map(mask, 0.04), g.distance_map((0.05, 0.95), 0.04))
    pl = g.path_lengths([(0.05, 0.05)], [(0.45, 0.05), (0.95, 0.05)], 0.04)
    assert pl[0, 0] == pytest.approx(0.4) and np.isinf(pl[0, 1])
    assert g.path_length((0.05, 0.05), (0.45, 0.45), 0.04) == pytest.approx(0.4 * math.sqrt(2))


def test_reach_region() -> None:
    b = np.zeros((20, 20), dtype=bool)
    b[10, 10] = True
    g = GridMap(b, 0.1)
    m = g.reach_region((1.05, 1.05), reach=0.3, radius=0.05)
    assert m.dtype == bool and m.shape == (20, 20) and not m[10, 10]
    ys, xs = np.nonzero(m)
    pts = g.cell_to_point(np.stack([ys, xs], 1))
    assert (np.hypot(pts[:, 0] - 1.05, pts[:, 1] - 1.05) <= 0.3 + 1e-12).all()
    assert not g.inflated(0.05)[m].any()
    ring = g.reach_region((1.05, 1.05), reach=0.3, radius=0.05, min_distance=0.15)
    assert ring.sum() < m.sum() and not ring[10, 11]
    with pytest.raises(ValueError, match="min_distance"):
        g.reach_region((1.0, 1.0), reach=0.3, radius=0.05, min_distance=0.3)
    with pytest.raises(ValueError, match="reach"):
        g.reach_region((1.0, 1.0), reach=0.0, radius=0.05)


def test_segment_clear() -> None:
    b = np.zeros((10, 10), dtype=bool)
    b[5, 5] = True  # square [0.5, 0.6] x [0.5, 0.6]
    g = GridMap(b, 0.1)
    assert not g.segment_clear((0.15, 0.55), (0.95, 0.55), 0.04)  # through the square
    assert g.segment_clear((0.15, 0.35), (0.95, 0.35), 0.04)  # 0.15 below it
    assert not g.segment_clear((0.15, 0.45), (0.95, 0.45), 0.06)  # disc grazes it
    assert g.segment_clear((0.15, 0.45), (0.95, 0.45), 0.05)  # touching is allowed
    assert not g.segment_clear((0.02, 0.3), (0.5, 0.3), 0.04)  # leaves the map
    assert not g.segment_clear((0.45, 0.65), (0.65, 0.45), 0.01)  # clips the corner


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 40), st.integers(1, 40),
       st.sampled_from([0.0, 0.1, 0.3, 0.6]), st.sampled_from([1.0, 0.05, 0.037]),
       st.floats(0.3, 2.5))
def test_compiled_grid_kernels_match_scipy(seed: int, h: int, w: int, density: float, cs: float,
                                           rad: float) -> None:
    # The numba kernels (clearance EDT, grid graph, multi-source Dijkstra) return exactly the
    # scipy path's arrays (MANER_NUMBA=0), bit for bit.
    rng = np.random.default_rng(seed)
    blocked = rng.random((h, w)) < density
    radius = rad * cs
    out = []
    for flag in ("0", "1"):
        with pytest.MonkeyPatch.context() as mp:
            mp.setenv("MANER_NUMBA", flag)
            g = GridMap(blocked, cs)
            free = np.flatnonzero(g.free_mask(radius))
            src = np.zeros(g.shape, dtype=bool)
            src.flat[free[rng.permutation(free.size)[:3]] if flag == "0" else out[0][3]] = True
            out.append((g.clearance().copy(), g.graph(radius), g.distance_map(src, radius),
                        np.flatnonzero(src)))
    (c0, g0, d0, _), (c1, g1, d1, _) = out
    np.testing.assert_array_equal(c0, c1)
    for a in ("indptr", "indices", "data"):
        np.testing.assert_array_equal(getattr(g0, a), getattr(g1, a))
    np.testing.assert_array_equal(d0, d1)
