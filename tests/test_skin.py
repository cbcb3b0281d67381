"""The skin measures (output/skin.py): the skin's gap to the line and the longest straight
piece on the skin, in face widths, on the astronaut's FaceMesh landmarks."""

from __future__ import annotations

import numpy as np
import pytest
import skimage.data

from chitrakar.output.skin import skin_measures
from chitrakar.person import face, face_geometry


@pytest.fixture(scope="module")
def marks() -> tuple[np.ndarray, tuple[int, int, int]]:
    rgb = skimage.data.astronaut() / 255.0
    points = face.face_landmarks(rgb)
    assert points is not None
    return points, rgb.shape


def serpentine(box: tuple[float, float, float, float], rows: int) -> np.ndarray:
    """A closed line sweeping the box in ``rows`` rows (back along the left edge)."""
    x0, y0, x1, y1 = box
    ys = np.linspace(y0, y1, rows)
    pts = []
    for k, y in enumerate(ys):
        pts += [(x0 + 1, y), (x1, y)] if k % 2 == 0 else [(x1, y), (x0 + 1, y)]
    pts.append((x0, y1 + 1))
    pts.append((x0, y0 - 1))
    return np.asarray(pts, float)


def face_box(points: np.ndarray) -> tuple[float, float, float, float]:
    oval = points[list(face_geometry.FACE_OVAL)]
    return (*oval.min(axis=0), *oval.max(axis=0))  # type: ignore[return-value]


def test_a_dense_line_leaves_small_gaps_and_a_far_one_large(marks: tuple) -> None:
    points, shape = marks
    box = face_box(points)
    width = face_geometry.face_width(points)
    dense = skin_measures(serpentine(box, 60), points, shape)
    sparse = skin_measures(serpentine(box, 6), points, shape)
    assert dense.face_width_px == pytest.approx(width)
    # rows a 59th of the face's height apart: no skin pixel is more than half a row from one
    height = box[3] - box[1]
    assert dense.gap_p99 <= 0.5 * height / 59 / width + 0.01
    assert sparse.gap_p99 > 4 * dense.gap_p99
    far = np.array([[0, 0], [20, 0], [20, 20], [0, 20]], float)  # a square in a corner
    assert skin_measures(far, points, shape).gap_p99 > 1.0  # the whole face is bare


def test_a_long_straight_piece_cannot_be_hidden_by_splitting_it(marks: tuple) -> None:
    points, shape = marks
    x0, y0, x1, y1 = face_box(points)
    width = face_geometry.face_width(points)
    cy = (y0 + y1) / 2
    a, b = (x0 + 0.2 * width, cy), (x1 - 0.2 * width, cy)  # across the face, inside it
    outside = [(x1 + 40, cy), (x1 + 40, y1 + 40), (x0 - 40, y1 + 40), (x0 - 40, cy)]
    one_edge = np.array([a, b, *outside], float)
    split = np.array([a, *np.linspace(a, b, 12)[1:-1], b, *outside], float)
    straight = np.hypot(b[0] - a[0], b[1] - a[1]) / width
    for line in (one_edge, split):
        assert skin_measures(line, points, shape).straight_max == pytest.approx(straight)
    # the same span walked as a zigzag is not straight: its pieces are short
    zig = np.linspace(a, b, 25)
    zig[1::2, 1] += 0.06 * width
    zigzag = np.array([*zig, *outside], float)
    assert skin_measures(zigzag, points, shape).straight_max < 0.15


def test_strokes_along_a_feature_or_the_outline_are_not_cracks(marks: tuple) -> None:
    # a brow, a lip or the jaw is drawn with straight strokes along it on purpose: the measure
    # counts pieces on the skin, away from the features and the face's outline
    points, shape = marks
    width = face_geometry.face_width(points)
    oval = np.zeros(shape[:2], bool)
    ox, oy = points[list(face_geometry.FACE_OVAL), 0], points[list(face_geometry.FACE_OVAL), 1]
    from skimage.draw import polygon

    oval[polygon(oy, ox, shape[:2])] = True
    features = oval & ~face_geometry.skin_mask(shape, points)
    # the longest row of feature pixels (a brow's, an eye's or the lips'), stroked straight
    runs = [(int(r.sum()), y) for y, r in enumerate(features)]
    _, y = max(runs)
    xs = np.flatnonzero(features[y])
    a, b = (xs.min() + 0.5, y + 0.5), (xs.max() + 0.5, y + 0.5)
    x0, _, x1, y1 = face_box(points)
    outside = [(x1 + 40, y), (x1 + 40, y1 + 40), (x0 - 40, y1 + 40), (x0 - 40, y)]
    along_feature = np.array([a, *np.linspace(a, b, 12)[1:-1], b, *outside], float)
    assert (b[0] - a[0]) / width > 0.15  # a long stroke, had it been on the skin
    assert skin_measures(along_feature, points, shape).straight_max < 0.05
    # along the jaw: the oval's own lower points, in a straight run between two of them
    low = np.argsort(oy)[-2:]
    jaw = np.array([(ox[k], oy[k] - 1) for k in low] + outside[1:3], float)
    assert skin_measures(jaw, points, shape).straight_max < 0.05


def test_bad_input(marks: tuple) -> None:
    points, shape = marks
    with pytest.raises(ValueError, match="vertices"):
        skin_measures(np.zeros((2, 2)), points, shape)
    with pytest.raises(ValueError, match="landmarks"):
        skin_measures(np.zeros((5, 2)), np.zeros((10, 2)), shape)
