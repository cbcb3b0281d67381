"""Face detection, FaceMesh landmarks and the feature mask on photos that ship in packages."""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
import skimage.data
import skimage.transform
from PIL import Image

from chitrakar.errors import SegmentationError
from chitrakar.person import face, face_geometry

# What MediaPipe 0.10.21's own graphs (mp.solutions.face_detection / face_mesh with
# static_image_mode, run once outside this suite) return on skimage's astronaut, moved by half
# a pixel into our convention (pixel centres at + 0.5): score, box x0 y0 x1 y1, 6 keypoints.
MP_SHORT = [0.92, 178.07, 83.37, 273.41, 178.72, 202.0, 105.4, 246.35, 109.6, 220.93, 127.76,
            220.32, 149.11, 178.69, 116.22, 272.7, 124.37]  # fmt: skip
MP_FULL = [0.91, 174.16, 68.28, 278.09, 172.2, 203.31, 104.0, 248.48, 106.38, 224.47, 132.78,
           223.07, 149.04, 179.06, 108.03, 271.93, 112.78]  # fmt: skip
# FaceMesh landmarks 1 (nose tip), 33, 133, 263, 362 (eye corners), 61, 291 (mouth corners),
# 152 (chin), 10 (top of the forehead) from MediaPipe's short-range detection above
MP_MESH_INDEX = [1, 33, 133, 263, 362, 61, 291, 152, 10]
MP_MESH = [[224.6, 131.68], [195.15, 101.44], [214.32, 104.15], [257.21, 104.58],
           [237.94, 105.27], [202.35, 139.95], [246.41, 142.74], [221.84, 175.99],
           [228.0, 72.93]]  # fmt: skip


@pytest.fixture(scope="module")
def rgb(astronaut: np.ndarray) -> np.ndarray:
    return astronaut / 255.0


@pytest.fixture(scope="module")
def grace() -> np.ndarray:
    spec = importlib.util.find_spec("matplotlib")
    assert spec is not None and spec.submodule_search_locations
    folder = Path(next(iter(spec.submodule_search_locations)))
    path = folder / "mpl-data" / "sample_data" / "grace_hopper.jpg"
    return np.asarray(Image.open(path).convert("RGB")) / 255.0


@pytest.fixture(scope="module")
def landmarker() -> face.FaceLandmarker:
    return face.FaceLandmarker()


def iou(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    w = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    h = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    area = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1])
    return w * h / (area - w * h)


def inside(point: np.ndarray, box: tuple[float, ...]) -> bool:
    return bool(box[0] <= point[0] <= box[2] and box[1] <= point[1] <= box[3])


def assert_face_layout(f: face.Face) -> None:
    """The sitter's right eye on the image's left, both eyes above the nose, the nose above the
    mouth, all of them inside the box."""
    right_eye, left_eye, nose, mouth = f.keypoints[:4]
    assert right_eye[0] < nose[0] < left_eye[0]
    assert max(right_eye[1], left_eye[1]) < nose[1] < mouth[1]
    assert all(inside(p, f.box) for p in (right_eye, left_eye, nose, mouth))


def test_astronaut_face(rgb: np.ndarray) -> None:
    faces = face.detect_faces(rgb)
    assert len(faces) == 1
    f = faces[0]
    assert f.score > 0.9 and f.keypoints.shape == (6, 2)
    x0, y0, x1, y1 = f.box
    assert 165 < x0 < 190 and 260 < x1 < 285 and 70 < y0 < 95 and 165 < y1 < 190
    assert_face_layout(f)
    assert abs(np.degrees(f.roll)) < 10


