"""The whole photo-to-Jordan-curve pipeline, stage after stage, with timings.

This is what the CLI and the web app call; it never touches the file system except to read
the photo (writing is :mod:`chitrakar.export`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import tone
from .curve import draw_curve, stipple
from .curve.records import (
    CurveDrawer,
    CurveParams,
    timed,
)
from .output.portrait import Box, Framing, Portrait
from .params import DEFAULT_MAX_SIZE, MIN_SIDE, PortraitParams
from .person import face, segment
from .person.importance import portrait_darkness
from .photo import capture

#: Stage names in pipeline order (progress displays count these).
STAGES = (
    "load", "segment", "tone", "features", "stipple", "tour", "uncross", "verify", "score",
)  # fmt: skip


@dataclass(frozen=True)
class Prepared:
    """The seed-independent part of a portrait: photo, person, tone and stipple density.

    Computed once and shared by every variant (:func:`finish_portrait` with other seeds).
    """

    photo: capture.Photo
    segmentation: segment.Segmentation
    tone: tone.Tone
    density: np.ndarray
    timings_s: dict[str, float]
    face_box: tuple[float, float, float, float] | None = None
    feature_mask: np.ndarray | None = None
    landmarks: np.ndarray | None = None
    #: Drawn coverage per unit of target darkness (``tone_map="line"``; see ``line_density``).
    ink: float | None = None
    framing: Framing | None = None


def prepare_portrait(
    source: str | capture.Photo,
    params: PortraitParams,
    *,
    on_stage: Callable[[str], None] | None = None,
) -> Prepared:
    """Load, segment, tone and build the stipple density (deterministic, no seed needed)."""
    params.validate()
    timings: dict[str, float] = {}
    with timed(timings, "load", on_stage):
        whole = (
            source
            if isinstance(source, capture.Photo)
            else capture.load_image(source, max_size=params.max_size)
        )
    with timed(timings, "segment", on_stage):
        photo, seg, framing = frame_and_segment(whole, params)
    with timed(timings, "tone", on_stage):
        toned = tone.tone_image(
            photo.rgb,
            None if params.segmenter == "none" else seg.alpha,
            cat=params.cat,
            sigma=params.sigma,
            mode=params.enhance,
            weight=params.enhance_weight,
        )
        levels = tone.adjust_levels(
            toned.tone,
            black=params.black,
            white=params.white,
            contrast=params.contrast,
            invert=params.invert,
        )
        dark = stipple.darkness(levels, seg.alpha, gamma=params.gamma)
        # no stipples where the (adjusted) photo is near white: light areas stay blank
        dark[levels >= params.white_cutoff] = 0.0
        toned = dataclasses.replace(toned, tone=levels)
    face_box, features, marks = None, None, None
    # the sitter's landmarks: for the importance map, the feature emphasis and the likeness
    # score (run on the framed photo, where the face is large enough for good ones)
    with timed(timings, "features", on_stage):
        from .person import face

        found = face.detect_faces(photo.rgb)
        if found:
            marks = face.face_landmarks(photo.rgb, found[0])
            face_box = found[0].box
            if marks is not None and params.importance == "none" and params.features > 0:
                # more points around eyes, brows, nose and lips: they stay crisp
                features = face.feature_mask(dark.shape, marks) * (seg.alpha > 0)
                dark = dark * (1.0 + params.features * features)
        if marks is not None and params.importance == "face":
            pen_px = params.pen_px(photo.width, photo.height)
            dark = portrait_darkness(
                dark,
                marks,
                body=params.body,
                features=params.features,
                pen_px=pen_px,
                outlines=params.outlines,
            )
    ink = None
    if params.tone_map == "line":
        pen = params.pen_px(photo.width, photo.height)
        density, ink = stipple.line_density(dark, params.points, pen, stippler=params.stippler)
    else:
        density = dark
    return Prepared(photo, seg, toned, density, timings, face_box, features, marks, ink, framing)


#: The resolution rule: the working image is resampled (up as well as down from the photo's
#: own size) so that the person region has at least this many pixels per point...
PIXELS_PER_POINT = 2.0
#: ... but the working image never has more pixels than this (about 100 bytes a working
#: pixel pass through the stages: 6 Mpx stays within the 1 GB a run may take).
MAX_WORKING_PIXELS = 6_000_000
#: Long side of the whole-photo preview kept for stages.png (faces and crop marked on it).
PREVIEW_SIZE = 400


def _segmenter(params: PortraitParams) -> segment.Segmenter | str:
    if params.segmenter != "maskrcnn":
        return params.segmenter
    from .person.maskrcnn import MaskRCNNSegmenter

    # person_mask already keeps unsure pixels next to the person: no second hair step here
    return MaskRCNNSegmenter(params.weights, person_index=params.person, keep_threshold=None)


#: The crops around a face of width w (``--frame``): (width, height, from above the face), in
#: face widths. ``portrait`` (the default) is the head: 1.6 w x 2.0 w from 0.6 w above it, the
#: face about 60 % of the drawing's width, at :data:`HEAD_FRAME_POINTS` points and more;
#: ``shoulders`` (2.2 w x 2.75 w) takes in the shoulders. benchmarks/likeness.py (issue 12, 23
#: photos x 2 seeds, 10,000 points): the head 0.554 mean identity distance, 40/46 ranked first;
#: head and shoulders 0.583, 38/46; a still wider frame (3.2 w x 4 w) spent most of the points
#: on clothes.
FRAMINGS: dict[str, tuple[float, float, float]] = {
    "portrait": (1.6, 2.0, 0.6),
    "shoulders": (2.2, 2.75, 0.6),
}
#: ``portrait`` is the head frame from the second count of points up, the head-and-shoulders
#: frame up to the first, and between them interpolated in log(points): with few points a face
#: drawn large is a sparse line that detectors miss (at 3,000 points OpenCV's Haar cascade found
#: 15/46 drawings with the head and shoulders, 8/46 with the head; the identity distance the same).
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


def frame_and_segment(
    whole: capture.Photo, params: PortraitParams
) -> tuple[capture.Photo, segment.Segmentation, Framing]:
    """Faces first: find the sitter on the whole photo, crop, segment the crop, size it for N.

    1. Every face on the whole photo (BlazeFace short and full range,
       :func:`chitrakar.face.find_all_faces`) and the segmenter's person regions; the sitter
       is the person or face with the largest face (``params.person``: K-th from the left,
       :func:`chitrakar.segment.find_sitters`).
    2. ``frame="portrait"`` (or ``"shoulders"``): the head (or the head and shoulders) around
       the sitter's face (:func:`frame_size`) are read again from the source at full
       resolution and segmented on their own (where the selfie model works best). If no
       person region there holds the face, a region grown from the face is used instead
       (:attr:`Framing.region` ``"face"``).
    3. The resolution rule: if the person has fewer than :data:`PIXELS_PER_POINT` pixels per
       point, the region is read again larger (at most :data:`MAX_WORKING_PIXELS`).

    Raises
    ------
    SegmentationError
        When the photo has neither a face nor a person region, or ``params.person`` is not
        one of those found.
    """
    none = params.segmenter == "none"
    found = face.find_all_faces(whole.rgb) if not none or params.frame in FRAMINGS else []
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
    return work, seg, framing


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
    mask = face.head_and_shoulders_mask(rgb.shape, sitter.box, marks)
    return segment.Segmentation(probability, mask, segment.feather(mask, params.feather_px))


def _resize_segmentation(
    seg: segment.Segmentation, width: int, height: int, feather_px: float
) -> segment.Segmentation:
    """The same person at another size: the map resampled, the mask re-thresholded, the edge
    feathered again (the model's own map is 256 x 256, so nothing finer is lost)."""
    probability = np.clip(capture.resize_float(seg.probability, width, height), 0.0, 1.0)
    mask = capture.resize_float(seg.mask.astype(np.float64), width, height) > 0.5
    return segment.Segmentation(probability, mask, segment.feather(mask, feather_px))


def finish_portrait(
    prepared: Prepared,
    params: PortraitParams,
    *,
    on_stage: Callable[[str], None] | None = None,
    drawer: CurveDrawer = draw_curve,
    score: bool = True,
    identity: bool = False,
) -> Portrait:
    """Stipple, tour, uncross, verify and score with ``params.seed`` (drawn if None).

    ``drawer`` runs the curve stages: :func:`chitrakar.curve.draw_curve` here, or a
    :class:`chitrakar.worker.CurveWorker` that loaded them in a helper process meanwhile.
    ``score=False`` leaves the likeness score to :func:`score_portrait` (the CLI runs it
    while the pictures are written); ``identity`` adds dlib's identity distance to it
    (:func:`score_portrait`).
    """
    params = params.with_seed()
    params.validate()
    person = None if params.segmenter == "none" else prepared.segmentation.mask
    curve = drawer(prepared.tone.tone, prepared.density, CurveParams.of(params), on_stage, person)
    portrait = Portrait(
        params=params,
        photo=prepared.photo,
        segmentation=prepared.segmentation,
        tone=prepared.tone,
        curve=curve,
        face_box=prepared.face_box,
        timings_s={**prepared.timings_s, **curve.timings_s},
        framing=prepared.framing,
        landmarks=prepared.landmarks,
        ink=prepared.ink,
    )
    return score_portrait(portrait, on_stage=on_stage, identity=identity) if score else portrait


def score_portrait(
    portrait: Portrait,
    *,
    on_stage: Callable[[str], None] | None = None,
    identity: bool = False,
) -> Portrait:
    """``portrait`` with its likeness scores: to the tone, and of the face as drawn.

    ``identity`` also measures dlib's identity distance when the ``likeness`` extra is
    installed (about 0.1 s a drawing once the photo's face is known, 0.8 s the first time),
    and then it ranks the drawing (:attr:`chitrakar.output.score.FaceLikeness.value`):
    ``--variants`` asks for it, a single portrait does not.
    """
    from .output.score import face_likeness, tone_ssim

    timings = dict(portrait.timings_s)
    tone_image, alpha = portrait.tone.tone, portrait.segmentation.alpha
    with timed(timings, "score", on_stage):
        whole = tone_ssim(portrait.curve.vertices, tone_image, alpha)
        face = (
            None
            if portrait.face_box is None
            else tone_ssim(portrait.curve.vertices, tone_image, alpha, box=portrait.face_box)
        )
        drawn = None
        if portrait.landmarks is not None:
            w, h = portrait.photo.width, portrait.photo.height
            drawn = face_likeness(
                portrait.curve.vertices,
                portrait.photo.rgb,
                portrait.landmarks,
                pen_px=portrait.params.pen_px(w, h),
                identity=identity,
            )
    return dataclasses.replace(
        portrait, tone_ssim=whole, face_ssim=face, face_likeness=drawn, timings_s=timings
    )


def make_portrait(
    source: str | capture.Photo,
    params: PortraitParams | None = None,
    *,
    on_stage: Callable[[str], None] | None = None,
    drawer: CurveDrawer = draw_curve,
    score: bool = True,
) -> Portrait:
    """Run every stage from a photo to a verified Jordan curve.

    Parameters
    ----------
    source : str or Photo
        A photo path, ``sample:NAME``, or an already loaded :class:`~chitrakar.capture.Photo`.
    params : PortraitParams, optional
        Defaults to ``PortraitParams()``; a missing seed is drawn and recorded.
    on_stage : callable, optional
        Called with each stage name as it starts (for progress displays).
    drawer : callable, optional
        Where the curve stages run (see :func:`finish_portrait`).
    score : bool
        Score the likeness (else see :func:`score_portrait`).

    Returns
    -------
    Portrait
    """
    params = (params or PortraitParams()).with_seed()
    prepared = prepare_portrait(source, params, on_stage=on_stage)
    return finish_portrait(prepared, params, on_stage=on_stage, drawer=drawer, score=score)
