"""match_targets: one-to-one, same colour, within tolerance, maximum count."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from maner_env.matching import all_placed, match_targets, placed_count


@pytest.fixture
def scene_of(make_scene):
    """``scene_of(objects, colors, targets, target_colors)``: a 5 m scene (tests/conftest.py)."""
    return lambda obj, ocol, tgt, tcol: make_scene(5.0, [(0.0, 0.0)], obj, ocol, tgt, tcol)


def test_interchangeable_same_colour_objects() -> None:
    r = match_targets([[1, 1], [2, 2]], [0, 0], [[2.02, 2], [1, 1.03]], [0, 0], tolerance=0.1)
    assert r.placed == 2 and r.all_placed
    assert r.target_object.tolist() == [1, 0]
    assert r.object_target.tolist() == [1, 0]


def test_no_cross_colour_matches() -> None:
    r = match_targets([[1, 1], [2, 2]], [0, 1], [[1, 1], [2, 2]], [1, 0], tolerance=0.1)
    assert r.placed == 0 and not r.all_placed
    assert r.target_object.tolist() == [-1, -1]


def test_tolerance_is_inclusive_edge() -> None:
    tol = 0.1
    obj = np.array([[1.0, 1.0]])
    at = match_targets(obj, [2], obj + [0.0, tol], [2], tolerance=tol)
    beyond = match_targets(obj, [2], obj + [0.0, tol + 1e-6], [2], tolerance=tol)
    assert at.placed == 1 and beyond.placed == 0


def test_one_object_satisfies_one_target_only() -> None:
    r = match_targets([[0, 0]], [0], [[0.02, 0], [-0.02, 0]], [0, 0], tolerance=0.1)
    assert r.placed == 1 and not r.all_placed
    assert sorted(r.target_object.tolist()) == [-1, 0]


def test_maximises_count_not_greedy_nearest() -> None:
    # Nearest pair (A, T1) first would leave T2 unmatched; the maximum matching has two pairs.
    obj = [[0.0, 0.0], [0.15, 0.0]]
    tgt = [[0.07, 0.0], [-0.09, 0.0]]
    r = match_targets(obj, [1, 1], tgt, [1, 1], tolerance=0.1)
    assert r.placed == 2
    assert r.target_object.tolist() == [1, 0]


def test_minimises_distance_among_maximum_matchings() -> None:
    obj = [[0.0, 0.0], [1.0, 0.0]]
    tgt = [[0.99, 0.0], [0.01, 0.0]]
    r = match_targets(obj, [0, 0], tgt, [0, 0], tolerance=2.0)
    assert r.target_object.tolist() == [1, 0]


def test_scene_input_and_helpers(scene_of) -> None:
    s = scene_of([[1, 1], [3, 3], [4, 4]], [0, 1, 2], [[1, 1.05], [3, 3], [0.5, 0.5]], [0, 1, 2])
    r = match_targets(s, tolerance=0.1)
    assert r.placed == 2 and r.target_object.tolist() == [0, 1, -1]
    assert placed_count(s, 0.1) == 2 and not all_placed(s, 0.1)
    s.object_positions[2] = [0.5, 0.52]
    assert all_placed(s, 0.1)


def test_unequal_counts_and_empty() -> None:
    r = match_targets([[0, 0], [1, 1], [2, 2]], [0, 0, 1], [[1, 1]], [0], tolerance=0.1)
    assert r.placed == 1 and r.object_target.tolist() == [-1, 0, -1]
    e = match_targets(np.zeros((0, 2)), [], np.zeros((0, 2)), [], tolerance=0.1)
    assert e.placed == 0 and e.all_placed


def test_matches_brute_force_maximum() -> None:
    rng = np.random.default_rng(3)
    for _ in range(60):
        n = int(rng.integers(1, 6))
        obj = rng.uniform(0, 0.5, (n, 2))
        tgt = rng.uniform(0, 0.5, (n, 2))
        oc = rng.integers(0, 2, n)
        tc = rng.permutation(oc)
        tol = float(rng.uniform(0.05, 0.3))
        ok = (np.linalg.norm(obj[:, None] - tgt[None], axis=-1) <= tol) & (oc[:, None] == tc)
        best = max(sum(ok[i, p[i]] for i in range(n)) for p in itertools.permutations(range(n)))
        r = match_targets(obj, oc, tgt, tc, tolerance=tol)
        assert r.placed == best
        for j, i in enumerate(r.target_object):
            if i >= 0:
                assert ok[i, j] and r.object_target[i] == j


@pytest.mark.parametrize(
    ("args", "kw", "match"),
    [
        (([[0, 0]], [0], [[0, 0]], [0]), {"tolerance": -0.1}, "tolerance"),
        (([[0, 0]], [0], [[0, 0]], [0]), {"tolerance": float("nan")}, "tolerance"),
        (([[0, 0, 0]], [0], [[0, 0]], [0]), {"tolerance": 0.1}, "object_positions"),
        (([[0, 0]], [0, 1], [[0, 0]], [0]), {"tolerance": 0.1}, "object_colors"),
        (([[0, 0]], [0], [[0, 0]], [0.5]), {"tolerance": 0.1}, "target_colors"),
        (([[0, 0]],), {"tolerance": 0.1}, "required"),
    ],
)
def test_bad_inputs(args: tuple, kw: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        match_targets(*args, **kw)


def test_scene_plus_arrays_is_an_error(scene_of) -> None:
    s = scene_of([[1, 1]], [0], [[1, 1]], [0])
    with pytest.raises(ValueError, match="either a Scene"):
        match_targets(s, [0], tolerance=0.1)
