"""Where a likeness lives: the target darkness a portrait's line is drawn to.

The tone image says how dark each pixel of the person is; a line with a fixed point budget
cannot draw all of it at once, and a viewer (or a face recogniser) needs the face far more
than the jacket. :func:`portrait_darkness` turns tone into the darkness the drawing aims for:

* **head** (the FaceMesh face oval, grown to take in the hair outline, ears and jaw line):
  its darkness as it is (fading sooner below the chin, :data:`CHIN_FADE`), with the face's own
  tones stretched to the full range (the 2nd to
  98th percentile inside the oval become 0 and 1, gain at most :data:`MAX_FACE_GAIN`) and
  raised to :data:`FACE_GAMMA`, so the eyes, brows, glasses and mouth stand out from the skin;
* **large dark areas** (hair, a hat): capped at :data:`DARK_CAP`, so they keep their outline
  but do not take the budget from the face;
* **features** (eyes, brows, nose and lips from
  :func:`chitrakar.person.face_geometry.feature_mask`): their darkness raised up to
  ``1 + features`` times (``features`` 0.75 by default), so that they stay crisp; and the
  outlines of the eyes and lips (the FaceMesh contours, lids and the line between the lips)
  drawn into it as strokes one pen width wide at full darkness (:data:`CONTOURS`), so that
  the stipples line up along them and the tour draws them as lines;
* **beyond the face** (hair, ears, neck, and the body's weight with them): the darkness times
  :data:`BEYOND_FACE`, reached within :data:`BEYOND_RAMP` of the oval, features excepted, so
  that a large head of hair keeps its outline and tone but not most of the points;
* **body** (the rest of the person: clothes, shoulders): darkness times ``body``, fading
  smoothly from the head, so a dark jacket is drawn as a light grey and does not eat the
  points.

With no face found, the darkness is the tone's, everywhere. The result goes to
:func:`chitrakar.curve.stipple.line_density`, which chooses the stipple density that inks it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..errors import ParameterError
from ..params import DEFAULT_BODY, DEFAULT_FEATURES, DEFAULT_OUTLINES

if TYPE_CHECKING:  # numpy and scipy load when a map is made
    import numpy as np

#: The head reaches this many face widths beyond the oval at full weight (hair, ears, jaw)...
HEAD_GROW = 0.30
#: ... and fades to the body's weight over this many more.
HEAD_FADE = 0.35
#: Below the chin the head weight fades over this many face widths (None: no chin fade): the
#: neck's wrinkles and shadow were drawn as the darkest patch of many portraits.
CHIN_FADE: float | None = 0.35
#: The face's tones between these percentiles (inside the oval) are stretched to 0..1 ...
FACE_PERCENTILES = (2.0, 98.0)
#: ... by at most this gain.
MAX_FACE_GAIN = 2.5
#: The stretched face darkness is raised to this power: skin lighter, eyes and brows kept, so
#: the points go to the features (it matters most at few points: docs/decisions.md).
FACE_GAMMA = 3.0
#: Large dark areas (hair, a hat, a dark collar) are drawn no darker than this (features excepted).
DARK_CAP = 0.6
#: Beyond the face oval (hair, ears, neck; the body too, on top of its weight) the darkness is
#: drawn at this share, features excepted: their points go to the face (the hair had taken up
#: to 3/4 of them; docs/decisions.md) ...
BEYOND_FACE = 0.6
#: ... reached this many face widths out from the oval.
BEYOND_RAMP = 0.05
#: Feature outlines drawn as strokes into the darkness (when ``features`` > 0 and the pen's
#: width is known): names from :data:`chitrakar.person.face_geometry.FEATURES`, each of
#: its FaceMesh outline loops a closed stroke. The eyes and lips only: the eyes alone, or the
#: brows and nose too, were worse (docs/decisions.md).
CONTOURS = ("right_eye", "left_eye", "lips")
#: Darkness of the outline strokes ... (``--outlines``, :data:`chitrakar.params.DEFAULT_OUTLINES`)
CONTOUR_DARKNESS = DEFAULT_OUTLINES
#: ... and their width, in pen widths.
CONTOUR_WIDTH = 1.0
#: The strokes are drawn this many times finer, then averaged (anti-aliasing).
_CONTOUR_SUPERSAMPLE = 4
#: The ``outlined`` style's stroke along the person's outline (:func:`silhouette_darkness`):
#: its width in pen widths ...
SILHOUETTE_WIDTH = 1.0
#: ... traced on the person's mask blurred by this many pixels.
SILHOUETTE_SMOOTH = 1.0


def contour_strokes(
    shape: tuple[int, ...],
    landmarks: np.ndarray,
    width_px: float,
    *,
    darkness: float | None = None,
    features: tuple[str, ...] | None = None,
) -> np.ndarray:
    """(H, W) float64: the features' FaceMesh outlines as anti-aliased closed strokes.

    Each outline loop (the eyes' lid line, the lips' outer and inner edges) is drawn
    ``width_px`` wide with value ``darkness`` (default :data:`CONTOUR_DARKNESS`), 0 elsewhere;
    ``features`` defaults to :data:`CONTOURS`.

    Examples
    --------
    >>> import numpy as np
    >>> marks = np.zeros((468, 2)); marks[:, 0] = np.linspace(10, 40, 468); marks[:, 1] = 20
    >>> strokes = contour_strokes((50, 60), marks, 2.0)
    >>> bool(strokes[20, 25] > 0.9), float(strokes[5, 5])
    (True, 0.0)
    """
    import numpy as np
    from PIL import Image, ImageDraw

    from .face_geometry import _OUTLINES

    darkness = CONTOUR_DARKNESS if darkness is None else float(darkness)
    features = CONTOURS if features is None else tuple(features)
    height, width = int(shape[0]), int(shape[1])
    out = np.zeros((height, width))
    xy = np.asarray(landmarks, np.float64)[:, :2]
    loops = [xy[list(loop)] for name in features for loop in _OUTLINES[name]]
    if not loops or width_px <= 0 or darkness <= 0:
        return out
    k = _CONTOUR_SUPERSAMPLE
    every = np.concatenate(loops)
    reach = width_px + 2.0  # a window around the outlines, not the whole image
    x0 = int(np.clip(np.floor(every[:, 0].min() - reach), 0, width))
    y0 = int(np.clip(np.floor(every[:, 1].min() - reach), 0, height))
    x1 = int(np.clip(np.ceil(every[:, 0].max() + reach), 0, width))
    y1 = int(np.clip(np.ceil(every[:, 1].max() + reach), 0, height))
    if x1 <= x0 or y1 <= y0:
        return out
    canvas = Image.new("F", ((x1 - x0) * k, (y1 - y0) * k), 0.0)
    draw = ImageDraw.Draw(canvas)
    line = max(1, round(width_px * k))
    for loop in loops:
        pts = (np.vstack([loop, loop[:1]]) - (x0, y0)) * k
        draw.line(pts.ravel().tolist(), fill=float(darkness), width=line, joint="curve")
    fine = np.asarray(canvas, np.float64)
    out[y0:y1, x0:x1] = fine.reshape(y1 - y0, k, x1 - x0, k).mean(axis=(1, 3))
    return out


def silhouette_darkness(
    person: np.ndarray,
    landmarks: np.ndarray | None,
    width_px: float,
    *,
    body: float = DEFAULT_BODY,
) -> np.ndarray:
    """(H, W) float64 in [0, 1]: the person's outline where it meets the blank background, as
    a stroke ``width_px`` wide just inside the person, for the ``outlined`` style.

    Light skin against the paper has no edge to draw: with the background gone, a cheek or a
    jaw in light fades into the white and the face loses its shape, which a draughtsman would
    close with a line. The stroke is anti-aliased by its distance from the outline (traced on
    the mask blurred by :data:`SILHOUETTE_SMOOTH` px, the segmenter's edge being ragged at the
    pixel scale) and weighted as the portrait's darkness is: full on the head, ``body`` far
    from it (:func:`head_weight`; no face: full everywhere). The image's own border is not an
    outline: a person cut off by the frame is not outlined there.

    Parameters
    ----------
    person : (H, W) float or bool ndarray
        The person's mask or feathered alpha (:class:`~chitrakar.person.segment.Segmentation`).
    landmarks : (468, 2) float ndarray or None
        The sitter's FaceMesh landmarks, for the head's weight.
    width_px : float
        The stroke's width, pixels (one pen width: :data:`SILHOUETTE_WIDTH`).
    body : float
        Weight of the outline far from the head, in [0, 1].

    Examples
    --------
    >>> import numpy as np
    >>> person = np.zeros((40, 40)); person[10:30, 10:30] = 1.0
    >>> stroke = silhouette_darkness(person, None, 2.0)
    >>> float(stroke[20, 10]), float(stroke[20, 20]), float(stroke[5, 5])
    (1.0, 0.0, 0.0)
    """
    import numpy as np
    from scipy import ndimage

    if not (np.isfinite(body) and 0.0 <= body <= 1.0):
        raise ParameterError(f"body weight must be in [0, 1], got {body}")
    alpha = np.asarray(person, np.float64)
    mask = ndimage.gaussian_filter(alpha, SILHOUETTE_SMOOTH) > 0.5
    out = np.zeros(alpha.shape)
    if width_px <= 0 or not mask.any() or mask.all():
        return out
    # the distance to the background only: the image's border counts as inside; a pixel whose
    # centre is d from the nearest background centre lies d - 1/2 inside the outline
    inside = ndimage.distance_transform_edt(np.pad(mask, 1, mode="edge"))[1:-1, 1:-1]
    out = np.clip(SILHOUETTE_WIDTH * width_px + 1.0 - inside, 0.0, 1.0) * mask
    if landmarks is not None:
        out *= body + (1.0 - body) * head_weight(out.shape, landmarks)
    return out


def face_oval_mask(shape: tuple[int, ...], landmarks: np.ndarray) -> np.ndarray:
    """Boolean (H, W) mask of the pixels inside FaceMesh's face oval."""
    import numpy as np
    from skimage.draw import polygon

    from .face_geometry import FACE_OVAL

    xy = np.asarray(landmarks, np.float64)[list(FACE_OVAL), :2]
    mask = np.zeros(shape[:2], bool)
    rows, cols = polygon(xy[:, 1] - 0.5, xy[:, 0] - 0.5, mask.shape)  # centres at + 0.5
    mask[rows, cols] = True
    return mask


