"""The whole photo-to-Jordan-curve pipeline, stage after stage, with timings.

This is what the CLI and the web app call; it never touches the file system except to read
the photo (writing is :mod:`chitrakar.export`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from . import capture, face, segment, stipple, tone
from .curve import (
    DEFAULT_EFFORT,
    DEFAULT_LIFT,
    SOLVERS,
    UNCROSS_METHODS,
    Curve,
    CurveDrawer,
    CurveParams,
    draw_curve,
    timed,
)
from .errors import ParameterError
from .importance import DEFAULT_BODY, DEFAULT_FEATURES, portrait_darkness
from .refine import DEFAULT_REFINE
from .score import FaceLikeness, Likeness

#: Stage names in pipeline order (progress displays count these).
STAGES = (
    "load", "segment", "tone", "features", "stipple", "tour", "uncross", "verify", "score",
)  # fmt: skip
#: How tone becomes stipple density: ``line`` inks the drawing to the tone at the pen's width
#: (:func:`chitrakar.stipple.line_density`); ``linear`` is the paper's density = darkness.
TONE_MAPS = ("line", "linear")
#: Where the points go: ``face`` spends them on the head (:mod:`chitrakar.importance`),
#: ``none`` follows the tone alone.
IMPORTANCE_MAPS = ("face", "none")
#: The drawing's long side and the pen's width on paper, in mm (as ``[drawing] size`` and
#: ``[pen] width`` of the drawing configuration).
DEFAULT_SIZE_MM = 150.0
DEFAULT_PEN_MM = 0.5
#: The most kicks per point ``--effort`` takes: 100 x the default's length gain is long gone
#: by then, and beyond it a run takes hours (``--time-budget`` bounds a run by time instead).
MAX_EFFORT = 100.0
#: The float parameters, each of which must be finite (checked by :meth:`PortraitParams.validate`),
#: with the flag that sets each one where it is not the name's.
_FLOAT_OPTIONS = {
    "mask_threshold": None,
    "feather_px": None,
    "sigma": None,
    "enhance_weight": None,
    "gamma": None,
    "black": None,
    "white": None,
    "contrast": None,
    "white_cutoff": None,
    "features": None,
    "body": None,
    "size_mm": "--size",
    "pen_mm": "--pen",
    "effort": None,
    "time_budget": None,
    "lift": None,
}


@dataclass(frozen=True)
class PortraitParams:
    """Every parameter of a portrait; all of them are recorded in ``curve.json``."""

    points: int = 10_000
    seed: int | None = None
    max_size: int = capture.DEFAULT_MAX_SIZE
    segmenter: str = "mediapipe"
    frame: str = "portrait"
    person: int | None = None
    weights: str | None = None
    mask_threshold: float = 0.5
    feather_px: float = 4.0
    cat: str = "CAT16"
    sigma: float = 1.0
    laplace_radius: int = 1
    enhance: str = "add"
    enhance_weight: float = 1.0
    stippler: str = "voronoi"
    gamma: float = 1.0
    black: float = 0.0
    white: float = 1.0
    contrast: float = 1.0
    invert: bool = False
    white_cutoff: float = 1.0
    features: float = DEFAULT_FEATURES
    tone_map: str = "line"
    importance: str = "face"
    body: float = DEFAULT_BODY
    size_mm: float = DEFAULT_SIZE_MM
    pen_mm: float = DEFAULT_PEN_MM
    solver: str = "ils"
    effort: float = DEFAULT_EFFORT
    time_budget: float | None = None
    uncross: str = "exact"
    raster_connectivity: int = 8
    #: The tour runs along the tone's level lines (:attr:`chitrakar.curve.CurveParams.lift`;
    #: 0: a plain tour).
    lift: float = DEFAULT_LIFT
    #: Rounds of vertex moves after the tour, so the line's ink follows the density
    #: (:func:`chitrakar.refine.refine_vertices`; 0: none).
    refine: int = DEFAULT_REFINE

    def validate(self) -> None:
        """Raise :class:`ParameterError` for any impossible value (NaN and infinity too)."""
        for name, flag in _FLOAT_OPTIONS.items():
            value = getattr(self, name)
            if value is not None and not math.isfinite(value):
                flag = flag or "--" + name.replace("_", "-")
                raise ParameterError(f"{flag} must be a finite number, got {value}")
        if not stipple.MIN_POINTS <= self.points <= stipple.MAX_POINTS:
            raise ParameterError(
                f"--points must be between {stipple.MIN_POINTS} and {stipple.MAX_POINTS:,}, "
                f"got {self.points:,}"
            )
        if self.seed is not None and not 0 <= self.seed < 2**63:
            raise ParameterError(f"--seed must be between 0 and 2**63 - 1, got {self.seed}")
        if self.max_size < capture.MIN_SIDE:
            raise ParameterError(
                f"--max-size must be at least {capture.MIN_SIDE}, got {self.max_size}"
            )
        if self.frame not in ("portrait", "full"):
            raise ParameterError(f"--frame must be portrait or full, got {self.frame!r}")
        if self.person is not None and self.person < 1:
            raise ParameterError(f"--person counts from 1, got {self.person}")
        if self.segmenter not in segment.SEGMENTERS:
            raise ParameterError(f"unknown segmenter {self.segmenter!r}")
        if self.enhance not in tone.ENHANCE_MODES:
            raise ParameterError(f"--enhance must be one of {tone.ENHANCE_MODES}")
        if self.laplace_radius != 1:
            raise ParameterError("only the paper's radius-1 (3 x 3) Laplacian is implemented")
        if self.enhance_weight < 0:
            raise ParameterError(
                f"--enhance-weight must not be negative, got {self.enhance_weight}"
            )
        if self.gamma <= 0:
            raise ParameterError(f"--gamma must be positive, got {self.gamma}")
        if not 0.0 <= self.black < self.white <= 1.0:
            raise ParameterError(
                f"need 0 <= --black < --white <= 1, got {self.black}, {self.white}"
            )
        if self.contrast <= 0:
            raise ParameterError(f"--contrast must be positive, got {self.contrast}")
        if not 0.0 <= self.features <= 20.0:
            raise ParameterError(f"--features must be in [0, 20], got {self.features}")
        if self.tone_map not in TONE_MAPS:
            raise ParameterError(f"--tone-map must be one of {TONE_MAPS}, got {self.tone_map!r}")
        if self.importance not in IMPORTANCE_MAPS:
            raise ParameterError(
                f"--importance must be one of {IMPORTANCE_MAPS}, got {self.importance!r}"
            )
        if not 0.0 <= self.body <= 1.0:
            raise ParameterError(f"--body must be in [0, 1], got {self.body}")
        if not 10.0 <= self.size_mm <= 5000.0:
            raise ParameterError(f"--size must be between 10 mm and 5 m, got {self.size_mm} mm")
        if not 0.05 <= self.pen_mm <= 0.1 * self.size_mm:
            raise ParameterError(
                f"--pen must be between 0.05 mm and a tenth of the size, got {self.pen_mm} mm"
            )
        if not 0.0 < self.white_cutoff <= 1.0:
            raise ParameterError(f"--white-cutoff must be in (0, 1], got {self.white_cutoff}")
        if self.stippler not in stipple.STIPPLERS:
            raise ParameterError(f"unknown stippler {self.stippler!r}")
        if self.solver not in SOLVERS:
            raise ParameterError(f"unknown tour solver {self.solver!r}")
        if not 0 <= self.effort <= MAX_EFFORT:
            raise ParameterError(
                f"--effort must be between 0 and {MAX_EFFORT:g} kicks per point, got {self.effort}"
            )
        if self.time_budget is not None and not 0 < self.time_budget <= 3600:
            raise ParameterError(f"--time-budget must be in (0, 3600] s, got {self.time_budget}")
        if self.uncross not in UNCROSS_METHODS:
            raise ParameterError(f"--uncross must be one of {UNCROSS_METHODS}")
        if not 0.0 <= self.lift <= 10.0:
            raise ParameterError(f"--lift must be in [0, 10], got {self.lift}")
        if not 0 <= self.refine <= 100:
            raise ParameterError(f"--refine must be between 0 and 100 rounds, got {self.refine}")
        if self.raster_connectivity not in (4, 8):
            raise ParameterError("raster connectivity must be 4 or 8")

    def curve_params(self) -> CurveParams:
        """The options of the curve stages (:func:`chitrakar.curve.draw_curve`)."""
        assert self.seed is not None
        return CurveParams(
            points=self.points,
            seed=self.seed,
            stippler=self.stippler,
            solver=self.solver,
            effort=self.effort,
            time_budget=self.time_budget,
            uncross=self.uncross,
            raster_connectivity=self.raster_connectivity,
            lift=self.lift,
            refine=self.refine,
        )

    def pen_px(self, width: int, height: int) -> float:
        """The pen's width in pixels of a ``width`` x ``height`` working image."""
        return self.pen_mm / self.size_mm * max(width, height)

    def with_seed(self) -> PortraitParams:
        """The same parameters with a concrete seed (drawn fresh if none was given)."""
        if self.seed is not None:
            return self
        fresh = int(np.random.SeedSequence().generate_state(1, np.uint32)[0])
        return dataclasses.replace(self, seed=fresh)


