from __future__ import annotations

import numpy as np
from scipy import ndimage

from chitrakar.curve import CurveParams, draw_curve, geometry, refine


def _ring(n: int, centre: tuple[float, float], radius: float) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.column_stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)])


def _mismatch(vertices: np.ndarray, density: np.ndarray, sigma: float) -> float:
    """How far the curve's blurred line length is from the (scaled) sqrt-density target."""
    h, w = density.shape
    drawn = ndimage.gaussian_filter(refine.line_ink(vertices, w, h), sigma)
    target = ndimage.gaussian_filter(np.sqrt(density), sigma)
    target *= drawn.sum() / target.sum()
    return float(np.abs(drawn - target).sum())


def test_no_rounds_no_moves() -> None:
    ring = _ring(100, (50, 50), 20)
    assert np.array_equal(refine.refine_vertices(ring, np.ones((100, 100)), rounds=0), ring)


def test_moves_are_bounded_and_stay_on_the_allowed_pixels() -> None:
    density = np.zeros((100, 100))
    density[:, :60] = 1.0
    ring = _ring(200, (40, 50), 18)
    moved = refine.refine_vertices(ring, density, rounds=5, step=0.5)
    assert np.hypot(*(moved - ring).T).max() <= 5 * 0.5 + 1e-9
    assert (moved[:, 0] < 60).all()  # no vertex moved where the density is zero
    assert moved.shape == ring.shape


def test_the_line_drifts_towards_where_more_ink_is_wanted() -> None:
    # a ring drawn around the centre, the density asking for ink in a ring further out
    yy, xx = np.mgrid[0:120, 0:120] + 0.5
    r = np.hypot(xx - 60, yy - 60)
    density = np.exp(-(((r - 30) / 4.0) ** 2)) + 1e-3
    ring = _ring(300, (60, 60), 24)
    before = _mismatch(ring, density, refine.REFINE_SIGMA)
    moved = refine.refine_vertices(ring, density, rounds=8)
    after = _mismatch(moved, density, refine.REFINE_SIGMA)
    radius = np.hypot(moved[:, 0] - 60, moved[:, 1] - 60)
    assert radius.mean() > 25.5  # outwards, towards the ring of density
    assert after < before


def test_snap_distinct_keeps_points_distinct_on_the_lattice() -> None:
    original = np.array([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]]) + 0.5 / 1024  # lattice points
    moved = np.array([[2.0, 2.0], [2.0, 2.0], [3.5, 3.5]])  # the first lands on the second
    out = refine.snap_distinct(moved, original)
    assert len(np.unique(out, axis=0)) == 3
    assert np.allclose(out * 1024 % 1, 0.5)


def test_refined_curve_is_simple_and_follows_the_density() -> None:
    yy, xx = np.mgrid[0:160, 0:160] + 0.5
    tone = np.clip(0.3 + 0.6 * np.hypot(xx - 80, yy - 80) / 80, 0, 1)
    density = 1.0 - tone
    plain = draw_curve(tone, density, CurveParams(points=1500, seed=2), None, None)
    moved = draw_curve(tone, density, CurveParams(points=1500, seed=2, refine=3), None, None)
    assert geometry.is_simple_closed(moved.vertices)
    assert len(moved.vertices) == 1500
    assert "refine" in moved.tour_info.seconds
    sigma = refine.REFINE_SIGMA
    assert _mismatch(moved.vertices, density, sigma) < _mismatch(plain.vertices, density, sigma)