def head_weight(shape: tuple[int, ...], landmarks: np.ndarray) -> np.ndarray:
    """(H, W) weight in [0, 1]: 1 on the head (the grown face oval), 0 far from it."""
    import numpy as np
    from scipy import ndimage

    oval = face_oval_mask(shape, landmarks)
    if not oval.any():
        return np.zeros(shape[:2])
    return _head_weight(shape, landmarks, ndimage.distance_transform_edt(~oval))


def _head_weight(shape: tuple[int, ...], landmarks: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """:func:`head_weight` from each pixel's ``distance`` to the face oval (px)."""
    import numpy as np

    from .face_geometry import FACE_OVAL

    xy = np.asarray(landmarks, np.float64)[list(FACE_OVAL), :2]
    width = float(np.ptp(xy[:, 0])) or 1.0
    t = np.clip((distance - HEAD_GROW * width) / (HEAD_FADE * width), 0.0, 1.0)
    weight = 1.0 - t * t * (3.0 - 2.0 * t)
    if CHIN_FADE is not None:  # below the chin the head ends sooner: the neck is not the face
        chin = float(np.asarray(landmarks)[152, 1])
        rows = np.arange(shape[0], dtype=np.float64)[:, None] + 0.5
        u = np.clip((rows - chin) / (CHIN_FADE * width), 0.0, 1.0)
        weight = np.minimum(weight, 1.0 - u * u * (3.0 - 2.0 * u))
    return weight


def portrait_darkness(
    darkness: np.ndarray,
    landmarks: np.ndarray | None = None,
    *,
    body: float = DEFAULT_BODY,
    features: float = DEFAULT_FEATURES,
    stretch: bool = True,
    face_gamma: float = FACE_GAMMA,
    cap: float = DARK_CAP,
    pen_px: float | None = None,
    outlines: float = CONTOUR_DARKNESS,
    beyond: float = BEYOND_FACE,
) -> np.ndarray:
    """The darkness the line should draw: face-aware (see the module docstring).

    Parameters
    ----------
    darkness : (H, W) float ndarray in [0, 1]
        The tone's darkness inside the person (:func:`chitrakar.curve.stipple.darkness`), 0 outside.
    landmarks : (468, 2) float ndarray, optional
        FaceMesh landmarks of the sitter; None draws the tone as it is.
    body : float
        Weight of the darkness away from the head, in [0, 1] (1: no compression).
    features : float
        How much eyes, brows, nose and lips are darkened, >= 0.
    stretch : bool
        Stretch the face's tones to the full range.
    face_gamma : float
        Power applied to the stretched face darkness (> 1: lighter skin).
    cap : float
        Largest darkness drawn outside the features, in (0, 1].
    pen_px : float, optional
        The pen's width in pixels: the eyes' and lips' outlines are drawn as strokes this
        wide (:data:`CONTOURS`, :func:`contour_strokes`) when ``features`` > 0; None: not drawn.
    outlines : float
        The outline strokes' darkness, in [0, 1] (0: no strokes).
    beyond : float
        Weight of the darkness beyond the face oval (hair, ears, neck), features excepted,
        in [0, 1] (1: as the head).

    Returns
    -------
    (H, W) float64 ndarray in [0, 1]

    Examples
    --------
    >>> import numpy as np
    >>> dark = np.full((50, 50), 0.75)
    >>> bool(np.allclose(portrait_darkness(dark), 0.75))   # no face: the darkness as it is
    True
    """
    import numpy as np
    from scipy import ndimage

    if not (np.isfinite(body) and 0.0 <= body <= 1.0):
        raise ParameterError(f"body weight must be in [0, 1], got {body}")
    if not (np.isfinite(features) and features >= 0.0):
        raise ParameterError(f"feature weight must be >= 0, got {features}")
    if not (np.isfinite(beyond) and 0.0 <= beyond <= 1.0):
        raise ParameterError(f"weight beyond the face must be in [0, 1], got {beyond}")
    dark = np.clip(np.asarray(darkness, np.float64), 0.0, 1.0)
    inside = dark > 0
    if landmarks is None:
        return dark
    oval = face_oval_mask(dark.shape, landmarks)
    # each pixel's distance to the oval, once: the head's weight and the ramp beyond the face
    distance = ndimage.distance_transform_edt(~oval)
    head = _head_weight(dark.shape, landmarks, distance) if oval.any() else np.zeros(dark.shape)
    if stretch and oval.sum() > 16:
        lo, hi = np.percentile(dark[oval], FACE_PERCENTILES)
        gain = min(MAX_FACE_GAIN, 1.0 / max(float(hi - lo), 1e-6))
        lo = min(float(lo), max(0.0, float(hi) - 1.0 / gain))
        stretched = np.clip((dark - lo) * gain, 0.0, 1.0) ** face_gamma
        # the stretch holds on the face and fades out at its edge
        inner = np.clip(ndimage.gaussian_filter(oval.astype(np.float64), 2.0), 0.0, 1.0)
        dark = inner * stretched + (1.0 - inner) * dark
    mask = np.zeros_like(dark)
    if features > 0:
        from .face_geometry import feature_mask

        mask = feature_mask(dark.shape, landmarks)
        dark = np.clip(dark * (1.0 + features * mask), 0.0, 1.0)
    if cap < 1.0:  # large dark areas (hair, a hat) are drawn no darker than cap, features excepted
        keep = mask if features > 0 else 0.0
        dark = np.minimum(dark, cap + (1.0 - cap) * keep)
    weight = body + (1.0 - body) * head
    if beyond < 1.0:  # hair, ears and neck lighter, the features kept
        from .face_geometry import face_width

        width = max(face_width(landmarks), 1.0)
        out = np.clip(distance / (BEYOND_RAMP * width), 0.0, 1.0)
        weight = weight * np.maximum(1.0 - (1.0 - beyond) * out, mask)
    dark = dark * weight
    if features > 0 and pen_px is not None and CONTOURS and outlines > 0:
        width = CONTOUR_WIDTH * float(pen_px)
        strokes = contour_strokes(dark.shape, landmarks, width, darkness=outlines)
        dark = np.maximum(dark, strokes)
    return dark * inside  # nothing where the person is not
