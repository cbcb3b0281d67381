from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from chitrakar.curve import geometry, tour, uncross
from chitrakar.errors import GeometryError


def jordan_curve(points: np.ndarray, seed: int = 0) -> tuple[np.ndarray, uncross.UncrossResult]:
    """What the pipeline does after stippling: prepare, tour, uncross."""
    pts = geometry.prepare_points(points)
    t = tour.solve_tour(pts, rng=0)
    return pts, uncross.uncross(pts, t, rng=seed)


def test_bowtie() -> None:
    pts = np.array([[0, 0], [1, 1], [1, 0], [0, 1]], float)
    res = uncross.uncross(pts, np.arange(4))
    assert res.crossings_found == 1 and res.fixes == 1
    assert geometry.is_simple_closed(res.points[res.tour])


def test_random_permutation_with_many_crossings() -> None:
    rng = np.random.default_rng(7)
    pts = geometry.prepare_points(rng.random((400, 2)) * 100)
    res = uncross.uncross(pts, rng.permutation(len(pts)), rng=1)
    assert res.crossings_found > 1000
    assert geometry.count_crossings(res.points, res.tour) == 0
    assert geometry.is_simple_closed(res.points[res.tour])
    assert res.nudged == 0 and np.array_equal(res.points, pts)


def test_collinear_overlap_is_broken_by_a_tiny_nudge() -> None:
    # edges 0->2 and 3->1 along y=0 overlap; every 2-opt exchange keeps an overlap
    pts = np.array([[0, 0], [2, 0], [3, 0], [1, 0], [1.5, 5]], float)
    res = uncross.uncross(pts, np.array([0, 1, 2, 3, 4]), rng=0)
    assert geometry.is_simple_closed(res.points[res.tour])
    assert res.nudged > 0
    assert res.max_nudge_px < 1e-3


def test_spike_is_removed() -> None:
    pts = np.array([[0, 0], [2, 0], [1, 0], [1, 1]], float)  # 0 -> 2 then back to 1
    res = uncross.uncross(pts, np.arange(4), rng=0)
    assert geometry.is_simple_closed(res.points[res.tour])


def test_rejects_bad_tours() -> None:
    pts = np.array([[0, 0], [1, 0], [0, 1]], float)
    with pytest.raises(GeometryError, match="permutation"):
        uncross.uncross(pts, np.array([0, 0, 1]))
    with pytest.raises(GeometryError, match="distinct"):
        uncross.uncross(np.array([[0, 0], [0, 0], [0, 1]], float), np.arange(3))


def test_large_tour_is_simple() -> None:
    pts = geometry.prepare_points(np.random.default_rng(3).random((20_000, 2)) * 800)
    res = uncross.uncross(pts, tour.greedy_tour(pts))
    assert res.crossings_found > 100  # a greedy tour is far from simple
    assert geometry.count_crossings(res.points, res.tour) == 0
    assert geometry.is_simple_closed(res.points[res.tour])


# --------------------------------------------------------------------------------------------
# the property test: hostile point sets through tour + uncross always end in a Jordan curve

coordinate = st.floats(0, 100, allow_nan=False, allow_infinity=False)


@st.composite
def point_sets(draw: st.DrawFn) -> np.ndarray:
    kind = draw(st.sampled_from(["random", "clustered", "duplicates", "collinear", "grid"]))
    n = draw(st.integers(3, 250))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    if kind == "random":
        pts = rng.random((n, 2)) * draw(st.sampled_from([1e-3, 1.0, 1000.0]))
    elif kind == "clustered":
        centres = rng.random((draw(st.integers(1, 5)), 2)) * 100
        pts = centres[rng.integers(0, len(centres), n)] + rng.normal(0, 0.05, (n, 2))
    elif kind == "duplicates":
        base = rng.random((max(3, n // 4), 2)) * 50
        pts = base[rng.integers(0, len(base), n)]
    elif kind == "collinear":
        # points on a few lines (many exactly collinear triples) plus a few off them
        lines = draw(st.integers(1, 4))
        t = rng.integers(0, 40, n).astype(float)
        which = rng.integers(0, lines, n)
        slopes = rng.integers(-2, 3, lines)
        pts = np.column_stack([t, slopes[which] * t + 7.0 * which])
        pts = np.vstack([pts, rng.random((draw(st.integers(1, 3)), 2)) * 40])
    else:
        side = draw(st.integers(2, 15))
        xs, ys = np.meshgrid(np.arange(side), np.arange(side))
        pts = np.column_stack([xs.ravel(), ys.ravel()]).astype(float)
        pts = pts[rng.permutation(len(pts))[: max(3, min(n, len(pts)))]]
    return pts


@pytest.mark.slow
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(point_sets(), st.integers(0, 1000))
def test_property_every_point_set_ends_simple(points: np.ndarray, seed: int) -> None:
    unique = np.unique(geometry.snap_to_grid(points)[1], axis=0)
    if len(unique) < 3 or geometry.all_collinear(unique):
        with pytest.raises(GeometryError):
            jordan_curve(points, seed)
        return
    pts, res = jordan_curve(points, seed)
    vertices = res.points[res.tour]
    # closed, every unique point exactly once (up to the sub-1e-3 px degeneracy nudge)
    assert len(vertices) == len(unique) == len(pts)
    assert np.array_equal(np.sort(res.tour), np.arange(len(pts)))
    assert np.abs(res.points - pts).max() <= max(res.max_nudge_px, 0.0) + 1e-12
    assert res.max_nudge_px < 1e-3
    assert geometry.is_simple_closed(vertices)


@pytest.mark.parametrize("four", [False, True])
def test_bresenham_lines(four: bool) -> None:
    out = np.empty((64, 2), np.int64)
    for x0, y0, x1, y1 in [(0, 0, 7, 3), (5, 5, 0, 9), (2, 8, 2, 1), (0, 0, 4, 4), (3, 3, 3, 3)]:
        count = uncross._line_pixels(x0, y0, x1, y1, four, out)
        pixels = out[:count]
        assert pixels[0].tolist() == [x0, y0] and pixels[-1].tolist() == [x1, y1]
        steps = np.abs(np.diff(pixels, axis=0))
        if four:
            assert (steps.sum(axis=1) == 1).all()  # one axis at a time
        else:
            assert (steps.max(axis=1, initial=1) == 1).all()
            assert count == max(abs(x1 - x0), abs(y1 - y0)) + 1


def test_raster_method_then_exact_pass() -> None:
    pts = geometry.prepare_points(np.random.default_rng(4).random((3000, 2)) * 550)
    start = tour.greedy_tour(pts)
    before = geometry.count_crossings(pts, start)
    for connectivity in (8, 4):
        res, report = uncross.uncross_raster(pts, start, connectivity=connectivity, rng=0)
        assert report.fixes > 0 and report.passes >= 2
        assert 0 <= report.missed < before
        assert geometry.is_simple_closed(res.points[res.tour])
    with pytest.raises(GeometryError, match="connectivity"):
        uncross.uncross_raster(pts, start, connectivity=6)
