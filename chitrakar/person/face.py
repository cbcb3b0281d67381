"""Faces: find them in a photo and place FaceMesh's 468 landmarks (the models on LiteRT).

MediaPipe's models, shipped in ``chitrakar/models`` (Apache-2.0, see ``models/NOTICE``) and run
offline on the LiteRT interpreter like the segmenter:

* **BlazeFace** (:class:`FaceDetector`): the short-range model (128 x 128 input, faces within
  about 2 m of the camera) and the full-range model (192 x 192, small or far faces). The pre- and
  post-processing re-implements MediaPipe's ``FaceDetection`` graph with the options the
  mediapipe 0.10.21 wheel compiles in: letterbox to the square input, decode the boxes against
  SSD anchors, sigmoid scores, weighted non-maximum suppression.
* **FaceMesh** (:class:`FaceLandmarker`): 468 3-D landmarks from a 192 x 192 crop around the face,
  turned so that the eyes are level (MediaPipe's ``FaceLandmarkFrontCpu`` graph).

Both reproduce what MediaPipe's own graphs return on the same photo (the tests pin it): the
short-range boxes and keypoints to 0.01 px, the full-range ones to 0.5 px, the landmarks of one
pass to 0.2 px.

What the landmarks mark (the features, the face's outline) and the masks made from them are
:mod:`chitrakar.person.face_geometry`.

Points are ``(x, y)`` pixels, x right, y down, in continuous image coordinates: pixel ``(row r,
column c)`` covers ``[c, c + 1) x [r, r + 1)``. "Left" and "right" are the sitter's own: in a
photo that is not mirrored the sitter's right eye is on the image's left.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ..photo.capture import as_rgb, resize_float
from ._litert import invoke as _invoke
from ._litert import load_interpreter as _litert_load
from .face_geometry import NUM_LANDMARKS

#: Names of :attr:`Face.keypoints`, in MediaPipe's order (the sitter's right and left).
KEYPOINTS = ("right_eye", "left_eye", "nose_tip", "mouth", "right_ear", "left_ear")


@dataclass(frozen=True)
class _DetectorSpec:
    """One BlazeFace model and the options MediaPipe's graph runs it with."""

    file: str
    size: int  # square input, px
    strides: tuple[int, ...]  # one per anchor layer
    interpolated_scale_aspect_ratio: float  # > 0 adds a second anchor per cell and layer
    num_boxes: int
    min_score: float  # MediaPipe's own threshold for this model


# Read out of the FaceDetectionShortRange / FaceDetectionFullRange subgraphs that mediapipe
# 0.10.21 compiles into its framework bindings (FaceDetectionOptions); the rest of the options
# are shared by both and sit in the FaceDetection subgraph (the constants below).
DETECTORS: dict[str, _DetectorSpec] = {
    "short": _DetectorSpec(
        "face_detection_short_range.tflite", 128, (8, 16, 16, 16), 1.0, 896, 0.5
    ),
    "full": _DetectorSpec("face_detection_full_range_sparse.tflite", 192, (4,), 0.0, 2304, 0.6),
}
# SsdAnchorsCalculator: min/max scale 0.1484375 / 0.75 and aspect ratio 1 set the anchor sizes,
# which fixed_anchor_size (true) replaces by 1 x 1; only the centres' offset matters
_ANCHOR_OFFSET = 0.5
_SCORE_CLIP = 100.0  # TensorsToDetectionsCalculator score_clipping_thresh, before the sigmoid
_NMS_IOU = 0.3  # NonMaxSuppressionCalculator: weighted, intersection over union
_CROP_SCALE = 1.5  # RectTransformationCalculator of FaceDetectionFrontDetectionToRoi, square_long
_PRESENCE_THRESHOLD = 0.5  # FaceLandmarkCpu's ThresholdingCalculator on the face flag
# MediaPipe hands its coordinates to OpenCV as they are, so its pixel centres sit on integers;
# ours sit at + 0.5 (pixel (r, c) covers [c, c + 1) x [r, r + 1)).
_HALF_PIXEL = 0.5