def test_matches_mediapipe_reference(rgb: np.ndarray) -> None:
    """The pre- and post-processing reproduce MediaPipe's graphs, not just roughly."""
    for model, ref, tol in (("short", MP_SHORT, 0.1), ("full", MP_FULL, 0.5)):
        f = face.FaceDetector(model)(rgb)[0]
        assert f.score == pytest.approx(ref[0], abs=0.01)
        np.testing.assert_allclose(f.box, ref[1:5], atol=tol)
        np.testing.assert_allclose(f.keypoints.ravel(), ref[5:], atol=tol)
    mp_face = face.Face(tuple(MP_SHORT[1:5]), MP_SHORT[0], np.reshape(MP_SHORT[5:], (6, 2)))
    points = face.FaceLandmarker(refine=False)(rgb, mp_face)
    np.testing.assert_allclose(points[MP_MESH_INDEX], MP_MESH, atol=0.25)


def test_grace_hopper_and_the_cameraman(grace: np.ndarray) -> None:
    (f,) = face.detect_faces(grace)
    assert inside(np.array([268.0, 240.0]), f.box) and f.box[2] - f.box[0] > 150
    assert_face_layout(f)
    # grey uint8 straight from scikit-image; the face is in the upper middle, half in profile
    faces = face.detect_faces(skimage.data.camera())
    assert faces
    cx, cy = faces[0].center
    assert 200 < cx < 260 and 130 < cy < 200


def test_both_detectors_agree(rgb: np.ndarray, grace: np.ndarray) -> None:
    for image in (rgb, grace, skimage.data.camera()):
        short = face.detect_faces(image, model="short")
        full = face.detect_faces(image, model="full")
        assert short and full
        assert iou(short[0].box, full[0].box) > 0.5


def test_small_face_needs_the_full_range_model(astronaut: np.ndarray) -> None:
    canvas = np.full((256, 256, 3), 0.9)
    canvas[64:192, 64:192] = np.asarray(Image.fromarray(astronaut).resize((128, 128))) / 255.0
    assert face.detect_faces(canvas, model="short") == []
    faces = face.detect_faces(canvas)  # auto: short range finds nothing, full range does
    assert len(faces) == 1
    truth = tuple(64 + np.array([178.0, 83.0, 273.0, 179.0]) / 4)  # the full-size face, scaled
    assert iou(faces[0].box, truth) > 0.5
    assert_face_layout(faces[0])


def test_no_face() -> None:
    for image in (skimage.data.rocket(), skimage.data.coffee()):
        assert face.detect_faces(image) == []
        assert face.face_landmarks(image / 255.0) is None


def test_a_cup_or_a_cat_is_not_a_face(rgb: np.ndarray, monkeypatch: pytest.MonkeyPatch) -> None:
    # BlazeFace, searched hard (shrunk copy, tiles), sees a face in the coffee's spoon and in
    # one eye of the cat (0.53, 0.56); the one decision of what a face is says no to both
    photos = [im / 255.0 for im in (skimage.data.coffee(), skimage.data.chelsea())]
    confirm = face.is_face
    with monkeypatch.context() as patched:
        patched.setattr(face, "is_face", lambda image, found: True)
        candidates = [face.search_faces(photo).faces for photo in photos]
    assert all(candidates)  # what the detectors alone call faces
    for photo, seen in zip(photos, candidates, strict=True):
        assert not any(confirm(photo, f) for f in seen)
        assert face.search_faces(photo).faces == []
        assert face.search_faces(photo).first == []
    found = face.search_faces(rgb)
    assert len(found.faces) == 1 and found.first == found.faces
    assert face.is_face(rgb, found.faces[0])


def test_landmarks_on_the_face(rgb: np.ndarray, landmarker: face.FaceLandmarker) -> None:
    f = face.detect_faces(rgb)[0]
    points = landmarker(rgb, f)
    assert points.shape == (468, 2) and np.isfinite(points).all()
    assert landmarker(rgb, f, z=True).shape == (468, 3)
    x0, y0, x1, y1 = f.box
    size = x1 - x0
    # nearly all inside the detector's box (the mesh goes a little higher up the forehead), all
    # inside the box grown by 15 %
    assert np.mean([inside(p, f.box) for p in points]) > 0.9
    pad = 0.15 * size
    assert all(inside(p, (x0 - pad, y0 - pad, x1 + pad, y1 + pad)) for p in points)
    for name, keypoint in (("right_eye", 0), ("left_eye", 1), ("lips", 3)):
        centre = points[face_geometry.FEATURES[name]].mean(axis=0)
        assert np.linalg.norm(centre - f.keypoints[keypoint]) < 0.1 * size, name
    np.testing.assert_allclose(face.face_landmarks(rgb), points)


