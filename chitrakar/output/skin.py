"""How the line covers the face's skin, in measures a longer line cannot game.

Two numbers, both in face widths (:func:`chitrakar.person.face_geometry.face_width`), so that
they compare across photos, sizes and point counts:

- ``gap_p99``: the 99th percentile, over the skin's pixels (FaceMesh's face oval minus the
  features, :func:`chitrakar.person.face_geometry.skin_mask`), of the distance to the nearest
  point of the line. A bare patch of cheek is a large gap, however the rest is drawn.
- ``straight_max``: the longest nearly straight piece of the line on the skin (consecutive
  edges, every vertex on the skin, whose chord is at least :data:`STRAIGHTNESS` of their
  length along the line), its vertices at least :data:`EDGE_MARGIN` inside the face's outline
  and its chord mostly over the skin, that far from the features. Splitting a long edge
  into short collinear ones does not shorten it: the crack across the skin is the same. The
  features and the face's outline are left out, with a margin: a brow, a lip or the jaw is drawn
  with nearly straight strokes along it on purpose (measured over the whole face oval, the
  brows' strokes were the longest piece of every engraved 30,000-point drawing of the likeness
  benchmark, 0.12-0.28 face widths; on the skin alone, the strokes along the brows and the jaw
  just outside their outlines, 0.15).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import ndimage

from ..person.face_geometry import FACE_OVAL, NUM_LANDMARKS, face_width, skin_mask

#: A piece of line is "nearly straight" when its chord is at least this share of its length.
STRAIGHTNESS = 0.97
#: Face widths: how far inside the skin (from the features and the face's outline) a straight
#: piece's vertices must be to count (the strokes along a brow or the jaw lie within it).
EDGE_MARGIN = 0.03


@dataclass(frozen=True)
class SkinMeasures:
    """How the line covers the skin; lengths in face widths.

    Attributes
    ----------
    gap_p99 : float
        99th percentile of the skin's distance to the line.
    straight_max : float
        The longest nearly straight piece of line on the skin (its chord).
    face_width_px : float
        The face width the two are measured in, pixels.
    """

    gap_p99: float
    straight_max: float
    face_width_px: float

    def as_dict(self) -> dict[str, float]:
        return {k: round(v, 5) for k, v in asdict(self).items()}


def skin_measures(
    vertices: np.ndarray, landmarks: np.ndarray, shape: tuple[int, ...]
) -> SkinMeasures:
    """The skin measures of a closed line over a face.

    Parameters
    ----------
    vertices : (N, 2) float ndarray
        The closed line, ``(x, y)`` pixels of the image of ``shape`` (the last vertex joins
        the first).
    landmarks : (468, 2) float ndarray
        The sitter's FaceMesh landmarks on that image.
    shape : tuple
        The image's shape, ``(H, W[, 3])``.

    Returns
    -------
    SkinMeasures
    """
    xy = np.asarray(vertices, np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 3:
        raise ValueError(f"expected (N >= 3, 2) vertices, got {xy.shape}")
    marks = np.asarray(landmarks, np.float64)
    if marks.ndim != 2 or marks.shape[0] != NUM_LANDMARKS or not np.isfinite(marks).all():
        raise ValueError(f"expected {NUM_LANDMARKS} finite FaceMesh landmarks, got {marks.shape}")
    width = face_width(marks)
    if not width > 0:
        raise ValueError("the landmarks span no width")
    skin = skin_mask(shape, marks)  # once, for both measures
    return SkinMeasures(
        gap_p99=_gap_p99(xy, skin) / width,
        straight_max=_straight_max(xy, marks, skin, EDGE_MARGIN * width) / width,
        face_width_px=width,
    )


#: The line is drawn for the distance transform on a grid this many times finer than the photo.
_OVERSAMPLE = 2


def _gap_p99(xy: np.ndarray, skin: np.ndarray) -> float:
    if not skin.any():
        return 0.0
    # only the face's box matters: the line is drawn there, on a finer grid, and every skin
    # pixel's distance read off the distance transform of the drawn line
    rows, cols = np.nonzero(skin)
    margin = max(skin.shape) // 8 + 2
    y0, y1 = max(rows.min() - margin, 0), min(rows.max() + margin + 1, skin.shape[0])
    x0, x1 = max(cols.min() - margin, 0), min(cols.max() + margin + 1, skin.shape[1])
    k = _OVERSAMPLE
    grid = np.ones(((y1 - y0) * k, (x1 - x0) * k), bool)
    closed = np.vstack([xy, xy[:1]])
    a, b = closed[:-1], closed[1:]
    steps = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) * k * 2).astype(int), 1)
    t = np.concatenate([np.arange(n) / n for n in steps])
    start = np.repeat(a, steps, axis=0)
    points = start + (np.repeat(b, steps, axis=0) - start) * t[:, None]
    px = np.floor((points[:, 0] - x0) * k).astype(int)
    py = np.floor((points[:, 1] - y0) * k).astype(int)
    inside = (px >= 0) & (py >= 0) & (px < grid.shape[1]) & (py < grid.shape[0])
    grid[py[inside], px[inside]] = False
    if grid.all():  # the line never comes near the face
        return float(np.hypot(*skin.shape))
    distance = ndimage.distance_transform_edt(grid) / k
    # each skin pixel's centre on the fine grid
    sy = ((rows - y0) * k + k // 2).clip(0, grid.shape[0] - 1)
    sx = ((cols - x0) * k + k // 2).clip(0, grid.shape[1] - 1)
    return float(np.percentile(distance[sy, sx], 99))


def _straight_max(
    xy: np.ndarray, landmarks: np.ndarray, skin: np.ndarray, margin_px: float
) -> float:
    from skimage.draw import polygon

    height, width = skin.shape
    oval_xy = np.asarray(landmarks, np.float64)[list(FACE_OVAL), :2]
    oval = np.zeros((height, width), bool)
    oval[polygon(oval_xy[:, 1], oval_xy[:, 0], (height, width))] = True
    features = oval & ~skin
    # a piece's vertices keep the margin from the face's outline; its chord must run mostly
    # over the skin, not along a feature (a brow's or a lip's strokes)
    inner = ndimage.distance_transform_edt(oval) > margin_px
    open_skin = ndimage.distance_transform_edt(~features) > margin_px
    px = np.floor(xy).astype(np.int64)
    held = (px[:, 0] >= 0) & (px[:, 1] >= 0) & (px[:, 0] < width) & (px[:, 1] < height)
    inside = np.zeros(len(xy), bool)
    inside[held] = inner[px[held, 1], px[held, 0]]
    n = len(xy)
    # along the closed line, the vertices twice over so that a piece may run through the start
    loop = np.vstack([xy, xy])
    inside2 = np.concatenate([inside, inside])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(loop, axis=0), axis=1))])
    start = np.arange(n)
    along = np.linspace(0.0, 1.0, 17)

    def over_skin(begin: np.ndarray, ends: np.ndarray) -> np.ndarray:
        a, b = loop[begin], loop[ends]
        points = a[:, None, :] + (b - a)[:, None, :] * along[None, :, None]
        q = np.floor(points).astype(np.int64)
        qx, qy = q[..., 0].clip(0, width - 1), q[..., 1].clip(0, height - 1)
        return open_skin[qy, qx].mean(axis=1) >= 0.5

    # every start at once: the piece from i grows one edge at a time while it stays inside
    # and nearly straight (pieces are a few edges long, so few rounds)
    alive = inside.copy()
    best = 0.0
    for w in range(1, n):
        ends = start[alive] + w
        begin = start[alive]
        chord = np.linalg.norm(loop[ends] - loop[begin], axis=1)
        ok = inside2[ends] & (chord >= STRAIGHTNESS * (arc[ends] - arc[begin]))
        if not ok.any():
            break
        longer = ok & (chord > best)
        if longer.any():
            counted = over_skin(begin[longer], ends[longer])
            if counted.any():
                best = float(chord[longer][counted].max())
        alive[begin[~ok]] = False
    return best