@dataclass(frozen=True, eq=False)  # eq=False: comparing the keypoint arrays with == is ambiguous
class Face:
    """One detected face.

    Attributes
    ----------
    box : (float, float, float, float)
        ``(x0, y0, x1, y1)`` in image pixels; may reach past the image border.
    score : float
        The detector's confidence in [0, 1].
    keypoints : (6, 2) float ndarray
        ``(x, y)`` pixels of the sitter's right eye, left eye, nose tip, mouth centre, right ear
        tragion, left ear tragion (MediaPipe's order, :data:`KEYPOINTS`). The sitter's right eye
        is on the image's left in a photo that is not mirrored.
    """

    box: tuple[float, float, float, float]
    score: float
    keypoints: np.ndarray

    @property
    def center(self) -> tuple[float, float]:
        """Centre of :attr:`box`."""
        x0, y0, x1, y1 = self.box
        return (x0 + x1) / 2.0, (y0 + y1) / 2.0

    @property
    def roll(self) -> float:
        """Angle of the line from the right to the left eye, radians (positive: clockwise)."""
        (xr, yr), (xl, yl) = self.keypoints[0], self.keypoints[1]
        return float(np.arctan2(yl - yr, xl - xr))


@dataclass(frozen=True, eq=False)
class FaceLandmarks:
    """The output of one FaceMesh pass.

    Attributes
    ----------
    points : (468, 3) float ndarray
        ``(x, y, z)`` pixels; z is depth relative to the face's centre (smaller is nearer the
        camera), in the same pixel units as x.
    presence : float
        The model's probability that the crop shows a face.
    roi : (float, float, float, float)
        The crop the model saw: centre x, centre y, side (px) and rotation (radians, clockwise).
    """

    points: np.ndarray
    presence: float
    roi: tuple[float, float, float, float]


def ssd_anchors(
    size: int,
    strides: Iterable[int],
    *,
    interpolated_scale_aspect_ratio: float = 1.0,
    offset: float = _ANCHOR_OFFSET,
) -> np.ndarray:
    """Anchor centres of MediaPipe's ``SsdAnchorsCalculator`` with ``fixed_anchor_size``.

    Consecutive layers with the same stride share one feature map; every layer adds one anchor
    per cell (aspect ratio 1), plus one more when ``interpolated_scale_aspect_ratio > 0``. With
    fixed anchor size every anchor is 1 x 1, so only the centres matter.

    Returns
    -------
    (N, 2) float ndarray
        ``(x, y)`` in [0, 1], in the model's output order (row by row, anchors of a cell together).
    """
    strides = list(strides)
    per_layer = 2 if interpolated_scale_aspect_ratio > 0 else 1
    centres = []
    layer = 0
    while layer < len(strides):
        same = layer
        while same < len(strides) and strides[same] == strides[layer]:
            same += 1
        cells = int(np.ceil(size / strides[layer]))
        grid = (np.arange(cells) + offset) / cells
        ys, xs = np.meshgrid(grid, grid, indexing="ij")
        cell = np.stack([xs.ravel(), ys.ravel()], axis=1)
        centres.append(np.repeat(cell, per_layer * (same - layer), axis=0))
        layer = same
    return np.concatenate(centres)


def _weighted_nms(
    boxes: np.ndarray, keypoints: np.ndarray, scores: np.ndarray, iou: float
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """MediaPipe's weighted non-maximum suppression.

    The best remaining detection absorbs every detection that overlaps it by more than ``iou``
    (itself included); its box and keypoints become their score-weighted mean, its score stays.
    Averaging the dozen anchors that fire on one face steadies the box and keypoints.
    """
    order = np.argsort(-scores, kind="stable")
    out = []
    while order.size:
        top = boxes[order[0]]
        rest = boxes[order]
        inter_w = np.clip(np.minimum(top[2], rest[:, 2]) - np.maximum(top[0], rest[:, 0]), 0, None)
        inter_h = np.clip(np.minimum(top[3], rest[:, 3]) - np.maximum(top[1], rest[:, 1]), 0, None)
        inter = inter_w * inter_h
        area = (rest[:, 2] - rest[:, 0]) * (rest[:, 3] - rest[:, 1])
        union = area[0] + area - inter
        overlap = np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)
        group = overlap > iou
        group[0] = True  # even a degenerate (zero-area) box absorbs itself
        members = order[group]
        weights = scores[members] / scores[members].sum()
        box = weights @ boxes[members]
        points = np.tensordot(weights, keypoints[members], axes=1)
        out.append((box, points, float(scores[order[0]])))
        order = order[~group]
    return out


