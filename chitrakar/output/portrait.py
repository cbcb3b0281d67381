"""What a portrait run produced: the record every writer and preview reads."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import tone
from ..curve.records import Curve
from ..params import PortraitParams
from ..person import segment
from ..person.framing import Framing
from ..photo import capture
from .score import FaceLikeness, ToneSSIM
from .skin import SkinMeasures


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
    #: How the line covers the face's skin (:func:`chitrakar.output.skin.skin_measures`).
    skin: SkinMeasures | None = None
    #: Drawn coverage per unit of target darkness
    #: (see :func:`chitrakar.curve.stipple.line_density`).
    ink: float | None = None
    framing: Framing | None = None
    #: The asked drawing time and the points chosen for it
    #: (:meth:`chitrakar.drawtime.SizedDrawing.as_dict`; None: the points were given).
    draw_time: dict[str, object] | None = None

    @property
    def seed(self) -> int:
        assert self.params.seed is not None
        return self.params.seed
