from __future__ import annotations

import numpy as np
import pytest
import skimage.data
from scipy import ndimage

from chitrakar import params
from chitrakar.curve import stipple
from chitrakar.errors import ParameterError
from chitrakar.person import face, face_geometry, importance


@pytest.fixture(scope="module")
def astronaut_marks() -> tuple[np.ndarray, np.ndarray]:
    rgb = skimage.data.astronaut() / 255.0
    marks = face.face_landmarks(rgb)
    assert marks is not None
    return rgb, marks


def test_the_face_gets_more_points_per_area_than_clothes_of_the_same_darkness(
    astronaut_marks: tuple[np.ndarray, np.ndarray],
) -> None:
    rgb, marks = astronaut_marks
    dark = np.full(rgb.shape[:2], 0.5)  # one darkness everywhere: only the map differs
    target = importance.portrait_darkness(dark, marks, features=0.0, stretch=False)
    density, _ = stipple.line_density(target, 10_000, 1.5)
    points = stipple.voronoi_stipple(density, 10_000, rng=1)
    cols, rows = np.floor(points).astype(int).T
    oval = importance.face_oval_mask(rgb.shape, marks)
    clothes = np.zeros_like(oval)
    clothes[420:, :] = True  # the suit, well below the chin (y ~ 240 px)
    per_area_face = oval[rows, cols].sum() / oval.sum()
    per_area_clothes = clothes[rows, cols].sum() / clothes.sum()
    assert per_area_face > 4 * per_area_clothes
    # the clothes are drawn at the body weight of their darkness, the face at its own
    assert target[450, 256] == pytest.approx(0.5 * params.DEFAULT_BODY * importance.BEYOND_FACE)
    assert target[oval].min() == pytest.approx(0.5)  # under the dark cap: as it is


def test_features_are_darkened_and_large_dark_areas_capped(
    astronaut_marks: tuple[np.ndarray, np.ndarray],
) -> None:
    rgb, marks = astronaut_marks
    dark = np.full(rgb.shape[:2], 0.9)
    target = importance.portrait_darkness(dark, marks, body=1.0, stretch=False)
    features = face_geometry.feature_mask(rgb.shape[:2], marks) > 0.99
    oval = importance.face_oval_mask(rgb.shape, marks)
    assert target[features].min() == pytest.approx(1.0, abs=1e-3)  # kept dark (and darker)
    assert target[
        oval & ~(face_geometry.feature_mask(rgb.shape[:2], marks) > 0)
    ].max() == pytest.approx(importance.DARK_CAP)


def test_face_stretch_spreads_the_face_tones(
    astronaut_marks: tuple[np.ndarray, np.ndarray],
) -> None:
    rgb, marks = astronaut_marks
    grey = rgb.mean(axis=2)
    dark = 0.3 + 0.2 * (1.0 - grey)  # a flat, low-contrast photo
    oval = importance.face_oval_mask(rgb.shape, marks)
    out = importance.portrait_darkness(dark, marks, features=0.0, cap=1.0, face_gamma=1.0)
    assert np.ptp(out[oval]) > 1.8 * np.ptp(dark[oval])


def test_without_a_face_the_darkness_is_kept_and_bad_weights_refused() -> None:
    dark = np.random.default_rng(0).random((30, 40))
    assert np.array_equal(importance.portrait_darkness(dark), dark)
    with pytest.raises(ParameterError, match="body"):
        importance.portrait_darkness(dark, body=1.5)
    with pytest.raises(ParameterError, match="feature"):
        importance.portrait_darkness(dark, features=float("nan"))


def test_beyond_the_face_the_hair_is_drawn_lighter_and_the_features_kept(
    astronaut_marks: tuple[np.ndarray, np.ndarray],
) -> None:
    rgb, marks = astronaut_marks
    dark = np.full(rgb.shape[:2], 0.5)
    kept = importance.portrait_darkness(dark, marks, stretch=False, beyond=1.0)
    lighter = importance.portrait_darkness(dark, marks, stretch=False)
    oval = importance.face_oval_mask(rgb.shape, marks)
    width = face_geometry.face_width(marks)
    features = face_geometry.feature_mask(rgb.shape[:2], marks)
    # the face is as it was; beyond the ramp, the head (hair, ears) at BEYOND_FACE of it
    assert np.array_equal(lighter[oval], kept[oval])
    side = int(marks[list(face_geometry.FACE_OVAL), 0].min() - 0.15 * width)
    row = int(marks[234, 1])
    assert not oval[row, side] and features[row, side] == 0
    assert lighter[row, side] == pytest.approx(importance.BEYOND_FACE * kept[row, side])
    # a feature's pixel beyond the oval (a brow's end) keeps its darkness
    outside = (features > 0.99) & ~oval
    if outside.any():
        assert np.allclose(lighter[outside], kept[outside])
    # the ramp: just outside the oval, between the two
    near = ~oval & (ndimage.distance_transform_edt(~oval) < 0.5 * importance.BEYOND_RAMP * width)
    assert np.all(lighter[near] >= importance.BEYOND_FACE * kept[near] - 1e-12)
    assert np.any(lighter[near] > importance.BEYOND_FACE * kept[near] + 0.01)
    with pytest.raises(ParameterError, match="beyond the face"):
        importance.portrait_darkness(dark, marks, beyond=1.5)