class FaceDetector:
    """BlazeFace face detector (MediaPipe Face Detection).

    Parameters
    ----------
    model : {"short", "full"}
        ``"short"``: faces that fill a good part of the photo (within about 2 m of the camera);
        ``"full"``: also small, distant faces (slower, 192 x 192 input).
    num_threads : int
        Interpreter threads.
    min_score : float, optional
        Detections scoring less are dropped; default MediaPipe's threshold for the model
        (0.5 short range, 0.6 full range).

    Notes
    -----
    An instance wraps one interpreter: do not call it from several threads at once.
    """

    def __init__(
        self, model: str = "short", num_threads: int = 2, *, min_score: float | None = None
    ) -> None:
        if model not in DETECTORS:
            raise ValueError(f"unknown face detector {model!r}; choose from {sorted(DETECTORS)}")
        self.model = model
        self.spec = DETECTORS[model]
        self.min_score = self.spec.min_score if min_score is None else float(min_score)
        self._interpreter = _litert_load(self.spec.file, num_threads, what="the face models")
        self._input = self._interpreter.get_input_details()[0]["index"]
        # the two outputs are told apart by shape: (1, N, 16) boxes and keypoints, (1, N, 1) scores
        outputs = {int(d["shape"][-1]): d["index"] for d in self._interpreter.get_output_details()}
        self._regressors, self._classifiers = outputs[16], outputs[1]
        self._anchors = ssd_anchors(
            self.spec.size,
            self.spec.strides,
            interpolated_scale_aspect_ratio=self.spec.interpolated_scale_aspect_ratio,
        )
        assert len(self._anchors) == self.spec.num_boxes

    def __call__(self, rgb: np.ndarray, *, min_score: float | None = None) -> list[Face]:
        """Find the faces in ``rgb``.

        Parameters
        ----------
        rgb : (H, W, 3) float ndarray in [0, 1]
            Also accepted: (H, W) grey, uint8.
        min_score : float, optional
            Overrides the detector's :attr:`min_score` for this call.

        Returns
        -------
        list of Face
            Best first; empty when there is no face.
        """
        image = as_rgb(rgb)
        threshold = self.min_score if min_score is None else float(min_score)
        height, width = image.shape[:2]
        size = self.spec.size
        # letterbox like ImageToTensorCalculator with keep_aspect_ratio: the whole image, padded
        # to a centred square with black (BORDER_ZERO), scaled to the input, [0, 1] -> [-1, 1]
        side = float(max(height, width))
        corner = np.array([width - side, height - side]) / 2.0  # MediaPipe coordinates
        step = side / size
        tensor = _warp(
            image, corner, np.array([step, 0.0]), np.array([0.0, step]), size, replicate=False
        )
        _invoke(self._interpreter, self._input, (tensor * 2.0 - 1.0)[None])
        raw = self._interpreter.get_tensor(self._regressors)[0].astype(np.float64)
        logits = self._interpreter.get_tensor(self._classifiers)[0, :, 0].astype(np.float64)
        scores = 1.0 / (1.0 + np.exp(-np.clip(logits, -_SCORE_CLIP, _SCORE_CLIP)))
        keep = scores >= threshold
        if not keep.any():
            return []
        raw, scores, anchors = raw[keep], scores[keep], self._anchors[keep]
        # offsets are in input pixels from the anchor centre, (x, y) first; anchors are 1 x 1
        centre = raw[:, 0:2] / size + anchors
        half = raw[:, 2:4] / size / 2.0
        boxes = np.concatenate([centre - half, centre + half], axis=1)
        keypoints = raw[:, 4:16].reshape(-1, 6, 2) / size + anchors[:, None, :]
        faces = []
        for box, points, score in _weighted_nms(boxes, keypoints, scores, _NMS_IOU):
            # the letterbox's unit square -> MediaPipe coordinates -> ours (pixel centres + 0.5)
            xy = points * side + corner + _HALF_PIXEL
            xy.setflags(write=False)
            x0, y0 = (box[:2] * side + corner + _HALF_PIXEL).tolist()
            x1, y1 = (box[2:] * side + corner + _HALF_PIXEL).tolist()
            faces.append(Face(box=(x0, y0, x1, y1), score=score, keypoints=xy))
        return faces


@functools.cache
def _shared_detector(model: str) -> FaceDetector:
    # an interpreter takes 5-10 ms to build; the functional front doors reuse one per model
    return FaceDetector(model)


