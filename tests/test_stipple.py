from __future__ import annotations

import numpy as np
import pytest

from chitrakar.curve import stipple
from chitrakar.errors import ParameterError


def test_exact_count_unique_and_in_pixels() -> None:
    tone = np.random.default_rng(0).random((80, 120))
    pts = stipple.stipple(tone, 3000, rng=1)
    assert pts.shape == (3000, 2)
    assert len(np.unique(pts, axis=0)) == 3000
    assert (pts[:, 0] >= 0).all() and (pts[:, 0] < 120).all()
    assert (pts[:, 1] >= 0).all() and (pts[:, 1] < 80).all()
    # one point per chosen pixel
    assert len(np.unique(np.floor(pts).astype(int), axis=0)) == 3000


def test_density_follows_darkness() -> None:
    tone = np.ones((200, 200))
    tone[:, :100] = 0.2  # darkness 0.8 on the left
    tone[:, 100:] = 0.8  # darkness 0.2 on the right
    pts = stipple.stipple(tone, 4000, rng=2)
    left = (pts[:, 0] < 100).sum()
    right = 4000 - left
    assert left / right == pytest.approx(4.0, rel=0.15)


def test_gamma_concentrates_points() -> None:
    tone = np.tile(np.linspace(0, 1, 100), (100, 1))
    mean_x = [stipple.stipple(tone, 2000, gamma=g, rng=3)[:, 0].mean() for g in (1.0, 3.0)]
    assert mean_x[1] < mean_x[0]


def test_no_points_outside_the_mask() -> None:
    tone = np.zeros((60, 60))
    alpha = np.zeros((60, 60))
    alpha[20:40, 20:40] = 1.0
    pts = stipple.stipple(tone, 400, alpha=alpha, rng=4)
    assert ((pts >= 20) & (pts < 40)).all()
    with pytest.raises(ParameterError, match="400 pixels"):
        stipple.stipple(tone, 401, alpha=alpha, rng=4)


def test_deterministic_for_a_seed() -> None:
    tone = np.random.default_rng(5).random((50, 50))
    a = stipple.stipple(tone, 500, rng=42)
    b = stipple.stipple(tone, 500, rng=42)
    c = stipple.stipple(tone, 500, rng=43)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("n", [2, 0, -5, 1_000_001])
def test_point_count_range(n: int) -> None:
    with pytest.raises(ParameterError, match="between 3 and 1,000,000"):
        stipple.stipple(np.zeros((10, 10)), n)


def test_voronoi_spacing_is_more_even_than_probabilistic() -> None:
    from scipy.spatial import cKDTree

    weights = np.full((120, 120), 0.5)
    prob = stipple.probabilistic_stipple(None, 900, rng=1, weights=weights)  # type: ignore[arg-type]
    vor = stipple.voronoi_stipple(weights, 900, rng=1)
    nn = [cKDTree(p).query(p, k=2)[0][:, 1] for p in (prob, vor)]
    # Lloyd relaxation spreads points out: far fewer near-collisions, more regular spacing
    assert nn[1].min() > 2 * nn[0].min()
    assert nn[1].std() / nn[1].mean() < 0.5 * nn[0].std() / nn[0].mean()


def test_voronoi_density_mask_count_and_determinism() -> None:
    tone = np.ones((160, 160))
    tone[:, :80] = 0.2
    tone[:, 80:] = 0.8
    alpha = np.zeros_like(tone)
    alpha[20:140, 20:140] = 1.0
    a = stipple.stipple(tone, 2000, method="voronoi", alpha=alpha, rng=3)
    b = stipple.stipple(tone, 2000, method="voronoi", alpha=alpha, rng=3)
    assert np.array_equal(a, b) and a.shape == (2000, 2)
    assert len(np.unique(a, axis=0)) == 2000
    assert ((a >= 20) & (a < 140)).all()  # nothing outside the mask
    left = (a[:, 0] < 80).sum()
    assert left / (2000 - left) == pytest.approx(4.0, rel=0.2)  # density follows darkness
    on_lattice = a * stipple.JITTER_STEPS - 0.5
    assert np.array_equal(on_lattice, np.round(on_lattice))