@dataclass
class Portrait:
    """Everything a run produced, for the exporters and previews.

    ``curve`` holds the stipples, the verified Jordan curve and the reports of the curve
    stages; ``timings_s`` has every stage's seconds (the curve stages' too).
    """

    params: PortraitParams
    photo: capture.Photo
    segmentation: segment.Segmentation
    tone: tone.Tone
    curve: Curve
    score: Likeness | None = None
    face_score: Likeness | None = None
    face_box: tuple[float, float, float, float] | None = None
    timings_s: dict[str, float] = field(default_factory=dict)
    #: The sitter's FaceMesh landmarks on the working photo (None: no face found).
    landmarks: np.ndarray | None = None
    #: The face as drawn (:func:`chitrakar.score.face_likeness`): what "most alike" ranks by.
    likeness: FaceLikeness | None = None
    #: Drawn coverage per unit of target darkness (see :func:`chitrakar.stipple.line_density`).
    ink: float | None = None
    framing: Framing | None = None

    @property
    def seed(self) -> int:
        assert self.params.seed is not None
        return self.params.seed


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
        from . import face

        found = face.detect_faces(photo.rgb)
        if found:
            marks = face.face_landmarks(photo.rgb, found[0])
            face_box = found[0].box
            if marks is not None and params.importance == "none" and params.features > 0:
                # more points around eyes, brows, nose and lips: they stay crisp
                features = face.feature_mask(dark.shape, marks) * (seg.alpha > 0)
                dark = dark * (1.0 + params.features * features)
        if marks is not None and params.importance == "face":
            dark = portrait_darkness(dark, marks, body=params.body, features=params.features)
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
        The head-and-shoulders crop read from the source (source pixels); None: whole photo.
    region : str
        ``"model"`` (the segmenter's person region), ``"face"`` (no region held the face: a
        head-and-shoulders region grown from it, :func:`chitrakar.face.head_and_shoulders_mask`)
        or ``"whole"`` (``--segmenter none``).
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