def test_rotated_head_is_levelled(rgb: np.ndarray, landmarker: face.FaceLandmarker) -> None:
    upright = landmarker(rgb, face.detect_faces(rgb)[0])
    tilted = skimage.transform.rotate(rgb, 20, mode="edge")  # counter-clockwise on screen
    f = face.detect_faces(tilted)[0]
    result = landmarker.run(tilted, f)
    assert result.presence > 0.9
    eyes = result.points[[33, 263], :2]
    eye_angle = np.degrees(np.arctan2(*(eyes[1] - eyes[0])[::-1]))
    upright_angle = np.degrees(np.arctan2(*(upright[263] - upright[33])[::-1]))
    assert eye_angle == pytest.approx(upright_angle - 20, abs=3)
    assert np.degrees(result.roi[3]) == pytest.approx(eye_angle, abs=3)  # the crop was levelled
    # turned back about the image centre, the landmarks land where the upright ones are
    t = np.radians(20)
    turn_back = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    back = (result.points[:, :2] - 256.0) @ turn_back.T + 256.0
    assert np.linalg.norm(back - upright, axis=1).mean() < 2.0


def test_feature_mask(rgb: np.ndarray, landmarker: face.FaceLandmarker) -> None:
    points = landmarker(rgb, face.detect_faces(rgb)[0])
    mask = face_geometry.feature_mask(rgb.shape, points)
    assert mask.shape == (512, 512) and mask.dtype == np.float64
    assert mask.min() == 0.0 and mask.max() == 1.0
    for name in face_geometry.FEATURES:
        x, y = points[face_geometry.FEATURES[name]].mean(axis=0)
        assert mask[int(y), int(x)] == 1.0, name
    for index in (50, 280, 234, 454, 152, 10):  # cheeks, sides of the face, chin, forehead
        x, y = points[index]
        assert mask[int(y), int(x)] == 0.0, index
    assert mask[20, 20] == 0.0 and mask[400, 250] == 0.0  # wall, suit
    assert 0.005 < mask.mean() < 0.05
    # softened: a ramp, not a cliff, between the features and the skin around them
    assert ((mask > 0.05) & (mask < 0.95)).sum() > 0.3 * (mask == 1.0).sum()
    eyes = face_geometry.feature_mask(
        rgb.shape, points, features=["left_eye"], dilate_px=0, feather_px=0
    )
    assert set(np.unique(eyes)) == {0.0, 1.0}
    x, y = points[face_geometry.FEATURES["right_eye"]].mean(axis=0)
    assert eyes[int(y), int(x)] == 0.0 and 100 < eyes.sum() < 1000
    # landmarks partly off the image still give a mask of the image's shape
    shifted = face_geometry.feature_mask((300, 240), points - [0.0, 60.0])
    assert shifted.shape == (300, 240) and shifted.max() == 1.0


def test_features_are_mediapipe_sets() -> None:
    sizes = {name: len(indices) for name, indices in face_geometry.FEATURES.items()}
    assert sizes == {
        "right_eye": 16,
        "left_eye": 16,
        "right_brow": 10,
        "left_brow": 10,
        "nose": 24,
        "lips": 40,
    }
    everything = np.concatenate(list(face_geometry.FEATURES.values()))
    assert len(np.unique(everything)) == len(everything) and everything.max() < 468
    assert {33, 133} <= set(face_geometry.FEATURES["right_eye"]) and 263 in face_geometry.FEATURES[
        "left_eye"
    ]