def _band_coverage(mode: str) -> tuple[np.ndarray, float | None]:
    """Six bands of darkness, drawn with a 2 px pen: the ink each band gets, per darkness."""
    from chitrakar.curve import draw_curve
    from chitrakar.curve.records import CurveParams
    from chitrakar.output.render import render_curve

    height, width, pen = 240, 480, 2.0
    bands = np.array([0.1, 0.2, 0.35, 0.5, 0.65, 0.8])
    dark = np.repeat(np.repeat(bands, width // 6)[None, :], height, axis=0)
    density, ink = stipple.line_density(dark, 6000, pen) if mode == "line" else (dark.copy(), None)
    curve = draw_curve(1.0 - dark, density, CurveParams(points=6000, seed=1))
    drawn = np.asarray(render_curve(curve.vertices, width, height, line_px=pen), float) / 255
    step = width // 6
    coverage = np.array(
        [(1.0 - drawn[20:-20, k * step + 10 : (k + 1) * step - 10]).mean() for k in range(6)]
    )
    return coverage / bands, ink


@pytest.mark.slow
def test_line_density_makes_the_drawn_ink_follow_the_tone() -> None:
    # measured on the rendered drawing, band by band: with the line mapping, ink per unit of
    # darkness is the same in every band (and near the predicted scale); the paper's linear
    # mapping inks light bands 3 x more than dark ones (ink grows as the root of density)
    line, ink = _band_coverage("line")
    linear, _ = _band_coverage("linear")
    assert ink is not None and 0.3 < ink < 1.0
    assert line.max() / line.min() < 1.3
    assert np.all(np.abs(line / ink - 1.0) < 0.35)
    assert linear.max() / linear.min() > 2.0


def test_line_density_sums_to_the_budget_and_handles_edges() -> None:
    dark = np.zeros((50, 50))
    dark[10:40, 10:40] = np.linspace(0.05, 1.0, 30)[None, :]
    density, ink = stipple.line_density(dark, 1500, 1.5)
    assert density.sum() == pytest.approx(1500) and ink > 0
    assert (density[dark == 0] == 0).all()
    assert np.all(np.diff(density[20, 10:40]) >= 0)  # darker: never fewer points
    # a budget far beyond what the pen can ink: everything saturates, the count still holds
    dense, _ = stipple.line_density(dark, 200_000, 3.0)
    assert dense.sum() == pytest.approx(200_000)
    assert stipple.line_density(np.zeros((5, 5)), 10, 1.0)[0].sum() == 0
    with pytest.raises(ParameterError, match="pen width"):
        stipple.line_density(dark, 100, float("nan"))
    with pytest.raises(ParameterError, match="unknown stippler"):
        stipple.line_density(dark, 100, 1.0, stippler="hexagons")


# -- the engraved style's floor (issue 29) ------------------------------------------------------


def _face_and_oval() -> tuple[np.ndarray, np.ndarray]:
    """A light "skin" square (with a white highlight) inside an oval, darker hair beside it."""
    dark = np.zeros((80, 80))
    dark[10:70, 10:70] = 0.03
    dark[30:35, 30:35] = 0.0  # a highlight on the skin: white, yet still skin
    dark[10:70, 60:70] = 0.5
    oval = np.zeros(dark.shape, bool)
    oval[15:65, 15:55] = True
    return dark, oval


def test_the_floor_raises_the_density_in_its_mask_only_and_keeps_the_budget() -> None:
    dark, oval = _face_and_oval()
    n, pen, floor = 1500, 1.5, 0.2
    open_density, open_ink = stipple.line_density(dark, n, pen)
    floored, ink = stipple.line_density(dark, n, pen, floor=floor, floor_mask=oval)
    assert floored.sum() == pytest.approx(n) and open_density.sum() == pytest.approx(n)
    # the ink scale is solved again: the floor takes points, so the line's own ink is lower
    assert 0 < ink < open_ink
    # sqrt(density) = sqrt(line density at the new ink) + floor in the oval, as asked
    line = pen * stipple.LINE_PER_POINT["voronoi"]
    root = -np.log1p(-np.minimum(ink * dark, stipple.MAX_COVERAGE)) / line
    expected = (root + floor * oval) ** 2
    assert np.allclose(floored, expected * n / expected.sum())
    assert np.allclose(floored, expected, rtol=2e-3)  # the histogram's count is near exact
    # more points in the oval (the highlight too), fewer outside it; none off the person
    assert floored[oval].sum() > open_density[oval].sum()
    assert floored[32, 32] > 0 == open_density[32, 32]
    assert (floored[~oval] <= open_density[~oval] + 1e-12).all()
    assert (floored[(dark == 0) & ~oval] == 0).all()


def test_no_floor_is_the_open_density_bit_for_bit() -> None:
    dark, oval = _face_and_oval()
    plain = stipple.line_density(dark, 1500, 1.5)
    for floor, mask in ((0.0, oval), (0.2, None), (0.2, np.zeros_like(oval))):
        again = stipple.line_density(dark, 1500, 1.5, floor=floor, floor_mask=mask)
        assert again[1] == plain[1] and np.array_equal(again[0], plain[0])


def test_a_soft_floor_edge_and_a_floor_beyond_the_budget() -> None:
    dark, oval = _face_and_oval()
    soft = oval * 0.5  # half the floor: between no floor and the whole floor
    half, _ = stipple.line_density(dark, 1500, 1.5, floor=0.2, floor_mask=soft)
    whole, _ = stipple.line_density(dark, 1500, 1.5, floor=0.2, floor_mask=oval)
    none, _ = stipple.line_density(dark, 1500, 1.5)
    assert none[oval].sum() < half[oval].sum() < whole[oval].sum()
    # a floor that alone needs more points than the budget: no ink beyond it, the count holds
    density, ink = stipple.line_density(dark, 50, 1.5, floor=1.0, floor_mask=oval)
    assert ink == 0.0 and density.sum() == pytest.approx(50)
    assert np.allclose(density[oval], density[oval][0]) and (density[~oval] == 0).all()
