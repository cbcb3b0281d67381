"""The whole photo-to-Jordan-curve pipeline, stage after stage, with timings.

This is what the CLI and the web app call; it reads the photo and, in
:func:`portrait_into_folder`, writes the portrait's files (:mod:`chitrakar.output.export`,
:mod:`chitrakar.output.pictures`). Finding and framing the sitter is
:mod:`chitrakar.person.framing`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import tone
from .curve import draw_curve, stipple
from .curve.records import (
    CurveDrawer,
    CurveParams,
    timed,
)
from .errors import NoFaceError
from .output.portrait import Portrait
from .params import PortraitParams
from .person import face_geometry, framing, segment
from .person.framing import Framing
from .person.importance import face_oval_mask, portrait_darkness, silhouette_darkness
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
    #: The style the density draws (:meth:`PortraitParams.resolved_style`), the darkness it
    #: was made from and the face oval the engraved style's floor holds in
    #: (:func:`restyle_portrait` makes another style's density from them).
    style: str = "open"
    target: np.ndarray | None = None
    floor_mask: np.ndarray | None = None


def prepare_portrait(
    source: str | capture.Photo,
    params: PortraitParams,
    *,
    on_stage: Callable[[str], None] | None = None,
    require_face: bool = False,
) -> Prepared:
    """Load, segment, tone and build the stipple density (deterministic, no seed needed).

    ``require_face`` refuses a photo on which no face is found
    (:func:`chitrakar.person.face.is_face`) with a :class:`~chitrakar.errors.NoFaceError`,
    right after the framing and before the tone: what a booth and the ``portrait`` command
    want, since a cup or a cat is not a portrait.
    """
    params.validate()
    timings: dict[str, float] = {}
    with timed(timings, "load", on_stage):
        whole = (
            source
            if isinstance(source, capture.Photo)
            else capture.load_image(source, max_size=params.max_size)
        )
    with timed(timings, "segment", on_stage):
        sitter = framing.frame_sitter(whole, params)
    photo, seg, marks = sitter.photo, sitter.segmentation, sitter.landmarks
    if require_face and marks is None:
        raise NoFaceError(
            f"no face found on {whole.source}",
            advice="take the photo again, or use {allow_no_face} to draw it anyway",
        )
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
    features = None
    # the sitter's landmarks (found by the framing, on the framed photo): for the importance
    # map, the feature emphasis and the likeness score
    with timed(timings, "features", on_stage):
        if marks is not None and params.importance == "none" and params.features > 0:
            # more points around eyes, brows, nose and lips: they stay crisp
            features = face_geometry.feature_mask(dark.shape, marks) * (seg.alpha > 0)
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
    floor_mask = None
    if marks is not None:  # the face oval, where the engraved style keeps a floor of line
        floor_mask = face_oval_mask(dark.shape, marks) & (seg.alpha > 0)
    style = params.resolved_style()
    outline = _outlined_region(seg, sitter.framing)
    density, ink = _tone_map(dark, params, style, photo, marks, floor_mask, outline)
    face_box = None if sitter.face is None else sitter.face.box
    return Prepared(
        photo,
        seg,
        toned,
        density,
        timings,
        face_box,
        features,
        marks,
        ink,
        sitter.framing,
        style=style,
        target=dark,
        floor_mask=floor_mask,
    )


def _tone_map(
    dark: np.ndarray,
    params: PortraitParams,
    style: str,
    photo: capture.Photo,
    landmarks: np.ndarray | None,
    floor_mask: np.ndarray | None,
    person: np.ndarray | None,
) -> tuple[np.ndarray, float | None]:
    """The stipple density and ink scale that draw ``dark`` in ``style``: engraved adds
    ``1 / (skin_spacing face widths)`` to the density's square root in the face oval, then
    solves the ink scale again (:func:`chitrakar.curve.stipple.line_density`); outlined draws
    the ``person``'s outline against the blank background into ``dark`` first
    (:func:`chitrakar.person.importance.silhouette_darkness`)."""
    pen = params.pen_px(photo.width, photo.height)
    if style == "outlined" and person is not None:
        outline = silhouette_darkness(person, landmarks, pen, body=params.body)
        dark = np.maximum(dark, outline)
    if params.tone_map != "line":
        return dark, None
    floor = 0.0
    if style == "engraved" and landmarks is not None:
        floor = 1.0 / (params.skin_spacing * max(face_geometry.face_width(landmarks), 1.0))
    return stipple.line_density(
        dark, params.points, pen, stippler=params.stippler, floor=floor, floor_mask=floor_mask
    )


def _outlined_region(seg: segment.Segmentation, framed: Framing | None) -> np.ndarray | None:
    """The person's alpha whose outline the ``outlined`` style draws: the segmenter's region
    only (None for the whole photo, or a head and shoulders grown from the face when the
    segmenter saw no one: its outline is a guess, not the person's)."""
    if framed is not None and framed.region != "model":
        return None
    return seg.alpha


def restyle_portrait(prepared: Prepared, params: PortraitParams) -> Prepared:
    """``prepared`` with the density of ``params``' style (itself when it has it already):
    the variants of one photo share the framing and tone, not the looks."""
    style = params.resolved_style()
    if style == prepared.style or prepared.target is None:
        return prepared
    density, ink = _tone_map(
        prepared.target,
        params,
        style,
        prepared.photo,
        prepared.landmarks,
        prepared.floor_mask,
        _outlined_region(prepared.segmentation, prepared.framing),
    )
    return dataclasses.replace(prepared, density=density, ink=ink, style=style)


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
    params = params.with_seed().with_style()
    params.validate()
    prepared = restyle_portrait(prepared, params)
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

    ``identity`` also measures dlib's identity distance when dlib imports
    (about 0.1 s a drawing once the photo's face is known, 0.8 s the first time),
    and then it ranks the drawing (:attr:`chitrakar.output.score.FaceLikeness.value`):
    every command's drawing asks for it (:func:`portrait_into_folder`), so that a curve
    has the likeness ``chitrakar score`` finds again; :func:`make_portrait` does not.
    """
    from .output.score import face_likeness, tone_ssim
    from .output.skin import skin_measures

    timings = dict(portrait.timings_s)
    tone_image, alpha = portrait.tone.tone, portrait.segmentation.alpha
    with timed(timings, "score", on_stage):
        whole = tone_ssim(portrait.curve.vertices, tone_image, alpha)
        face = (
            None
            if portrait.face_box is None
            else tone_ssim(portrait.curve.vertices, tone_image, alpha, box=portrait.face_box)
        )
        drawn = skin = None
        if portrait.landmarks is not None:
            skin = skin_measures(
                np.asarray(portrait.curve.vertices), portrait.landmarks, portrait.photo.rgb.shape
            )
            w, h = portrait.photo.width, portrait.photo.height
            drawn = face_likeness(
                portrait.curve.vertices,
                portrait.photo.rgb,
                portrait.landmarks,
                pen_px=portrait.params.pen_px(w, h),
                identity=identity,
            )
    return dataclasses.replace(
        portrait,
        tone_ssim=whole,
        face_ssim=face,
        face_likeness=drawn,
        skin=skin,
        timings_s=timings,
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
        A photo path, ``sample:NAME``, or an already loaded :class:`~chitrakar.photo.capture.Photo`.
    params : PortraitParams, optional
        Defaults to ``PortraitParams()``; a missing seed is drawn and recorded.
    on_stage : callable, optional
        Called with each stage name as it starts (for progress displays).
    drawer : callable, optional
        Where the curve stages run (see :func:`finish_portrait`).
    score : bool
        Score the likeness (else see :func:`score_portrait`): by FaceMesh's landmarks, the
        quick score; the commands' drawings are scored by dlib's identity distance as well
        (:func:`portrait_into_folder`, or :func:`score_portrait` with ``identity``).

    Returns
    -------
    Portrait
    """
    params = (params or PortraitParams()).with_seed()
    prepared = prepare_portrait(source, params, on_stage=on_stage)
    return finish_portrait(prepared, params, on_stage=on_stage, drawer=drawer, score=score)


def portrait_into_folder(
    prepared: Prepared,
    params: PortraitParams,
    folder: Path,
    *,
    command: Callable[[Portrait], list[str]],
    stages: bool = True,
    drawer: CurveDrawer = draw_curve,
    on_stage: Callable[[str], None] | None = None,
    identity: bool | None = None,
    draw_time: dict[str, object] | None = None,
) -> tuple[Portrait, list[Path]]:
    """Finish ``prepared`` with ``params`` and write the portrait into ``folder``.

    The one "portrait into a folder" of ``chitrakar portrait``, of each variant and of each
    photo of a batch: the curve stages (:func:`finish_portrait`), then the pictures
    (:func:`chitrakar.output.pictures.write_pictures`) written while the likeness is scored
    (:func:`score_portrait`, ``identity`` as there; None: dlib's identity distance wherever
    it can be used, :func:`chitrakar.output.score.resolve_identity`, as ``score`` and the
    variants measure it), then ``curve.json`` with the scores and ``command(portrait)`` as
    its replay command; ``on_stage`` hears ``"write"`` before it. ``draw_time`` is recorded
    with it (:attr:`chitrakar.output.portrait.Portrait.draw_time`).

    Returns
    -------
    (Portrait, list of Path)
        The scored portrait, and the files written: ``curve.json`` first, then the pictures.
    """
    from concurrent.futures import ThreadPoolExecutor

    from .output.export import write_curve_json
    from .output.pictures import write_pictures
    from .output.score import prepare_identity, resolve_identity

    identity = resolve_identity(identity)
    with ThreadPoolExecutor(max_workers=1) as ahead:
        # dlib's models and the photo's face, most of the identity score's time (0.7 of 0.9 s
        # on the demo photo), are found while the curve is drawn (dlib lets go of the GIL);
        # a failure there is left to the score to meet and report, as without the head start
        if identity and prepared.landmarks is not None:
            ahead.submit(prepare_identity, prepared.photo.rgb, prepared.landmarks)
        portrait = finish_portrait(prepared, params, on_stage=on_stage, drawer=drawer, score=False)
    portrait = dataclasses.replace(portrait, draw_time=draw_time)
    replay = command(portrait)
    # the pictures do not show the score: write them while it is computed
    with ThreadPoolExecutor(max_workers=1) as pool:
        pictures = pool.submit(write_pictures, portrait, folder, stages=stages)
        try:
            portrait = score_portrait(portrait, on_stage=on_stage, identity=identity)
        finally:
            pictures.exception()  # wait for the pictures, also after a failure
    if on_stage is not None:
        on_stage("write")
    return portrait, [write_curve_json(portrait, folder, replay), *pictures.result()]
