"""What FaceMesh's 468 landmarks mark, and the masks made from them.

The features (eyes, brows, nose, lips) as outlines and index sets, the face's outline, the
distance between the eyes, and two masks: :func:`feature_mask` (a soft mask of the features,
so that the stippler can put more points where a portrait is recognised) and
:func:`head_and_shoulders_mask` (a person region grown from a face). The landmarks come from
:mod:`chitrakar.person.face`.

Points are ``(x, y)`` pixels, x right, y down, pixel ``(row r, column c)`` covering
``[c, c + 1) x [r, r + 1)``; "left" and "right" are the sitter's own.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from scipy import ndimage
from scipy.spatial import ConvexHull, QhullError

#: Number of FaceMesh landmarks.
NUM_LANDMARKS = 468

# FaceMesh landmark indices of the features, written as outlines (closed loops) walked along
# MediaPipe's FACEMESH_* connection sets (face_mesh_connections.py in mediapipe 0.10.21): each
# eye and the lips' outer and inner edges are loops of the set; a brow's upper and lower edges
# are joined at its ends; the nose set is its bridge (open) and the loop around the nostrils.
_OUTLINES: dict[str, tuple[tuple[int, ...], ...]] = {
    "right_eye": ((33, 246, 161, 160, 159, 158, 157, 173, 133, 155, 154, 153, 145, 144, 163, 7),),
    "left_eye": ((263, 466, 388, 387, 386, 385, 384, 398, 362, 382, 381, 380, 374, 373, 390, 249),),
    "right_brow": ((70, 63, 105, 66, 107, 55, 65, 52, 53, 46),),
    "left_brow": ((300, 293, 334, 296, 336, 285, 295, 282, 283, 276),),
    "nose": (
        (168, 6, 197, 195, 5, 4, 1, 19, 94, 2),
        (2, 326, 327, 294, 278, 344, 440, 275, 4, 45, 220, 115, 48, 64, 98, 97),
    ),
    "lips": (
        (61, 185, 40, 39, 37, 0, 267, 269, 270, 409, 291, 375, 321, 405, 314, 17, 84, 181, 91, 146),
        (78, 191, 80, 81, 82, 13, 312, 311, 310, 415, 308, 324, 318, 402, 317, 14, 87, 178, 88, 95),
    ),
}


def eye_distance(landmarks: np.ndarray) -> float:
    """Distance between the eye centres of FaceMesh landmarks (the face's own scale), px."""
    xy = np.asarray(landmarks, np.float64)[:, :2]
    return float(
        np.linalg.norm(
            xy[FEATURES["left_eye"]].mean(axis=0) - xy[FEATURES["right_eye"]].mean(axis=0)
        )
    )


def _index_set(loops: tuple[tuple[int, ...], ...]) -> np.ndarray:
    indices = np.unique(np.concatenate([np.asarray(loop) for loop in loops]))
    indices.setflags(write=False)
    return indices


#: Sorted FaceMesh landmark indices of each feature (MediaPipe's FACEMESH_LEFT_EYE, _RIGHT_EYE,
#: _LEFT_EYEBROW, _RIGHT_EYEBROW, _NOSE and _LIPS). Left and right are the sitter's.
FEATURES: dict[str, np.ndarray] = {name: _index_set(loops) for name, loops in _OUTLINES.items()}


def _feature_polygons(name: str, xy: np.ndarray) -> list[np.ndarray]:
    """The filled shapes of a feature: its outline, the lips' outer edge, the nose's hull."""
    if name == "nose":  # a bridge line and the nostrils: the hull covers the nose between them
        points = xy[FEATURES[name]]
        try:
            return [points[ConvexHull(points).vertices]]
        except QhullError:  # all on one line: nothing to fill, the dilation still marks it
            return [points]
    return [xy[list(_OUTLINES[name][0])]]


def feature_mask(
    shape: tuple[int, ...],
    landmarks: np.ndarray,
    *,
    dilate_px: float | None = None,
    feather_px: float | None = None,
    features: Iterable[str] | None = None,
) -> np.ndarray:
    """A soft mask of the facial features, to raise the stipple density there.

    Parameters
    ----------
    shape : tuple
        The image's shape; only ``(H, W)`` is used.
    landmarks : (468, 2) or (468, 3) float ndarray
        FaceMesh landmarks in pixels (:func:`chitrakar.person.face.face_landmarks`).
    dilate_px : float, optional
        The filled features are grown by this much at full strength; default 5 % of the distance
        between the eye centres, so that the mask scales with the face.
    feather_px : float, optional
        Width of the smooth fall from 1 to 0 outside that; default 15 % of the eye distance.
    features : iterable of str, optional
        Names from :data:`FEATURES`; default all of them.

    Returns
    -------
    (H, W) float ndarray in [0, 1]
        1 on the eyes, brows, nose and lips (filled outlines; a convex hull for the nose),
        falling to 0 within ``dilate_px + feather_px`` of them.
    """
    from skimage.draw import polygon

    height, width = int(shape[0]), int(shape[1])
    xy = np.asarray(landmarks, np.float64)[:, :2]
    if xy.shape != (NUM_LANDMARKS, 2) or not np.isfinite(xy).all():
        raise ValueError(f"expected {NUM_LANDMARKS} finite FaceMesh landmarks, got {xy.shape}")
    names = list(FEATURES) if features is None else list(features)
    unknown = sorted(set(names) - set(FEATURES))
    if unknown:
        raise ValueError(f"unknown features {unknown}; choose from {sorted(FEATURES)}")
    eyes = eye_distance(xy)
    grow = 0.05 * eyes if dilate_px is None else float(dilate_px)
    soft = 0.15 * eyes if feather_px is None else float(feather_px)
    if grow < 0 or soft < 0:
        raise ValueError(f"dilate_px and feather_px must be >= 0, got {grow} and {soft}")
    mask = np.zeros((height, width), np.float64)
    shapes = [p for name in names for p in _feature_polygons(name, xy)]
    if not shapes:
        return mask
    # the distance transform only needs a window around the features, not the whole photo; it
    # may reach past the border by ``reach`` so that features cut by the border count whole
    reach = grow + soft + 2.0
    margin = int(np.ceil(reach))
    corners = np.concatenate(shapes)
    x0 = max(-margin, int(np.floor(corners[:, 0].min() - reach)))
    y0 = max(-margin, int(np.floor(corners[:, 1].min() - reach)))
    x1 = min(width + margin, int(np.ceil(corners[:, 0].max() + reach)))
    y1 = min(height + margin, int(np.ceil(corners[:, 1].max() + reach)))
    if x1 <= max(x0, 0) or y1 <= max(y0, 0) or x0 >= width or y0 >= height:
        return mask
    filled = np.zeros((y1 - y0, x1 - x0), bool)
    for points in shapes:
        # skimage puts pixel centres on integers; ours sit at + 0.5
        rows, cols = polygon(points[:, 1] - 0.5 - y0, points[:, 0] - 0.5 - x0, filled.shape)
        filled[rows, cols] = True
        # vertices too, so that a shape thinner than a pixel still marks its pixels
        vr = np.clip(np.floor(points[:, 1]).astype(int) - y0, 0, filled.shape[0] - 1)
        vc = np.clip(np.floor(points[:, 0]).astype(int) - x0, 0, filled.shape[1] - 1)
        inside = (
            (points[:, 1] >= y0) & (points[:, 1] < y1) & (points[:, 0] >= x0) & (points[:, 0] < x1)
        )
        filled[vr[inside], vc[inside]] = True
    if not filled.any():
        return mask
    distance = ndimage.distance_transform_edt(~filled)
    if soft > 0:
        t = np.clip((distance - grow) / soft, 0.0, 1.0)
        window = 1.0 - t * t * (3.0 - 2.0 * t)  # smoothstep: no visible rim in the stipples
    else:
        window = (distance <= grow).astype(np.float64)
    top, left = max(y0, 0), max(x0, 0)
    mask[top : min(y1, height), left : min(x1, width)] = window[
        top - y0 : min(y1, height) - y0, left - x0 : min(x1, width) - x0
    ]
    return mask


#: FaceMesh landmarks of the face's outline (MediaPipe's FACEMESH_FACE_OVAL, walked in order).
FACE_OVAL = (
    10, 338, 297, 332, 284, 251, 389, 356, 454, 323, 361, 288, 397, 365, 379, 378, 400, 377,
    152, 148, 176, 149, 150, 136, 172, 58, 132, 93, 234, 127, 162, 21, 54, 103, 67, 109,
)  # fmt: skip


def head_and_shoulders_mask(
    shape: tuple[int, ...],
    face_box: tuple[float, float, float, float],
    landmarks: np.ndarray | None = None,
) -> np.ndarray:
    """A head-and-shoulders region grown from a face, for photos the segmenter sees no one in.

    The head is an ellipse around FaceMesh's face outline (:data:`FACE_OVAL`; without
    landmarks, around the detector's box), widened for the hair and raised for the crown;
    the neck, and the shoulders as an ellipse 3.4 face widths wide below the chin.

    Parameters
    ----------
    shape : tuple
        The image's shape; only ``(H, W)`` is used.
    face_box : (x0, y0, x1, y1)
        The face (BlazeFace's box), pixels.
    landmarks : (468, 2) or (468, 3) float ndarray, optional
        FaceMesh landmarks of that face.

    Returns
    -------
    (H, W) bool ndarray
    """
    height, width = int(shape[0]), int(shape[1])
    if landmarks is not None:
        oval = np.asarray(landmarks, np.float64)[list(FACE_OVAL), :2]
        x0, y0 = oval.min(axis=0)
        x1, y1 = oval.max(axis=0)
    else:  # BlazeFace's box runs from the brows to the mouth: the head is larger
        x0, y0, x1, y1 = face_box
        w, h = x1 - x0, y1 - y0
        x0, x1, y0, y1 = x0 - 0.1 * w, x1 + 0.1 * w, y0 - 0.25 * h, y1 + 0.15 * h
    fw, fh = max(x1 - x0, 1.0), max(y1 - y0, 1.0)
    cx = (x0 + x1) / 2
    ys, xs = np.mgrid[0:height, 0:width] + 0.5
    # the head: the outline 40 % wider and 20 % taller (hair, ears), its top 35 % higher (crown)
    head_cy = (y0 - 0.35 * fh + y1) / 2
    head = ((xs - cx) / (0.7 * fw)) ** 2 + ((ys - head_cy) / (0.6 * fh + 0.175 * fh)) ** 2 <= 1
    # the neck and shoulders: from the chin down, 3.2 face widths across
    shoulders_cy = y1 + 1.5 * fw
    shoulders = ((xs - cx) / (1.7 * fw)) ** 2 + ((ys - shoulders_cy) / (1.3 * fw)) ** 2 <= 1
    neck = (np.abs(xs - cx) <= 0.32 * fw) & (ys >= y1 - 0.2 * fh) & (ys <= shoulders_cy)
    return np.asarray(head | shoulders | neck, bool)


def skin_mask(shape: tuple[int, ...], landmarks: np.ndarray) -> np.ndarray:
    """The face's skin: inside FaceMesh's face oval, outside the eyes, brows, nose and lips.

    Parameters
    ----------
    shape : tuple
        The image's shape; only ``(H, W)`` is used.
    landmarks : (468, 2) or (468, 3) float ndarray
        FaceMesh landmarks in pixels.

    Returns
    -------
    (H, W) bool ndarray
    """
    from skimage.draw import polygon

    height, width = int(shape[0]), int(shape[1])
    xy = np.asarray(landmarks, np.float64)[:, :2]
    if xy.shape != (NUM_LANDMARKS, 2) or not np.isfinite(xy).all():
        raise ValueError(f"expected {NUM_LANDMARKS} finite FaceMesh landmarks, got {xy.shape}")
    mask = np.zeros((height, width), bool)
    oval = xy[list(FACE_OVAL)]
    rr, cc = polygon(oval[:, 1], oval[:, 0], (height, width))
    mask[rr, cc] = True
    for name in FEATURES:
        for shape_xy in _feature_polygons(name, xy):
            rr, cc = polygon(shape_xy[:, 1], shape_xy[:, 0], (height, width))
            mask[rr, cc] = False
    return mask


def face_width(landmarks: np.ndarray) -> float:
    """The face oval's width (its extent across, in pixels): the unit of the skin measures."""
    oval = np.asarray(landmarks, np.float64)[list(FACE_OVAL), 0]
    return float(oval.max() - oval.min())
