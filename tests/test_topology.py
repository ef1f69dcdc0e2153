"""Gauss codes of hand-built curves, and properties of the crossing finder."""

from __future__ import annotations

import numpy as np
import pytest

from ropedreamer_core.topology import count_crossings, find_crossings, gauss_code


def polyline(xy, z):
    xy = np.asarray(xy, dtype=float)
    return np.column_stack([xy, np.broadcast_to(z, len(xy))])


def loop(over_first: bool) -> np.ndarray:
    """A rope going right, looping back over (or under) itself, then continuing right."""
    xy = [(0, 0), (2, 0), (3, 1), (2, 2), (1.5, 1), (1.5, -1), (4, -1)]
    #  segment 0 (0,0)-(2,0) is crossed by segment 4 (1.5,1)-(1.5,-1)
    z = np.array([0, 0, 0.5, 1, 1, 1, 0], dtype=float) if over_first is False else np.array([1, 1, 0.5, 0, 0, 0, 0.0])
    return polyline(xy, z)


def test_straight_rope_has_no_crossings():
    assert gauss_code(polyline([(i, 0) for i in range(10)], 0.0)) == ()


def test_one_loop_gives_plus_minus_one_and_flips_with_over_under():
    assert gauss_code(loop(over_first=True)) == (1, -1)
    assert gauss_code(loop(over_first=False)) == (-1, 1)


def test_two_crossings_over_over_under_under():
    # a long strand along y=0 at height 0, then a return strand above it crossing it twice
    xy = [(0, 0), (10, 0), (10, 5), (4, 5), (4, -5), (8, -5), (8, 4)]
    z = [1, 1, 0.5, 0, 0, 0, 0]
    assert gauss_code(polyline(xy, z)) == (1, 2, -1, -2)
    z_under = [0, 0, 0.5, 1, 1, 1, 1]
    assert gauss_code(polyline(xy, z_under)) == (-1, -2, 1, 2)


def test_crossing_through_a_vertex_is_counted_once():
    # the second strand passes exactly through vertex (1, 0) of the first
    xy = [(0, 0), (1, 0), (2, 0), (3, 0), (3, 2), (1, 2), (1, -2)]
    z = [0, 0, 0, 0, 1, 1, 1]
    crossings = find_crossings(polyline(xy, z))
    assert len(crossings) == 1
    assert crossings.arc_a[0] == pytest.approx(1.0)
    assert gauss_code(polyline(xy, z)) == (-1, 1)


def test_near_parallel_crossing_is_found_in_metres():
    # two 10 mm links crossing at 1e-4 rad, far below any absolute 1e-5 threshold in metres
    angle = 1e-4
    a0, a1 = np.array([0.0, 0.0]), np.array([0.01, 0.0])
    c = np.array([0.005, 0.0])
    d = 0.005 * np.array([np.cos(angle), np.sin(angle)])
    xy = [a0, a1, (0.02, 0.01), (0.02, 0.03), (-0.01, 0.03), (-0.01, -0.01), c - d, c + d]
    points = polyline(xy, [0, 0, 0.005, 0.01, 0.01, 0.01, 0.01, 0.01])
    assert len(find_crossings(points)) == 1


def test_adjacent_segments_and_collinear_overlap_are_not_crossings():
    # a hairpin folded back onto itself: adjacent segments touch, nothing crosses
    assert gauss_code(polyline([(0, 0), (1, 0), (0.0, 1e-9)], 0.0)) == ()


def test_segments_two_apart_cross_and_adjacent_ones_never_do():
    # a tight loop: segment 0 (0,0)-(2,0) is crossed by segment 2 (1.5,1)-(1,-1), one segment between
    crossings = find_crossings(polyline([(0, 0), (2, 0), (1.5, 1), (1, -1)], [0.0, 0.0, 1.0, 1.0]))
    assert len(crossings) == 1 and (crossings.arc_a[0], crossings.arc_b[0]) == pytest.approx((0.625, 2.5))
    # a sharp fold at every angle: adjacent segments only meet at their shared point
    for angle in np.linspace(1e-3, np.pi, 200):
        xy = [(0.0, 0.0), (0.01, 0.0), (0.01 - 0.01 * np.cos(angle), 0.01 * np.sin(angle))]
        assert len(find_crossings(polyline(xy, 0.0))) == 0


def test_same_curve_in_metres_and_millimetres_gives_the_same_code():
    rng = np.random.default_rng(0)
    for _ in range(20):
        points = np.cumsum(rng.normal(size=(40, 3)) * [0.01, 0.01, 0.002], axis=0)
        assert gauss_code(points) == gauss_code(points * 1000.0)


def test_random_curves_code_is_a_valid_gauss_code():
    rng = np.random.default_rng(1)
    for _ in range(50):
        points = np.cumsum(rng.normal(size=(30, 3)), axis=0)
        code = gauss_code(points)
        n = len(find_crossings(points))
        assert len(code) == 2 * n
        assert sorted(abs(c) for c in code) == sorted(list(range(1, n + 1)) * 2)
        for k in range(1, n + 1):  # each crossing once over, once under
            assert code.count(k) == 1 and code.count(-k) == 1
        first_seen = [abs(c) for i, c in enumerate(code) if abs(c) not in [abs(x) for x in code[:i]]]
        assert first_seen == list(range(1, n + 1))
        # walking the rope backwards gives the same crossings
        assert len(find_crossings(points[::-1])) == n
        # mirroring heights swaps over and under
        assert gauss_code(points * [1, 1, -1]) == tuple(-c for c in code)


def test_count_crossings_keeps_leading_shape():
    states = np.stack([loop(True), loop(False), polyline([(i, 0) for i in range(7)], 0.0)])
    assert count_crossings(states).tolist() == [1, 1, 0]
    assert count_crossings(states[None]).shape == (1, 3)


def test_bad_shapes_are_refused():
    with pytest.raises(ValueError, match=r"\(L, 3\)"):
        find_crossings(np.zeros((5, 2)))