def test_the_head_ends_sooner_below_the_chin(
    astronaut_marks: tuple[np.ndarray, np.ndarray],
) -> None:
    rgb, marks = astronaut_marks
    head = importance.head_weight(rgb.shape, marks)
    oval_x = marks[list(face_geometry.FACE_OVAL), 0]
    width = float(oval_x.max() - oval_x.min())
    chin_x, chin_y = marks[152]
    col = int(chin_x)
    assert head[int(chin_y) - 2, col] == pytest.approx(1.0)  # the chin itself is the head
    assert importance.CHIN_FADE is not None
    below = int(chin_y + importance.CHIN_FADE * width) + 1
    assert head[below, col] == 0.0  # the neck at that depth: body weight only
    # beside the face at cheek height the grown head (hair, ears) is unchanged by it
    side = int(oval_x.min() - 0.1 * width)
    assert head[int(marks[234, 1]), side] == pytest.approx(1.0)


def test_the_eye_and_lip_outlines_are_drawn_as_strokes_one_pen_wide(
    astronaut_marks: tuple[np.ndarray, np.ndarray],
) -> None:
    rgb, marks = astronaut_marks
    pen = 2.0
    strokes = importance.contour_strokes(rgb.shape, marks, pen)
    assert strokes.max() == pytest.approx(importance.CONTOUR_DARKNESS, abs=0.05)
    # on every outline landmark, nothing far from them
    for name in importance.CONTOURS:
        cols, rows = np.floor(marks[face_geometry.FEATURES[name]]).astype(int).T
        assert strokes[rows, cols].min() > 0.5
    used = np.concatenate([marks[face_geometry.FEATURES[n]] for n in importance.CONTOURS])
    x0, y0 = np.floor(used.min(axis=0) - pen).astype(int)
    x1, y1 = np.ceil(used.max(axis=0) + pen).astype(int)
    assert strokes[:y0].max() == 0.0 and strokes[y1:].max() == 0.0  # hair, chin, suit
    assert strokes[:, :x0].max() == 0.0 and strokes[:, x1:].max() == 0.0
    # ink of a stroke pen wide: the area is the outlines' length times the pen
    length = sum(
        float(np.hypot(*np.diff(np.vstack([loop, loop[:1]]), axis=0).T).sum())
        for name in importance.CONTOURS
        for loop in (marks[list(lp)] for lp in face_geometry._OUTLINES[name])
    )
    assert strokes.sum() == pytest.approx(length * pen, rel=0.25)


def test_outline_strokes_join_the_target_only_with_the_pen_and_the_features(
    astronaut_marks: tuple[np.ndarray, np.ndarray],
) -> None:
    rgb, marks = astronaut_marks
    dark = np.full(rgb.shape[:2], 0.1)  # light skin everywhere: the lids would fade into it
    plain = importance.portrait_darkness(dark, marks, stretch=False)
    drawn = importance.portrait_darkness(dark, marks, stretch=False, pen_px=2.0)
    strokes = importance.contour_strokes(rgb.shape, marks, 2.0) > 0.99
    assert plain[strokes].max() < 0.3 and drawn[strokes].min() == pytest.approx(1.0)
    off = importance.contour_strokes(rgb.shape, marks, 2.0) == 0
    assert np.array_equal(drawn[off], plain[off])  # the rest of the target as it was
    no_features = importance.portrait_darkness(dark, marks, stretch=False, features=0.0, pen_px=2.0)
    assert np.array_equal(
        no_features, importance.portrait_darkness(dark, marks, stretch=False, features=0.0)
    )


@pytest.mark.slow
def test_the_stipples_line_up_along_the_outlines(
    astronaut_marks: tuple[np.ndarray, np.ndarray],
) -> None:
    from scipy import ndimage

    rgb, marks = astronaut_marks
    dark = 0.6 * (1.0 - rgb.mean(axis=2))
    near = (
        ndimage.distance_transform_edt(~(importance.contour_strokes(rgb.shape, marks, 1.0) > 0.5))
        <= 1.0
    )  # within a pixel of an outline's centre
    counts = []
    for pen in (None, 2.0):
        target = importance.portrait_darkness(dark, marks, pen_px=pen)
        density, _ = stipple.line_density(target, 10_000, 2.0)
        points = stipple.voronoi_stipple(density, 10_000, rng=3)
        cols, rows = np.floor(points).astype(int).T
        counts.append(int(near[rows, cols].sum()))
    assert counts[1] > 1.5 * counts[0]  # measured 447 against 217


def test_the_silhouette_is_a_stroke_inside_the_person_where_the_background_was(
    astronaut_marks: tuple[np.ndarray, np.ndarray],
) -> None:
    rgb, marks = astronaut_marks
    h, w = rgb.shape[:2]
    person = np.zeros((h, w))
    person[100:, 120:400] = 1.0  # a person cut off by the frame's bottom edge
    stroke = importance.silhouette_darkness(person, None, 3.0)
    assert stroke[300, 120:123].min() == 1.0 and stroke[300, 126] == 0.0  # 3 px inside the edge
    assert stroke[:, :119].max() == 0.0 and stroke[300, 200] == 0.0  # not outside, not inside
    assert stroke[h - 3 :, 200].max() == 0.0  # the frame's own border is not an outline
    # with a face, weighted as the darkness is: full on the head, the body's weight far off
    weighted = importance.silhouette_darkness(person, marks, 3.0, body=0.25)
    head = importance.head_weight((h, w), marks)
    on = stroke > 0
    assert np.allclose(weighted[on], stroke[on] * (0.25 + 0.75 * head[on]))
    # nothing to outline: no person, or a person that is the whole frame
    assert not importance.silhouette_darkness(np.zeros((h, w)), marks, 3.0).any()
    assert not importance.silhouette_darkness(np.ones((h, w)), marks, 3.0).any()
    with pytest.raises(ParameterError):
        importance.silhouette_darkness(person, marks, 3.0, body=1.5)
