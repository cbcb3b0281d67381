from __future__ import annotations

import numpy as np
import pytest
import skimage.data

from chitrakar import params
from chitrakar.curve import stipple
from chitrakar.errors import ParameterError
from chitrakar.person import face, importance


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
    assert target[450, 256] == pytest.approx(0.5 * params.DEFAULT_BODY)
    assert target[oval].min() == pytest.approx(0.5)  # under the dark cap: as it is


def test_features_are_darkened_and_large_dark_areas_capped(
    astronaut_marks: tuple[np.ndarray, np.ndarray],
) -> None:
    rgb, marks = astronaut_marks
    dark = np.full(rgb.shape[:2], 0.9)
    target = importance.portrait_darkness(dark, marks, body=1.0, stretch=False)
    features = face.feature_mask(rgb.shape[:2], marks) > 0.99
    oval = importance.face_oval_mask(rgb.shape, marks)
    assert target[features].min() == pytest.approx(1.0, abs=1e-3)  # kept dark (and darker)
    assert target[oval & ~(face.feature_mask(rgb.shape[:2], marks) > 0)].max() == pytest.approx(
        importance.DARK_CAP
    )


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


def test_the_head_ends_sooner_below_the_chin(
    astronaut_marks: tuple[np.ndarray, np.ndarray],
) -> None:
    rgb, marks = astronaut_marks
    head = importance.head_weight(rgb.shape, marks)
    oval_x = marks[list(importance.FACE_OVAL), 0]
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