def _segmenter(params: PortraitParams) -> segment.Segmenter | str:
    if params.segmenter != "maskrcnn":
        return params.segmenter
    from .maskrcnn import MaskRCNNSegmenter

    # person_mask already keeps unsure pixels next to the person: no second hair step here
    return MaskRCNNSegmenter(params.weights, person_index=params.person, keep_threshold=None)


#: Head-and-shoulders crop around a face of width w: 2.2 w wide, 2.75 w tall, from 0.6 w above
#: it. Tight: the face takes a third of the drawing, where a wider frame (3.2 w x 4 w) spent
#: most of the points on clothes (benchmarks/likeness.py measured both).
FRAME_WIDTH, FRAME_HEIGHT, FRAME_ABOVE = 2.2, 2.75, 0.6
#: Crop only when the head-and-shoulders box is at most this share of the photo.
FRAME_MAX_SHARE = 1.0


def head_and_shoulders(face_box: Box, width: int, height: int) -> Box:
    """A portrait crop (4:5) around a face box, shifted (not shrunk) to stay inside the image."""
    x0, y0, x1, _y1 = face_box
    w = x1 - x0
    cw, ch = min(FRAME_WIDTH * w, width), min(FRAME_HEIGHT * w, height)
    left = min(max((x0 + x1) / 2 - cw / 2, 0.0), width - cw)
    top = min(max(y0 - FRAME_ABOVE * w, 0.0), height - ch)
    return (left, top, left + cw, top + ch)