def test_ssd_anchors() -> None:
    short = face.ssd_anchors(128, [8, 16, 16, 16])
    assert short.shape == (896, 2)
    # 16 x 16 cells with 2 anchors each, then 8 x 8 cells with 6 (three layers of stride 16)
    np.testing.assert_allclose(short[0], short[1])
    np.testing.assert_allclose(short[:2], [[0.5 / 16, 0.5 / 16]] * 2)
    np.testing.assert_allclose(short[512:518], [[0.5 / 8, 0.5 / 8]] * 6)
    np.testing.assert_allclose(short[-1], [7.5 / 8, 7.5 / 8])
    full = face.ssd_anchors(192, [4], interpolated_scale_aspect_ratio=0.0)
    assert full.shape == (2304, 2)
    np.testing.assert_allclose(full[1], [1.5 / 48, 0.5 / 48])


def test_weighted_nms_merges_overlaps() -> None:
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [50, 50, 60, 60]], float)
    points = np.zeros((3, 6, 2))
    points[1] = 1.0
    merged = face._weighted_nms(boxes, points, np.array([0.9, 0.3, 0.6]), 0.3)
    assert [round(score, 2) for _, _, score in merged] == [0.9, 0.6]
    np.testing.assert_allclose(merged[0][0], [0.25, 0, 10.25, 10])  # (0.9 * 0 + 0.3 * 1) / 1.2
    np.testing.assert_allclose(merged[0][1], 0.25)


def test_bad_input(rgb: np.ndarray) -> None:
    with pytest.raises(ValueError, match="unknown face detector"):
        face.detect_faces(rgb, model="medium")
    with pytest.raises(ValueError, match="RGB"):
        face.detect_faces(rgb[..., :2])
    with pytest.raises(ValueError, match="468"):
        face_geometry.feature_mask(rgb.shape, np.zeros((10, 2)))
    with pytest.raises(ValueError, match="unknown features"):
        face_geometry.feature_mask(rgb.shape, np.zeros((468, 2)), features=["ears"])


def test_model_errors(monkeypatch: pytest.MonkeyPatch) -> None:
    spec = dataclasses.replace(face.DETECTORS["short"], file="no_such_model.tflite")
    monkeypatch.setitem(face.DETECTORS, "short", spec)
    with pytest.raises(SegmentationError, match="could not be loaded"):
        face.FaceDetector("short")
    monkeypatch.setitem(sys.modules, "ai_edge_litert.interpreter", None)  # import fails
    with pytest.raises(SegmentationError, match="ai-edge-litert"):
        face.FaceLandmarker()


def test_head_and_shoulders_mask_grown_from_the_face(
    rgb: np.ndarray, landmarker: face.FaceLandmarker
) -> None:
    from chitrakar.person import segment

    found = face.detect_faces(rgb)[0]
    person = segment.segment_person(rgb).mask
    for marks in (landmarker(rgb, found), None):
        mask = face_geometry.head_and_shoulders_mask(rgb.shape, found.box, marks)
        x0, y0, x1, y1 = (int(v) for v in found.box)
        w, h = x1 - x0, y1 - y0
        assert mask[y0 + h // 5 : y1 - h // 5, x0 + w // 5 : x1 - w // 5].all()  # the face
        assert mask[y0:y1, x0:x1].mean() > 0.85
        below = mask[y1 + 2 * (y1 - y0)]  # two face heights under the face: the shoulders
        assert below.sum() > 2.5 * (x1 - x0)
        # mostly the astronaut, and most of her
        assert (mask & person).sum() > 0.9 * mask.sum()
        assert (mask & person).sum() > 0.5 * person.sum()


@pytest.mark.slow
def test_tiles_find_the_faces_in_a_hall(hard_photos: dict[str, Path]) -> None:
    from chitrakar.photo import capture

    hall = capture.load_image(hard_photos["lectern"]).rgb
    assert face.detect_faces(hall, model="short") == []  # too small for either model
    assert face.detect_faces(hall, model="full") == []
    found = face.find_all_faces(hall)
    assert len(found) == 2
    widths = sorted(f.box[2] - f.box[0] for f in found)
    assert 25 < widths[0] < 50 and 80 < widths[1] < 130  # the seated one, the speaker
