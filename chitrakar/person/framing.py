"""Framing: find the sitter, crop the portrait around them, segment it, size it for N points.

:func:`frame_sitter` is the one place a portrait's sitter is found: it returns the working
photo, the person in it, how it was framed (:class:`Framing`, kept in ``curve.json``) and the
sitter's face and FaceMesh landmarks on the working photo, which the later stages (feature
emphasis, importance map, likeness score) take from it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from ..params import DEFAULT_MAX_SIZE, MIN_SIDE, PortraitParams
from ..photo import capture
from . import face, face_geometry, segment
from .face import Face

Box = tuple[float, float, float, float]


@dataclass(frozen=True)
class Framing:
    """How the sitter was found and framed: shown in ``stages.png``, kept in ``curve.json``.

    Attributes
    ----------
    faces : tuple of boxes
        Every face found on the whole photo, ``(x0, y0, x1, y1)`` in source pixels.
    face : box or None
        The sitter's face (source pixels); None when the chosen person shows no face.
    crop : box or None
        The portrait crop (the head, or the head and shoulders) read from the source (source
        pixels); None: whole photo.
    region : str
        ``"model"`` (the segmenter's person region), ``"face"`` (no region held the face: a
        head-and-shoulders region grown from it,
        :func:`chitrakar.person.face_geometry.head_and_shoulders_mask`) or ``"whole"``
        (``--segmenter none``).
    people : int
        Person regions and faces outside any region on the whole photo.
    pixels_per_point : float
        Person pixels of the working image per point (at least :data:`PIXELS_PER_POINT`
        unless :data:`MAX_WORKING_PIXELS` stopped it).
    preview : (h, w, 3) uint8 ndarray
        The whole photo, long side at most :data:`PREVIEW_SIZE`.
    preview_box : box
        The source region the preview shows.
    """

    faces: tuple[Box, ...]
    face: Box | None
    crop: Box | None
    region: str
    people: int
    pixels_per_point: float
    preview: np.ndarray = field(repr=False, compare=False)
    preview_box: Box = (0.0, 0.0, 0.0, 0.0)

    def as_dict(self) -> dict[str, object]:
        """The JSON-able part (for ``curve.json``)."""
        return {
            "faces": [list(f) for f in self.faces],
            "face": None if self.face is None else list(self.face),
            "crop": None if self.crop is None else list(self.crop),
            "region": self.region,
            "people": self.people,
            "pixels_per_point": self.pixels_per_point,
        }

    @property
    def note(self) -> str | None:
        """A sentence for the run's summary when the person region is not the model's."""
        if self.region == "face":
            return (
                "the segmentation model found no person holding the face: drawn inside a "
                "head-and-shoulders region grown from the face"
            )
        return None


@dataclass(frozen=True, eq=False)
class FramedSitter:
    """What :func:`frame_sitter` found: the working photo and the sitter in it.

    Attributes
    ----------
    photo : Photo
        The working photo (the crop around the sitter, or the whole photo), at the resolution
        the stages run at.
    segmentation : Segmentation
        The person on ``photo``.
    framing : Framing
        How the sitter was found and framed (source pixels).
    face : Face or None
        The best face BlazeFace finds on ``photo`` (:func:`chitrakar.person.face.detect_faces`):
        the sitter's once framed; None when there is none.
    landmarks : (468, 2) float ndarray or None
        FaceMesh's landmarks of ``face`` on ``photo``; None without a face, or when FaceMesh
        sees none in its crop.
    """

    photo: capture.Photo
    segmentation: segment.Segmentation
    framing: Framing
    face: Face | None
    landmarks: np.ndarray | None


#: The resolution rule: the working image is resampled (up as well as down from the photo's
#: own size) so that the person region has at least this many pixels per point...
PIXELS_PER_POINT = 2.0
#: ... but the working image never has more pixels than this (a run's memory stays bounded:
#: docs/decisions.md).
MAX_WORKING_PIXELS = 6_000_000
#: Long side of the whole-photo preview kept for stages.png (faces and crop marked on it).
PREVIEW_SIZE = 400


def _segmenter(params: PortraitParams) -> segment.Segmenter | str:
    if params.segmenter != "maskrcnn":
        return params.segmenter
    from .maskrcnn import MaskRCNNSegmenter

    # person_mask already keeps unsure pixels next to the person: no second hair step here
    return MaskRCNNSegmenter(params.weights, person_index=params.person, keep_threshold=None)


#: The crops around a face of width w (``--frame``): (width, height, from above the face), in
#: face widths. ``portrait`` (the default) is the head: 1.6 w x 2.0 w from 0.6 w above it, the
#: face about 60 % of the drawing's width, at :data:`HEAD_FRAME_POINTS` points and more;
#: ``shoulders`` (2.2 w x 2.75 w) takes in the shoulders. A bigger face is a better likeness
#: (docs/decisions.md).
FRAMINGS: dict[str, tuple[float, float, float]] = {
    "portrait": (1.6, 2.0, 0.6),
    "shoulders": (2.2, 2.75, 0.6),
}
#: ``portrait`` is the head frame from the second count of points up, the head-and-shoulders
#: frame up to the first, and between them interpolated in log(points): with few points a face
#: drawn large is a sparse line that detectors miss (docs/decisions.md).
HEAD_FRAME_POINTS = (3_000, 10_000)
#: Crop only when the head-and-shoulders box is at most this share of the photo.
FRAME_MAX_SHARE = 1.0


def frame_size(frame: str, points: int) -> tuple[float, float, float]:
    """The crop of ``frame`` for ``points`` points: (width, height, above) in face widths.

    Examples
    --------
    >>> frame_size("portrait", 10_000), frame_size("portrait", 1_000)
    ((1.6, 2.0, 0.6), (2.2, 2.75, 0.6))
    >>> tuple(round(v, 2) for v in frame_size("portrait", 5_000))
    (1.95, 2.43, 0.6)
    """
    if frame != "portrait":
        return FRAMINGS[frame]
    few, many = HEAD_FRAME_POINTS
    t = float(np.clip(np.log(max(points, 1) / few) / np.log(many / few), 0.0, 1.0))
    across, down, above = (
        wide + t * (tight - wide)
        for wide, tight in zip(FRAMINGS["shoulders"], FRAMINGS["portrait"], strict=True)
    )
    return across, down, above


def head_and_shoulders(
    face_box: Box, width: int, height: int, size: tuple[float, float, float]
) -> Box:
    """A portrait crop (4:5) around a face box, shifted (not shrunk) to stay inside the image.

    ``size`` is (width, height, above) in face widths (:func:`frame_size`).
    """
    x0, y0, x1, _y1 = face_box
    w = x1 - x0
    across, down, above = size
    cw, ch = min(across * w, width), min(down * w, height)
    left = min(max((x0 + x1) / 2 - cw / 2, 0.0), width - cw)
    top = min(max(y0 - above * w, 0.0), height - ch)
    return (left, top, left + cw, top + ch)


def frame_sitter(whole: capture.Photo, params: PortraitParams) -> FramedSitter:
    """Faces first: find the sitter on the whole photo, crop, segment the crop, size it for N.

    1. Every face on the whole photo (BlazeFace short and full range,
       :func:`chitrakar.person.face.find_all_faces`) and the segmenter's person regions; the sitter
       is the person or face with the largest face (``params.person``: K-th from the left,
       :func:`chitrakar.person.segment.find_sitters`).
    2. ``frame="portrait"`` (or ``"shoulders"``): the head (or the head and shoulders) around
       the sitter's face (:func:`frame_size`) are read again from the source at full
       resolution and segmented on their own (where the selfie model works best). If no
       person region there holds the face, a region grown from the face is used instead
       (:attr:`Framing.region` ``"face"``).
    3. The resolution rule: if the person has fewer than :data:`PIXELS_PER_POINT` pixels per
       point, the region is read again larger (at most :data:`MAX_WORKING_PIXELS`).
    4. The sitter's face and landmarks on that working photo (:class:`FramedSitter`): found
       again there, where the face is large enough for good ones, unless the working photo is
       the whole photo as step 1 saw it (then step 1's detections are those).

    Raises
    ------
    SegmentationError
        When the photo has neither a face nor a person region, or ``params.person`` is not
        one of those found.
    """
    none = params.segmenter == "none"
    search = face.search_faces(whole.rgb) if not none or params.frame in FRAMINGS else None
    found = [] if search is None else search.faces
    boxes = [f.box for f in found]
    model = _segmenter(params)
    ready = segment.get_segmenter(model) if isinstance(model, str) else model
    probability = np.ones(whole.rgb.shape[:2]) if none else ready(whole.rgb)
    sitters, labels = segment.find_sitters(
        np.zeros_like(probability) if none else probability,
        threshold=params.mask_threshold,
        faces=boxes,
    )
    chosen = None
    if sitters or not none:
        if not sitters:
            raise segment.no_person_error(labels)
        # Mask R-CNN picks the person itself (instances, not regions of one map)
        chosen = segment.choose_person(
            sitters, labels.shape, None if params.segmenter == "maskrcnn" else params.person
        )
    sitter = None
    if chosen is not None and chosen.face is not None:
        sitter = next(f for f in found if f.box == chosen.face)
    crop = None
    if params.frame in FRAMINGS and sitter is not None:
        size = frame_size(params.frame, params.points)
        box = head_and_shoulders(sitter.box, whole.width, whole.height, size)
        box = _at_least(whole, box, MIN_SIDE)  # a thumbnail's head is a few dozen pixels
        if (box[2] - box[0]) * (box[3] - box[1]) <= FRAME_MAX_SHARE * whole.width * whole.height:
            crop = box
    if crop is None:
        work = whole
        if none:
            mask = np.ones(whole.rgb.shape[:2], bool)
            seg, region = segment.Segmentation(probability, mask, mask.astype(float)), "whole"
        elif chosen is not None and chosen.has_region:
            mask = segment.region_mask(
                probability, labels, sitters, chosen, threshold=params.mask_threshold
            )
            seg = segment.Segmentation(probability, mask, segment.feather(mask, params.feather_px))
            region = "model"
        else:
            assert sitter is not None
            seg, region = _face_region(whole.rgb, probability, sitter, params), "face"
    else:
        work = _read_region(whole, _to_source(whole, crop), None, params.max_size)
        in_crop = None if sitter is None else _move_face(sitter, whole, work)
        seg, region = _segment_around(work, in_crop, ready, params)
    # the resolution rule: enough person pixels for N points
    need = PIXELS_PER_POINT * params.points
    have = max(int(seg.mask.sum()), 1)
    if have < need:
        factor = min(
            np.sqrt(need / have) * 1.02,  # a little over, so that rounding never falls short
            np.sqrt(MAX_WORKING_PIXELS / (work.width * work.height)),
        )
        if factor > 1.0:
            bigger = _read_region(
                whole, work.source_box, round(max(work.width, work.height) * factor), None
            )
            seg = _resize_segmentation(seg, bigger.width, bigger.height, params.feather_px)
            work = bigger

    preview_scale = min(1.0, PREVIEW_SIZE / max(whole.width, whole.height))
    pw = max(1, round(whole.width * preview_scale))
    ph = max(1, round(whole.height * preview_scale))
    preview = capture.resize_float(whole.rgb, pw, ph) if preview_scale < 1 else whole.rgb
    framing = Framing(
        faces=tuple(_to_source(whole, b) for b in boxes),
        face=None if sitter is None else _to_source(whole, sitter.box),
        crop=None if crop is None else _to_source(whole, crop),
        region=region,
        people=len(sitters),
        pixels_per_point=float(seg.mask.sum()) / params.points,
        preview=np.round(np.clip(preview, 0, 1) * 255).astype(np.uint8),
        preview_box=whole.source_box,
    )
    # the same photo's pixels as step 1's (no crop, no resize): its detections are these
    if search is not None and work is whole:
        best = search.first
    else:
        best = [f for f in face.detect_faces(work.rgb) if face.is_face(work.rgb, f)]
    sitter_face = best[0] if best else None
    marks = None if sitter_face is None else face.face_landmarks(work.rgb, sitter_face)
    return FramedSitter(work, seg, framing, sitter_face, marks)


def _at_least(photo: capture.Photo, box: Box, side: float) -> Box:
    """``box`` (working pixels of ``photo``) grown about its centre, and moved inside the
    photo, until it spans at least ``side`` source pixels each way (what a photo read from a
    file must have): the head of a 100 px thumbnail is smaller than that."""
    sx0, sy0, sx1, sy1 = photo.source_box
    out = list(box)
    for axis, (extent, source) in enumerate(((photo.width, sx1 - sx0), (photo.height, sy1 - sy0))):
        lo, hi = box[axis], box[axis + 2]
        want = min(side * extent / source * 1.001, extent)  # a hair over, for rounding
        if hi - lo < want:
            centre = (lo + hi) / 2
            lo = min(max(centre - want / 2, 0.0), extent - want)
            out[axis], out[axis + 2] = lo, lo + want
    return out[0], out[1], out[2], out[3]


def _to_source(photo: capture.Photo, box: Box) -> Box:
    """Working pixels of ``photo`` -> source pixels."""
    sx0, sy0, sx1, sy1 = photo.source_box
    kx, ky = (sx1 - sx0) / photo.width, (sy1 - sy0) / photo.height
    return (sx0 + box[0] * kx, sy0 + box[1] * ky, sx0 + box[2] * kx, sy0 + box[3] * ky)


def _move_face(found: face.Face, old: capture.Photo, new: capture.Photo) -> face.Face:
    """A face in ``old``'s working pixels -> the same face in ``new``'s (a crop or rescale)."""
    ox0, oy0, ox1, oy1 = old.source_box
    nx0, ny0, nx1, ny1 = new.source_box
    kx = (ox1 - ox0) / old.width * new.width / (nx1 - nx0)
    ky = (oy1 - oy0) / old.height * new.height / (ny1 - ny0)
    dx = (ox0 - nx0) * new.width / (nx1 - nx0)
    dy = (oy0 - ny0) * new.height / (ny1 - ny0)
    x0, y0, x1, y1 = found.box
    points = found.keypoints * (kx, ky) + (dx, dy)
    return face.Face((x0 * kx + dx, y0 * ky + dy, x1 * kx + dx, y1 * ky + dy), found.score, points)


def _read_region(
    whole: capture.Photo, source_box: Box, long_side: int | None, max_size: int | None
) -> capture.Photo:
    """``source_box`` of the photo, from the source at full resolution where there is one.

    ``long_side`` resamples it to exactly that (enlarging too); else it is shrunk to
    ``max_size`` at most.
    """
    if whole.path is not None:
        return dataclasses.replace(
            capture.load_image(
                whole.path,
                max_size=max_size or DEFAULT_MAX_SIZE,
                crop=source_box,
                size=long_side,
            ),
            source=whole.source,
        )
    # an image given as an array: resample its pixels
    sx0, sy0, sx1, sy1 = whole.source_box
    kx, ky = whole.width / (sx1 - sx0), whole.height / (sy1 - sy0)
    x0, y0 = (source_box[0] - sx0) * kx, (source_box[1] - sy0) * ky
    x1, y1 = (source_box[2] - sx0) * kx, (source_box[3] - sy0) * ky
    w, h = x1 - x0, y1 - y0
    if long_side is None:
        assert max_size is not None
        long_side = min(max_size, round(max(w, h)))
    scale = long_side / max(w, h)
    rows, cols = slice(int(y0), int(np.ceil(y1))), slice(int(x0), int(np.ceil(x1)))
    pixels = whole.rgb[rows, cols]
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    rgb = pixels if pixels.shape[1::-1] == size else capture.resize_float(pixels, *size)
    return capture.Photo(np.clip(rgb, 0.0, 1.0), whole.source, whole.source_size, source_box, None)


def _segment_around(
    work: capture.Photo,
    sitter: face.Face | None,
    model: segment.Segmenter,
    params: PortraitParams,
) -> tuple[segment.Segmentation, str]:
    """Segment a head-and-shoulders crop: the region holding the sitter's face, else one
    grown from the face."""
    if params.segmenter == "none":
        mask = np.ones(work.rgb.shape[:2], bool)
        return segment.Segmentation(np.ones(mask.shape), mask, mask.astype(float)), "whole"
    probability = model(work.rgb)
    faces = [] if sitter is None else [sitter.box]
    people, labels = segment.find_people(probability, threshold=params.mask_threshold, faces=faces)
    mine = [p for p in people if p.face is not None]
    if mine or (sitter is None and people):
        chosen = mine[0] if mine else max(people, key=lambda p: p.area)
        mask = segment.region_mask(
            probability, labels, people, chosen, threshold=params.mask_threshold
        )
        alpha = segment.feather(mask, params.feather_px)
        return segment.Segmentation(probability, mask, alpha), "model"
    if sitter is None:
        raise segment.no_person_error(labels)
    return _face_region(work.rgb, probability, sitter, params), "face"


def _face_region(
    rgb: np.ndarray, probability: np.ndarray, sitter: face.Face, params: PortraitParams
) -> segment.Segmentation:
    """The fallback person region: head and shoulders grown from the face (and its mesh)."""
    marks = face.face_landmarks(rgb, sitter)
    mask = face_geometry.head_and_shoulders_mask(rgb.shape, sitter.box, marks)
    return segment.Segmentation(probability, mask, segment.feather(mask, params.feather_px))


def _resize_segmentation(
    seg: segment.Segmentation, width: int, height: int, feather_px: float
) -> segment.Segmentation:
    """The same person at another size: the map resampled, the mask re-thresholded, the edge
    feathered again (the model's own map is 256 x 256, so nothing finer is lost)."""
    probability = np.clip(capture.resize_float(seg.probability, width, height), 0.0, 1.0)
    mask = capture.resize_float(seg.mask.astype(np.float64), width, height) > 0.5
    return segment.Segmentation(probability, mask, segment.feather(mask, feather_px))