def frame_and_segment(
    whole: capture.Photo, params: PortraitParams
) -> tuple[capture.Photo, segment.Segmentation, Framing]:
    """Faces first: find the sitter on the whole photo, crop, segment the crop, size it for N.

    1. Every face on the whole photo (BlazeFace short and full range,
       :func:`chitrakar.face.find_all_faces`) and the segmenter's person regions; the sitter
       is the person or face with the largest face (``params.person``: K-th from the left,
       :func:`chitrakar.segment.find_sitters`).
    2. ``frame="portrait"``: the head and shoulders around the sitter's face are read again
       from the source at full resolution and segmented on their own (where the selfie model
       works best). If no person region there holds the face, a region grown from the face
       is used instead (:attr:`Framing.region` ``"face"``).
    3. The resolution rule: if the person has fewer than :data:`PIXELS_PER_POINT` pixels per
       point, the region is read again larger (at most :data:`MAX_WORKING_PIXELS`).

    Raises
    ------
    SegmentationError
        When the photo has neither a face nor a person region, or ``params.person`` is not
        one of those found.
    """
    none = params.segmenter == "none"
    found = face.find_all_faces(whole.rgb) if not none or params.frame == "portrait" else []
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
    if params.frame == "portrait" and sitter is not None:
        box = head_and_shoulders(sitter.box, whole.width, whole.height)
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
                max_size=max_size or capture.DEFAULT_MAX_SIZE,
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
) -> Portrait:
    """Stipple, tour, uncross, verify and score with ``params.seed`` (drawn if None).

    ``drawer`` runs the curve stages: :func:`chitrakar.curve.draw_curve` here, or a
    :class:`chitrakar.worker.CurveWorker` that loaded them in a helper process meanwhile.
    ``score=False`` leaves the likeness score to :func:`score_portrait` (the CLI runs it
    while the pictures are written).
    """
    params = params.with_seed()
    params.validate()
    person = None if params.segmenter == "none" else prepared.segmentation.mask
    curve = drawer(prepared.tone.tone, prepared.density, params.curve_params(), on_stage, person)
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
    return score_portrait(portrait, on_stage=on_stage) if score else portrait


def score_portrait(
    portrait: Portrait, *, on_stage: Callable[[str], None] | None = None
) -> Portrait:
    """``portrait`` with its likeness scores: to the tone, and of the face as drawn."""
    from .score import face_likeness, likeness

    timings = dict(portrait.timings_s)
    tone_image, alpha = portrait.tone.tone, portrait.segmentation.alpha
    with timed(timings, "score", on_stage):
        whole = likeness(portrait.curve.vertices, tone_image, alpha)
        face = (
            None
            if portrait.face_box is None
            else likeness(portrait.curve.vertices, tone_image, alpha, box=portrait.face_box)
        )
        drawn = None
        if portrait.landmarks is not None:
            w, h = portrait.photo.width, portrait.photo.height
            drawn = face_likeness(
                portrait.curve.vertices,
                portrait.photo.rgb,
                portrait.landmarks,
                pen_px=portrait.params.pen_px(w, h),
                identity=False,  # dlib's descriptor costs seconds: `chitrakar score` adds it
            )
    return dataclasses.replace(
        portrait, score=whole, face_score=face, likeness=drawn, timings_s=timings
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
