"""What a portrait run produced: the record every writer and preview reads."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import tone
from ..curve.records import Curve
from ..params import PortraitParams
from ..person import segment
from ..photo import capture
from .score import FaceLikeness, ToneSSIM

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
        :func:`chitrakar.person.face.head_and_shoulders_mask`) or ``"whole"``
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
    #: The whole drawing's tone likeness (:func:`chitrakar.output.score.tone_ssim`).
    tone_ssim: ToneSSIM | None = None
    #: The same inside the face box only.
    face_ssim: ToneSSIM | None = None
    face_box: tuple[float, float, float, float] | None = None
    timings_s: dict[str, float] = field(default_factory=dict)
    #: The sitter's FaceMesh landmarks on the working photo (None: no face found).
    landmarks: np.ndarray | None = None
    #: The face as drawn (:func:`chitrakar.output.score.face_likeness`): what "most alike"
    #: ranks by.
    face_likeness: FaceLikeness | None = None
    #: Drawn coverage per unit of target darkness
    #: (see :func:`chitrakar.curve.stipple.line_density`).
    ink: float | None = None
    framing: Framing | None = None

    @property
    def seed(self) -> int:
        assert self.params.seed is not None
        return self.params.seed
