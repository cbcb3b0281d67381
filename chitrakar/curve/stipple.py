"""Stage 4: stippling: dark areas get dense points, light areas sparse ones.

Two stipplers, a named choice (:data:`STIPPLERS`), both placing exactly N distinct points
with density following a weight map (darkness ``(1 - tone) ** gamma`` times the person's
alpha, so none fall in the background):

* ``probabilistic`` (the paper's intensity-based probabilistic stippling, made exact): N
  distinct pixels drawn without replacement with probability proportional to the weight, by
  the Efraimidis-Spirakis method (key ``log(u) / w`` for uniform ``u``, keep the N largest),
  one point each at a random sub-pixel position on a 1/1024-pixel lattice.
* ``voronoi`` (weighted Voronoi stippling, Secord 2002, what StippleGen and Kaplan & Bosch's
  TSP art use): Lloyd relaxation of those points towards the weighted centroids of their
  Voronoi cells on the pixel grid, which spaces them evenly for their local density and
  removes the probabilistic method's clumps and holes.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..errors import ParameterError
from ..params import MAX_POINTS, MIN_POINTS
from ..params import STIPPLERS as NAMES

#: Sub-pixel lattice of the jitter (points are multiples of 1/JITTER_STEPS px, plus half a step).
JITTER_STEPS = 1024


def darkness(
    tone: np.ndarray, alpha: np.ndarray | None = None, *, gamma: float = 1.0
) -> np.ndarray:
    """Per-pixel stipple weight: ``(1 - tone) ** gamma``, zero where ``alpha`` is zero."""
    if gamma <= 0:
        raise ParameterError(f"gamma must be positive, got {gamma}")
    weight = np.clip(1.0 - tone, 0.0, 1.0) ** gamma
    if alpha is not None:
        weight = weight * alpha
    return weight


#: Line length per unit area of a tour through N stipples over area A, in units of sqrt(N / A),
#: per stippler, as measured on uniform density (docs/decisions.md). Evenly spaced (Voronoi)
#: stipples are joined by edges about one spacing long; random ones by the shorter edges of a
#: random tour (Beardwood-Halton-Hammersley: 0.7124 asymptotically).
LINE_PER_POINT = {"voronoi": 0.96, "probabilistic": 0.74}
#: The darkest coverage the tone mapping aims for: the last few percent of a fully inked area cost
#: many more points (coverage saturates), which is better spent elsewhere.
MAX_COVERAGE = 0.92


def line_density(
    darkness: np.ndarray,
    n_points: int,
    pen_px: float,
    *,
    stippler: str = "voronoi",
    max_coverage: float = MAX_COVERAGE,
    floor: float = 0.0,
    floor_mask: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """Stipple density for a line drawing whose ink follows ``darkness``.

    A tour through stipples of density ``rho`` (points per px²) lays about
    ``k * sqrt(rho)`` px of line per px² (``k`` = :data:`LINE_PER_POINT`), so a pen ``pen_px``
    wide inks a fraction ``1 - exp(-pen_px * k * sqrt(rho))`` of it (lines placed at random
    over each other; measured on rendered drawings in ``tests/test_stipple.py``). Ink grows with
    the square root of the density, not linearly: a density proportional to darkness (the
    paper's mapping) draws light skin far too dark. This inverts the relation: the density is
    chosen so that the coverage is ``ink * darkness``, with one scale ``ink`` for the whole
    image set by the point budget (solved by bisection).

    Parameters
    ----------
    darkness : (H, W) float ndarray in [0, 1]
        Target ink coverage (0 paper white, 1 solid ink), zero outside the person.
    n_points : int
        The point budget.
    pen_px : float
        Pen width in pixels of the working image.
    stippler : str
        Which stippler will place the points (its tours have different edge lengths).
    max_coverage : float
        Coverage targets are capped here (saturation).
    floor : float
        Added to the square root of the density inside ``floor_mask`` (points^0.5 per px:
        1 / the largest stipple spacing there, in px), before the ink scale is solved, so
        that area is never drawn sparser than that (the engraved style's skin). 0: no floor.
    floor_mask : (H, W) bool or float ndarray, optional
        Where the floor holds (darkness 0 included), or its share of the floor in [0, 1]
        at each pixel (in 1/64 steps: a soft edge); None: nowhere.

    Returns
    -------
    density : (H, W) float64 ndarray
        Expected points per pixel; sums to ``n_points``.
    ink : float
        The coverage reached per unit of darkness (1: the drawing's coverage equals
        ``darkness``; below 1 the budget is too small for the pen and the drawing is lighter
        by that factor; above 1 too large, and it is darker, capped at ``max_coverage``).

    Examples
    --------
    >>> import numpy as np
    >>> dark = np.zeros((100, 100)); dark[:, :50] = 0.2; dark[:, 50:] = 0.8
    >>> density, ink = line_density(dark, 2000, 2.0)
    >>> ratio = density[0, 99] / density[0, 0]   # 4 x darker needs about 28 x the points
    >>> bool(20 < ratio < 40), round(float(density.sum()))
    (True, 2000)
    """
    if not (np.isfinite(pen_px) and pen_px > 0):
        raise ParameterError(f"pen width must be a positive number of pixels, got {pen_px}")
    if stippler not in LINE_PER_POINT:
        raise ParameterError(f"unknown stippler {stippler!r}; choose from {sorted(LINE_PER_POINT)}")
    dark = np.clip(np.nan_to_num(darkness, nan=0.0), 0.0, 1.0)
    line = pen_px * LINE_PER_POINT[stippler]
    if floor_mask is not None and floor > 0 and np.any(floor_mask):
        return _floored_line_density(dark, n_points, line, max_coverage, floor, floor_mask)
    values = dark[dark > 0]
    if not len(values):
        return np.zeros_like(dark), 0.0
    # the ink scale is solved on a histogram of the darkness (4,096 levels: the count it gives
    # is within 0.1 % of the exact sum, and the density is rescaled to the budget at the end),
    # 60 bisection steps on 4,096 values instead of on every pixel
    counts, edges = np.histogram(values, bins=4096, range=(0.0, 1.0))
    levels = 0.5 * (edges[:-1] + edges[1:])
    levels, counts = levels[counts > 0], counts[counts > 0]

    def points_at(ink: float) -> float:
        coverage = np.minimum(ink * levels, max_coverage)
        return float((counts * (np.log1p(-coverage) / line) ** 2).sum())

    lo, hi = 0.0, 1.0
    while points_at(hi) < n_points and hi * levels[0] < max_coverage:
        lo, hi = hi, hi * 2.0  # until the budget is reached or every level saturates
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if points_at(mid) < n_points else (lo, mid)
    ink = 0.5 * (lo + hi)
    density = (np.log1p(-np.minimum(ink * dark, max_coverage)) / line) ** 2
    # beyond saturation the points are spread in proportion: darker than asked, never fewer
    density *= n_points / max(float(density.sum()), 1e-300)
    return density, ink


def _floored_line_density(
    dark: np.ndarray,
    n_points: int,
    line: float,
    max_coverage: float,
    floor: float,
    floor_mask: np.ndarray,
) -> tuple[np.ndarray, float]:
    """:func:`line_density` with ``sqrt(density) = sqrt(line density) + floor x weight``
    (``floor_mask``'s weight): the ink scale solved on a histogram of the darkness per weight
    step (at weight 0 darkness 0 draws nothing; above it, it still gets the floor)."""
    # the mask's weights in 1/64 steps: one histogram per step (a boolean mask is one)
    weight = np.round(np.clip(np.asarray(floor_mask, np.float64), 0.0, 1.0) * 64.0) / 64.0
    bins = np.linspace(0.0, 1.0, 4097)
    centres = 0.5 * (bins[:-1] + bins[1:])
    groups = []  # (levels, counts, added sqrt density) of each part
    for step in np.unique(weight):
        values = dark[weight == step]
        counts, _ = np.histogram(values[values > 0], bins=bins)
        # darkness 0 draws nothing without the floor; with it, it still gets the floor
        levels = np.concatenate([[0.0], centres])
        counts = np.concatenate([[np.count_nonzero(values == 0) if step > 0 else 0], counts])
        keep = counts > 0
        groups.append((levels[keep], counts[keep], float(floor * step)))
    positive = [lv[lv > 0].min() for lv, _, _ in groups if np.any(lv > 0)]

    def points_at(ink: float) -> float:
        total = 0.0
        for levels, counts, added in groups:
            root = -np.log1p(-np.minimum(ink * levels, max_coverage)) / line + added
            total += float((counts * root**2).sum())
        return total

    lo, hi = 0.0, 1.0
    if points_at(0.0) >= n_points or not positive:
        hi = 0.0  # the floor alone takes the budget: no ink beyond it
    else:
        while points_at(hi) < n_points and hi * min(positive) < max_coverage:
            lo, hi = hi, hi * 2.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if points_at(mid) < n_points else (lo, mid)
    ink = 0.5 * (lo + hi)
    root = -np.log1p(-np.minimum(ink * dark, max_coverage)) / line + floor * weight
    density = root**2
    density *= n_points / max(float(density.sum()), 1e-300)
    return density, ink


def _check_count(n_points: int, weights: np.ndarray) -> None:
    if not MIN_POINTS <= n_points <= MAX_POINTS:
        raise ParameterError(
            f"number of points must be between {MIN_POINTS} and {MAX_POINTS:,}, got {n_points:,}"
        )
    available = int(np.count_nonzero(weights > 0))
    if n_points > available:
        raise ParameterError(
            f"{n_points:,} points is more than the {available:,} pixels with any darkness "
            "in this image",
            param="points",
            advice="use fewer points or a larger {max_size}",
        )


def probabilistic_stipple(
    tone: np.ndarray,
    n_points: int,
    *,
    alpha: np.ndarray | None = None,
    gamma: float = 1.0,
    rng: np.random.Generator | int | None = None,
    weights: np.ndarray | None = None,
) -> np.ndarray:
    """Place exactly ``n_points`` distinct stipples, dense where ``tone`` is dark.

    Parameters
    ----------
    tone : (H, W) float ndarray in [0, 1]
        0 black, 1 white.
    n_points : int
        Number of points, 3 ..= 1,000,000.
    alpha : (H, W) float ndarray, optional
        Person mask; no point lands where it is 0.
    gamma : float
        Darkness exponent; > 1 pushes points into the darkest areas.
    rng : numpy.random.Generator | int | None
    weights : (H, W) float ndarray, optional
        A ready weight map instead of ``darkness(tone, alpha, gamma)``.

    Returns
    -------
    (n_points, 2) float64 ndarray of (x, y) pixel coordinates.

    Raises
    ------
    ParameterError
        If ``n_points`` is out of range or more than the pixels with any darkness.

    Examples
    --------
    >>> import numpy as np
    >>> tone = np.ones((64, 64)); tone[:, :32] = 0.0   # left half black
    >>> pts = probabilistic_stipple(tone, 500, rng=1)
    >>> bool((pts[:, 0] < 32).all())
    True
    """
    rng = np.random.default_rng(rng)
    if weights is None:
        weights = darkness(tone, alpha, gamma=gamma)
    _check_count(n_points, weights)
    weight = weights.ravel()
    candidates = np.flatnonzero(weight > 0)
    u = 1.0 - rng.random(len(candidates))  # in (0, 1], so log is finite
    keys = np.log(u) / weight[candidates]
    chosen = candidates[np.argpartition(-keys, n_points - 1)[:n_points]]
    chosen.sort()  # a canonical order: row-major, independent of argpartition internals
    rows, cols = np.divmod(chosen, weights.shape[1])
    jitter = (rng.integers(0, JITTER_STEPS, size=(n_points, 2)) + 0.5) / JITTER_STEPS
    return np.column_stack([cols + jitter[:, 0], rows + jitter[:, 1]]).astype(np.float64)


def voronoi_stipple(
    weights: np.ndarray,
    n_points: int,
    *,
    rng: np.random.Generator | int | None = None,
    iterations: int = 6,
    tolerance: float = 0.02,
    start: np.ndarray | None = None,
) -> np.ndarray:
    """Weighted Voronoi stippling by Lloyd relaxation on the pixel grid.

    Parameters
    ----------
    weights : (H, W) float ndarray
        Density (>= 0); points stay on pixels with positive weight.
    n_points : int
    rng : numpy.random.Generator | int | None
        Seeds the starting points (the probabilistic stippling of ``weights``).
    iterations : int
        Most Lloyd iterations.
    tolerance : float
        Stop when the mean point displacement of an iteration falls below this (pixels).
    start : (n_points, 2) ndarray, optional
        Starting points instead of the probabilistic stippling.

    Returns
    -------
    (n_points, 2) float64 ndarray
        Points ``(x, y)`` on the 1/1024-pixel lattice.

    Notes
    -----
    Pixels are assigned to their nearest point through a KD-tree, then, while points move
    little, by checking only the previous owner's 12 nearest points (a full KD-tree pass every
    8 iterations corrects any miss). Centroids are weighted sums by ``bincount``. Six
    iterations are the default (why, and what they cost: docs/decisions.md).
    """
    from scipy.spatial import cKDTree

    from ._voronoi import assign_nearest

    rng = np.random.default_rng(rng)
    points = (
        probabilistic_stipple(1.0 - np.clip(weights, 0, 1), n_points, rng=rng, weights=weights)
        if start is None
        else np.asarray(start, float).copy()
    )
    rows, cols = np.nonzero(weights > 0)
    w = weights[rows, cols].astype(np.float64)
    px = cols + 0.5
    py = rows + 0.5
    pixels = np.column_stack([px, py])
    k = min(12, n_points - 1)
    owner = np.empty(len(px), np.int64)
    wx, wy = w * px, w * py
    neighbours = np.empty((0, k), np.int64)
    for it in range(iterations):
        if it % 8 == 0:
            owner[:] = cKDTree(points).query(pixels, workers=-1)[1]
        else:
            if it % 2 == 1:  # points move a fraction of their spacing: neighbours hold longer
                tree = cKDTree(points)
                neighbours = np.asarray(tree.query(points, k=k + 1, workers=-1)[1][:, 1:])
                neighbours = np.ascontiguousarray(neighbours, np.int64)
            assign_nearest(px, py, points, owner, neighbours)
        mass = np.bincount(owner, weights=w, minlength=n_points)
        cx = np.bincount(owner, weights=wx, minlength=n_points)
        cy = np.bincount(owner, weights=wy, minlength=n_points)
        has = mass > 0
        new = points.copy()
        new[has, 0] = cx[has] / mass[has]
        new[has, 1] = cy[has] / mass[has]
        shift = float(np.hypot(*(new - points).T).mean())
        points = new
        if shift < tolerance:
            break
    # a centroid of a cell that wraps around a concave edge can fall just outside the weight
    # map: move it to the nearest weighted pixel of its own cell
    col = np.clip(np.floor(points[:, 0]).astype(int), 0, weights.shape[1] - 1)
    row = np.clip(np.floor(points[:, 1]).astype(int), 0, weights.shape[0] - 1)
    outside = np.flatnonzero(weights[row, col] <= 0)
    if len(outside):
        points[outside] = pixels[cKDTree(pixels).query(points[outside])[1]]
    # on the same exact lattice as the probabilistic stipples, and distinct
    points = (np.floor(points * JITTER_STEPS) + 0.5) / JITTER_STEPS
    _, first = np.unique(points, axis=0, return_index=True)
    if len(first) < n_points:  # two points on one lattice cell: nudge the later ones apart
        dup = np.setdiff1d(np.arange(n_points), first)
        points[dup] += rng.integers(1, 8, (len(dup), 2)) / JITTER_STEPS
    return points


def _voronoi(
    tone: np.ndarray,
    n_points: int,
    *,
    alpha: np.ndarray | None = None,
    gamma: float = 1.0,
    rng: np.random.Generator | int | None = None,
    weights: np.ndarray | None = None,
) -> np.ndarray:
    if weights is None:
        weights = darkness(tone, alpha, gamma=gamma)
    _check_count(n_points, weights)
    return voronoi_stipple(weights, n_points, rng=rng)


#: Stipplers by name (:data:`chitrakar.params.STIPPLERS`, in that order):
#: ``f(tone, n_points, *, alpha, gamma, rng, weights) -> points``.
STIPPLERS: dict[str, Callable[..., np.ndarray]] = dict(
    zip(NAMES, (_voronoi, probabilistic_stipple), strict=True)
)


def stipple(
    tone: np.ndarray,
    n_points: int,
    *,
    method: str = "probabilistic",
    alpha: np.ndarray | None = None,
    gamma: float = 1.0,
    rng: np.random.Generator | int | None = None,
    weights: np.ndarray | None = None,
) -> np.ndarray:
    """Front door of the stage: dispatch to the stippler called ``method``.

    ``weights`` (a density map) replaces ``darkness(tone, alpha, gamma)`` when given.
    """
    if method not in STIPPLERS:
        raise ParameterError(f"unknown stippler {method!r}; choose from {sorted(STIPPLERS)}")
    return STIPPLERS[method](tone, n_points, alpha=alpha, gamma=gamma, rng=rng, weights=weights)