def detect_faces(
    rgb: np.ndarray, *, model: str = "auto", min_score: float | None = None
) -> list[Face]:
    """Find the faces in a photo.

    Parameters
    ----------
    rgb : (H, W, 3) float ndarray in [0, 1]
        Also accepted: (H, W) grey, uint8.
    model : {"auto", "short", "full"}
        ``"auto"`` runs the short-range model and, only if it finds nothing, the full-range one.
    min_score : float, optional
        Detections scoring less are dropped. Default: each model's MediaPipe threshold, 0.5
        short range and 0.6 full range (at 0.5 the full-range model already sees a face in
        scikit-image's rocket photo).

    Returns
    -------
    list of Face
        Best first; empty when there is no face.

    Notes
    -----
    Uses one shared detector per model, so it is not for concurrent use from several threads;
    build a :class:`FaceDetector` per thread for that.
    """
    if model == "auto":
        faces = detect_faces(rgb, model="short", min_score=min_score)
        return faces or detect_faces(rgb, model="full", min_score=min_score)
    if model not in DETECTORS:
        raise ValueError(
            f"unknown face detector {model!r}; choose from 'auto', {sorted(DETECTORS)}"
        )
    return _shared_detector(model)(rgb, min_score=min_score)


#: Long side of the antialiased copy the full-range model also looks at (small, far faces).
SMALL_FACE_SIDE = 384
#: Side of the tiles searched when the whole photo shows no face (see :func:`find_all_faces`).
TILE_SIDE = 256


