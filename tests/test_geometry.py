from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from chitrakar.curve import geometry
from chitrakar.errors import GeometryError


def brute_force_pairs(integer: np.ndarray, tour: np.ndarray) -> int:
    """O(n^2) reference count of intersecting edge pairs, same conventions as find_crossings."""
    n = len(tour)
    count = 0
    for e in range(n):
        for f in range(e + 1, n):
            a, b = tour[e], tour[(e + 1) % n]
            c, d = tour[f], tour[(f + 1) % n]
            if f == e + 1:
                count += geometry.is_spike(integer, a, b, d)
            elif e == 0 and f == n - 1:
                count += geometry.is_spike(integer, c, a, b)
            else:
                count += geometry.segments_intersect(integer, a, b, c, d) != 0
    return count


def test_segments_intersect_kinds() -> None:
    p = np.array([[0, 0], [4, 4], [0, 4], [4, 0], [2, 2], [6, 6], [8, 8], [5, 5]], np.int64)
    assert geometry.segments_intersect(p, 0, 1, 2, 3) == 1  # X
    assert geometry.segments_intersect(p, 0, 1, 4, 3) == 2  # touches at (2, 2)
    assert geometry.segments_intersect(p, 0, 1, 7, 5) == 0  # collinear, disjoint
    assert geometry.segments_intersect(p, 0, 5, 1, 6) == 2  # collinear overlap
    assert geometry.segments_intersect(p, 0, 2, 3, 1) == 0  # parallel sides of a square


def test_spike() -> None:
    p = np.array([[0, 0], [2, 0], [1, 0], [3, 0]], np.int64)
    assert geometry.is_spike(p, 0, 1, 2)  # goes back along itself
    assert not geometry.is_spike(p, 0, 1, 3)  # straight on


def test_grid_step_is_power_of_two_and_exact() -> None:
    pts = np.random.default_rng(0).random((100, 2)) * 999
    step = geometry.grid_step(pts)
    assert step == 2.0**-19
    snapped, integer = geometry.snap_to_grid(pts)
    assert np.array_equal(snapped, integer * step)
    assert np.abs(snapped - pts).max() <= step / 2
    assert np.abs(integer).max() < 2**geometry.GRID_BITS


def test_prepare_points_dedupes_and_rejects_degenerate() -> None:
    pts = np.array([[0, 0], [1, 0], [0, 0], [0, 1], [1, 0]], float)
    out = geometry.prepare_points(pts)
    assert out.tolist() == [[0, 0], [1, 0], [0, 1]]
    with pytest.raises(GeometryError, match="at least 3"):
        geometry.prepare_points(np.array([[0, 0], [0, 0], [1, 1]], float))
    with pytest.raises(GeometryError, match="collinear"):
        geometry.prepare_points(np.array([[0, 0], [1, 1], [2, 2], [5, 5]], float))
    with pytest.raises(GeometryError, match="NaN"):
        geometry.prepare_points(np.array([[0, 0], [np.nan, 1], [2, 2]], float))


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(
    st.integers(4, 40).flatmap(
        lambda n: st.tuples(
            st.lists(st.tuples(st.integers(0, 6), st.integers(0, 6)), min_size=n, max_size=n),
            st.randoms(use_true_random=False),
        )
    )
)
def test_find_crossings_matches_brute_force_and_shapely(data: tuple) -> None:
    """Grid search == O(n^2) reference, and zero pairs <=> shapely says the ring is simple."""
    coords, random = data
    pts = np.unique(np.array(coords, float), axis=0)
    if len(pts) < 3:
        return
    tour = np.array(random.sample(range(len(pts)), len(pts)))
    _, integer = geometry.snap_to_grid(pts)
    found = geometry.find_crossings(integer, tour)
    assert len(found) == brute_force_pairs(integer, tour)
    assert (len(found) == 0) == geometry.is_simple_closed(pts[tour])


def test_tour_length_closes_the_loop() -> None:
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    assert geometry.tour_length(square) == pytest.approx(4.0)
    assert geometry.tour_length(square, np.array([0, 2, 1, 3])) == pytest.approx(2 + 2 * np.sqrt(2))
