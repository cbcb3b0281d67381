"""Between tour and uncrossing: the vertices nudged so that the line's ink follows the density.

A tour through well spaced stipples still inks unevenly at the scale of a few line spacings:
the maze clumps in one place and leaves a gap in the next, and that texture is what a viewer
(and a face recogniser) sees instead of the shading. :func:`refine_vertices` moves each vertex
a little, over a few rounds, up the gradient of the (blurred) shortfall of line against its
target, so that lines drift from where there is too much ink to where there is too little.
The tour's order is kept; crossings the moves make are removed by the uncrossing stage that
follows (the curve is verified simple after it, as always).
"""

from __future__ import annotations

import numpy as np

#: Each round moves a vertex by at most this many pixels (the rounds:
#: :data:`chitrakar.params.DEFAULT_REFINE`).
REFINE_STEP = 0.5
#: The ink is compared at this scale (pixels of the working image).
REFINE_SIGMA = 2.0
#: The moves are smoothed along the curve this many times (a 1-2-1 filter).
REFINE_SMOOTH = 2


def line_ink(vertices: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W) line length per pixel of the closed curve (drawn 1 px wide, anti-aliased by 2 x 2
    supersampling): the one 1 px measure of a line, which
    :func:`chitrakar.output.score.line_darkness` scores too (a line at the pen's width is
    :func:`chitrakar.output.render.render_drawing`)."""
    from PIL import Image, ImageDraw

    canvas = Image.new("L", (width * 2, height * 2), 255)
    pts = np.vstack([vertices, vertices[:1]]) * 2.0
    ImageDraw.Draw(canvas).line(pts.ravel().tolist(), fill=0, width=2)
    image = np.asarray(canvas.reduce(2), np.float32)
    return (1.0 - image / np.float32(255.0)).astype(np.float64)


def refine_vertices(
    vertices: np.ndarray,
    density: np.ndarray,
    *,
    rounds: int,
    person: np.ndarray | None = None,
    step: float | None = None,
    sigma: float | None = None,
) -> np.ndarray:
    """The closed curve's vertices moved so its line length follows ``sqrt(density)``.

    Parameters
    ----------
    vertices : (N, 2) float ndarray
        The curve in tour order (``(x, y)`` pixels).
    density : (H, W) float ndarray
        Stipple density; the line a tour lays per unit area is proportional to its square
        root (:func:`chitrakar.curve.stipple.line_density`), which is the target here.
    rounds : int
        Rounds of moves (0: the vertices as they are).
    person : (H, W) bool ndarray, optional
        No vertex is moved off it (nor off the density's support).
    step : float, optional
        Largest move of a vertex in one round, in pixels (default :data:`REFINE_STEP`).
    sigma : float, optional
        Scale of the comparison, in pixels (default :data:`REFINE_SIGMA`).

    Returns
    -------
    (N, 2) float64 ndarray
        The moved vertices, in the same order (not snapped, not checked for crossings).
    """
    from scipy import ndimage

    step = REFINE_STEP if step is None else float(step)
    sigma = REFINE_SIGMA if sigma is None else float(sigma)
    xy = np.array(vertices, np.float64)
    if rounds <= 0 or len(xy) < 3:
        return xy
    height, width = density.shape
    allowed = density > 0
    if person is not None:
        allowed &= person
    target = ndimage.gaussian_filter(np.sqrt(np.maximum(density, 0.0)), sigma)
    inside = allowed.sum()
    if inside == 0:
        return xy
    for _ in range(rounds):
        drawn = ndimage.gaussian_filter(line_ink(xy, width, height), sigma)
        scale = drawn[allowed].sum() / max(target[allowed].sum(), 1e-12)
        shortfall = scale * target - drawn  # > 0: more line is wanted here
        gy, gx = np.gradient(shortfall)
        at = [xy[:, 1] - 0.5, xy[:, 0] - 0.5]
        g = np.column_stack(
            [
                ndimage.map_coordinates(gx, at, order=1, mode="nearest"),
                ndimage.map_coordinates(gy, at, order=1, mode="nearest"),
            ]
        )
        for _ in range(REFINE_SMOOTH):  # a line moves as a whole: no spikes
            g = 0.25 * np.roll(g, 1, axis=0) + 0.5 * g + 0.25 * np.roll(g, -1, axis=0)
        norm = np.hypot(g[:, 0], g[:, 1])
        typical = float(np.percentile(norm, 90)) or 1.0
        move = g * (step / typical)
        long = norm > typical  # at most ``step``
        move[long] *= (typical / norm[long])[:, None]
        new = xy + move
        col = np.floor(new[:, 0]).astype(np.int64)
        row = np.floor(new[:, 1]).astype(np.int64)
        ok = (col >= 0) & (col < width) & (row >= 0) & (row < height)
        ok[ok] = allowed[row[ok], col[ok]]
        xy[ok] = new[ok]
    return xy


def snap_distinct(moved: np.ndarray, original: np.ndarray) -> np.ndarray:
    """``moved`` on the points' lattice (1/1024 px), each one distinct: a vertex that lands on
    another goes back to where it was (``original``, distinct itself)."""
    from .stipple import JITTER_STEPS

    out = (np.floor(moved * JITTER_STEPS) + 0.5) / JITTER_STEPS
    for _ in range(4):
        _, first = np.unique(out, axis=0, return_index=True)
        if len(first) == len(out):
            return out
        keep = np.zeros(len(out), bool)
        keep[first] = True
        out[~keep] = original[~keep]
    return np.array(original, np.float64)  # still not distinct: no moves at all