def _tile_starts(length: int, tile: int) -> list[int]:
    """Starts of tiles of side ``tile`` overlapping by half and covering ``length``."""
    starts = list(range(0, max(length - tile, 0) + 1, max(tile // 2, 1)))
    if starts[-1] + tile < length:
        starts.append(length - tile)
    return starts


def find_all_faces(rgb: np.ndarray) -> list[Face]:
    """Every face the detectors find, merged, best first (:attr:`FaceSearch.faces`)."""
    return search_faces(rgb).faces


@dataclass(frozen=True, eq=False)
class FaceSearch:
    """What :func:`search_faces` found on a photo.

    Attributes
    ----------
    faces : list of Face
        Every face the detectors find, merged (a face found twice is kept once), best first;
        only detections :func:`is_face` confirms.
    first : list of Face
        What :func:`detect_faces` returns on the same photo (the short-range model's faces,
        else the full-range model's): the search's own first look, best first.
    """

    faces: list[Face]
    first: list[Face]


def search_faces(rgb: np.ndarray) -> FaceSearch:
    """Every face the detectors find, merged (a face found twice is kept once), best first.

    Short range (near faces), full range (far faces), and full range again on an antialiased
    copy shrunk to :data:`SMALL_FACE_SIDE`: the detectors' own resampling to 128 / 192 px does
    not antialias, and a face of 50 px in a 1000 px photo is lost in that aliasing. When all
    that finds nothing, both models look again in overlapping tiles of half the photo's short
    side (read from a copy at :data:`TILE_SIDE` px a tile): a speaker's face of 85 px in a
    900 x 700 hall is found there. Colour and greyscale photos alike (grey is repeated to RGB).
    """
    faces: list[Face] = []

    def add(found: Face) -> None:
        if all(_box_iou(found.box, f.box) < 0.3 for f in faces):
            faces.append(found)

    near, far = detect_faces(rgb, model="short"), detect_faces(rgb, model="full")
    for found in near + far:
        add(found)
    h, w = rgb.shape[:2]
    scale = SMALL_FACE_SIDE / max(h, w)
    if scale < 0.75:
        small = resize_float(as_rgb(rgb), max(1, round(w * scale)), max(1, round(h * scale)))
        for found in detect_faces(small, model="full"):
            box = tuple(v / scale for v in found.box)
            add(Face(box, found.score, found.keypoints / scale))
    if not faces and min(h, w) >= 2 * 64:
        # a face of 5-10 % of the photo (a speaker in a hall) is a few pixels in the models'
        # 128 / 192 px inputs: look again in overlapping tiles of half the short side, each
        # from an antialiased copy at TILE_SIDE px
        scale = min(1.0, TILE_SIDE / (min(h, w) / 2))
        image = as_rgb(rgb)
        if scale < 1.0:
            image = resize_float(image, max(1, round(w * scale)), max(1, round(h * scale)))
        side = min(image.shape[:2]) // 2
        for y in _tile_starts(image.shape[0], side):
            for x in _tile_starts(image.shape[1], side):
                tile = image[y : y + side, x : x + side]
                for model in ("short", "full"):
                    for found in detect_faces(tile, model=model):
                        box = (
                            (found.box[0] + x) / scale,
                            (found.box[1] + y) / scale,
                            (found.box[2] + x) / scale,
                            (found.box[3] + y) / scale,
                        )
                        shift = np.array([x, y], np.float64)
                        add(Face(box, found.score, (found.keypoints + shift) / scale))
    # one decision of what a face is, for every caller: a detection FaceMesh also sees as one
    faces = [f for f in faces if is_face(rgb, f)]
    near = [f for f in near if any(f is g for g in faces)]
    far = [f for f in far if any(f is g for g in faces)]
    return FaceSearch(sorted(faces, key=lambda f: -f.score), near or far)


def is_face(rgb: np.ndarray, face: Face) -> bool:
    """Whether a detection is a face: FaceMesh, run on the detection's crop, sees one there.

    BlazeFace alone calls a spoon's reflection on scikit-image's coffee photo a face (score
    0.53) and one eye of its cat (0.56); FaceMesh's face flag on those crops is 0.002 and 0.15,
    and 1.000 on the bundled sitters' faces, so its own threshold (0.5) tells them apart.
    """
    return _shared_landmarker().presence(rgb, face) >= _PRESENCE_THRESHOLD


def _box_iou(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    w = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    h = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - w * h
    return w * h / union if union > 0 else 0.0


def _warp(
    image: np.ndarray,
    origin: np.ndarray,
    step_x: np.ndarray,
    step_y: np.ndarray,
    size: int,
    *,
    replicate: bool,
) -> np.ndarray:
    """Bilinear samples of ``image`` on a ``size x size`` grid, as float32.

    Output pixel (row i, column j) is read at ``origin + j * step_x + i * step_y``, in MediaPipe
    coordinates (pixel centres on integers). This is what MediaPipe's ImageToTensorCalculator
    does on the CPU (an OpenCV warp of the ROI's corners onto the tensor's, INTER_LINEAR, no
    antialiasing); reproducing it exactly gives the models the inputs their thresholds were set
    on. The border is replicated, or black (zero) with ``replicate=False``.
    """
    j = np.arange(size, dtype=np.float64)
    xs = origin[0] + j[None, :] * step_x[0] + j[:, None] * step_y[0]
    ys = origin[1] + j[None, :] * step_x[1] + j[:, None] * step_y[1]
    mode = "nearest" if replicate else "grid-constant"
    out = np.empty((size, size, 3), np.float32)
    for c in range(3):
        out[..., c] = ndimage.map_coordinates(image[..., c], [ys, xs], order=1, mode=mode, cval=0.0)
    return out


class FaceLandmarker:
    """MediaPipe FaceMesh: 468 landmarks of one face, from a detection.

    Parameters
    ----------
    num_threads : int
        Interpreter threads.
    refine : bool
        Run the model a second time on the crop placed by its own first answer (the eye corners
        level it, the landmarks' extent sizes it), which is what MediaPipe does from one video
        frame to the next. It steadies the result when the detector's eye keypoints are rough,
        e.g. on a tilted head, at the cost of a second pass.

    Notes
    -----
    An instance wraps one interpreter: do not call it from several threads at once.
    """

    MODEL = "face_landmark.tflite"
    SIZE = 192

    def __init__(self, num_threads: int = 2, *, refine: bool = True) -> None:
        self.refine = refine
        self._interpreter = _litert_load(self.MODEL, num_threads, what="the face models")
        self._input = self._interpreter.get_input_details()[0]["index"]
        # (1, 1, 1, 1404) landmarks and (1, 1, 1, 1) face flag, told apart by size
        outputs = {int(d["shape"][-1]): d["index"] for d in self._interpreter.get_output_details()}
        self._points, self._flag = outputs[NUM_LANDMARKS * 3], outputs[1]

    @staticmethod
    def roi_from_face(face: Face) -> tuple[float, float, float, float]:
        """The crop MediaPipe takes for a detection: ``(centre x, centre y, side, angle)``.

        The detection's box centre; rotated so that the line from the right to the left eye
        keypoint is horizontal; the box's long side enlarged 1.5 times, made square.
        """
        cx, cy = face.center
        x0, y0, x1, y1 = face.box
        return cx, cy, max(x1 - x0, y1 - y0) * _CROP_SCALE, face.roll

    @staticmethod
    def roi_from_landmarks(points: np.ndarray) -> tuple[float, float, float, float]:
        """The crop MediaPipe tracks with: the landmarks' extent, levelled by the eye corners."""
        xy = np.asarray(points)[:, :2]
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        (xr, yr), (xl, yl) = xy[33], xy[263]  # outer corners of the right and left eye
        side = float(max(hi - lo)) * _CROP_SCALE
        return (
            float(lo[0] + hi[0]) / 2,
            float(lo[1] + hi[1]) / 2,
            side,
            float(np.arctan2(yl - yr, xl - xr)),
        )

    def run(self, rgb: np.ndarray, face: Face) -> FaceLandmarks:
        """All the model says about ``face``: 3-D landmarks, presence score and the crop used."""
        image = as_rgb(rgb)
        result = self._pass(image, self.roi_from_face(face))
        if self.refine and result.presence >= _PRESENCE_THRESHOLD:
            second = self._pass(image, self.roi_from_landmarks(result.points))
            if second.presence >= _PRESENCE_THRESHOLD:
                result = second
        return result

    def presence(self, rgb: np.ndarray, face: Face) -> float:
        """The model's face flag on the detection's crop (one pass): how sure it is of a face."""
        return self._pass(as_rgb(rgb), self.roi_from_face(face)).presence

    def __call__(self, rgb: np.ndarray, face: Face, *, z: bool = False) -> np.ndarray:
        """Landmarks of ``face`` in ``rgb``.

        Parameters
        ----------
        rgb : (H, W, 3) float ndarray in [0, 1]
        face : Face
            Where the face is (from :func:`detect_faces`).
        z : bool
            Also return the depth column.

        Returns
        -------
        (468, 2) or (468, 3) float ndarray
            ``(x, y[, z])`` pixels, in FaceMesh's landmark order; see
            :data:`chitrakar.person.face_geometry.FEATURES`. They are
            returned even if the model doubts there is a face (see :meth:`run` for its score).
        """
        points = self.run(rgb, face).points
        return points if z else points[:, :2].copy()

    def _pass(self, image: np.ndarray, roi: tuple[float, float, float, float]) -> FaceLandmarks:
        cx, cy, side, angle = roi
        cos, sin = np.cos(angle), np.sin(angle)
        # the rotated square's corner and the image steps of one crop pixel along its rows and
        # columns, in MediaPipe coordinates; the border replicated, values in [0, 1]
        axis_x, axis_y = np.array([cos, sin]), np.array([-sin, cos])
        corner = np.array([cx, cy]) - _HALF_PIXEL - (axis_x + axis_y) * side / 2.0
        step = side / self.SIZE
        crop = _warp(image, corner, axis_x * step, axis_y * step, self.SIZE, replicate=True)
        _invoke(self._interpreter, self._input, crop[None])
        raw = self._interpreter.get_tensor(self._points).reshape(NUM_LANDMARKS, 3)
        flag = float(self._interpreter.get_tensor(self._flag).ravel()[0])
        presence = 1.0 / (1.0 + np.exp(-np.clip(flag, -_SCORE_CLIP, _SCORE_CLIP)))
        # crop pixels (0..192) -> centred unit square -> rotated and scaled into the image (the
        # half pixels of MediaPipe's coordinates cancel: its centre was ours minus a half)
        u = raw[:, 0].astype(np.float64) / self.SIZE - 0.5
        v = raw[:, 1].astype(np.float64) / self.SIZE - 0.5
        points = np.column_stack(
            [
                cx + (cos * u - sin * v) * side,
                cy + (sin * u + cos * v) * side,
                raw[:, 2].astype(np.float64) / self.SIZE * side,
            ]
        )
        return FaceLandmarks(points=points, presence=float(presence), roi=(cx, cy, side, angle))


@functools.cache
def _shared_landmarker() -> FaceLandmarker:
    return FaceLandmarker()


def face_landmarks(
    rgb: np.ndarray, face: Face | None = None, *, z: bool = False
) -> np.ndarray | None:
    """FaceMesh landmarks of a face in a photo.

    Parameters
    ----------
    rgb : (H, W, 3) float ndarray in [0, 1]
    face : Face, optional
        The face to place them on; default the best one :func:`detect_faces` finds.
    z : bool
        Also return the depth column.

    Returns
    -------
    (468, 2) or (468, 3) float ndarray, or None
        ``(x, y[, z])`` pixels; None when no face is found or the landmark model does not see
        a face in the detection's crop.
    """
    if face is None:
        faces = detect_faces(rgb)
        if not faces:
            return None
        face = faces[0]
    result = _shared_landmarker().run(rgb, face)
    if result.presence < _PRESENCE_THRESHOLD:
        return None
    return result.points if z else result.points[:, :2].copy()
