"""A measure of likeness: how well the drawn line reproduces the tone it was made from.

The curve is rendered as a 1-pixel line at the working resolution and both it and the target
darkness (``1 - tone`` inside the person) are blurred with the same Gaussian, the way an eye
sees a line drawing from a distance. The blur scale is stated with every score:
``sigma = 1 %`` of the image's long side (6 px on a 600 px image). Inside the person's
bounding box, the rendering's ink is scaled to the target's (least squares: more points only
mean more ink), then compared by SSIM (structural similarity, scikit-image's default 7 x 7
window) and by Pearson correlation. Higher is better; 1 is a perfect match.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage

#: Gaussian blur of the comparison, as a fraction of the image's long side.
BLUR_FRACTION = 0.01


@dataclass(frozen=True)
class ToneSSIM:
    """The blurred line against the blurred tone: SSIM, correlation and the blur used."""

    ssim: float
    correlation: float
    sigma_px: float

    def as_dict(self) -> dict[str, float | None]:
        # None where a number is undefined (a flat picture has no correlation): JSON has no NaN
        return {
            "ssim": _rounded(self.ssim, 4),
            "correlation": _rounded(self.correlation, 4),
            "sigma_px": round(self.sigma_px, 2),
        }


def _rounded(value: float, digits: int) -> float | None:
    return round(value, digits) if np.isfinite(value) else None


def line_darkness(vertices: np.ndarray, width: int, height: int) -> np.ndarray:
    """Ink coverage in [0, 1] of the closed curve drawn 1 px wide (anti-aliased), float32:
    the refinement's own measure of the line (:func:`chitrakar.curve.refine.line_ink`)."""
    from ..curve.refine import line_ink

    return line_ink(vertices, width, height).astype(np.float32)


def tone_ssim(
    vertices: np.ndarray,
    tone: np.ndarray,
    alpha: np.ndarray | None = None,
    *,
    sigma_px: float | None = None,
    box: tuple[float, float, float, float] | None = None,
) -> ToneSSIM:
    """Score a curve against its tone image (see the module docstring).

    ``box`` (x0, y0, x1, y1 pixels) scores only that region, e.g. the face.
    """
    from skimage.metrics import structural_similarity

    height, width = tone.shape
    sigma = sigma_px if sigma_px is not None else BLUR_FRACTION * max(height, width)
    # float32 halves the work of the filters and SSIM; scores change by < 1e-5
    target = np.clip(1.0 - tone, 0.0, 1.0).astype(np.float32)
    if alpha is not None:
        target = target * alpha.astype(np.float32)
    drawn = ndimage.gaussian_filter(line_darkness(vertices, width, height), sigma)
    target = ndimage.gaussian_filter(target, sigma)
    region = alpha > 0 if alpha is not None else np.ones_like(tone, bool)
    if box is not None:
        x0, y0, x1, y1 = (round(v) for v in box)
        limit = np.zeros_like(region)
        limit[max(0, y0) : max(0, y1), max(0, x0) : max(0, x1)] = True
        region = region & limit
    rows, cols = np.nonzero(region)
    if len(rows) < 49:  # smaller than one SSIM window
        return ToneSSIM(ssim=float("nan"), correlation=float("nan"), sigma_px=sigma)
    window = (slice(rows.min(), rows.max() + 1), slice(cols.min(), cols.max() + 1))
    d, t = drawn[window], target[window]
    scale = float((d * t).sum() / max((d * d).sum(), 1e-12))
    d = np.clip(d * scale, 0.0, 1.0)
    ssim = float(structural_similarity(d, t, data_range=1.0))
    inside = region[window]
    a, b = d[inside], t[inside]
    # Pearson's r is undefined where either side is flat (a blank photo, an empty drawing);
    # a spread of rounding noise is flat too (numpy would warn of a 0 / 0)
    corr = float("nan")
    if a.size > 2 and float(a.std()) > 1e-9 and float(b.std()) > 1e-9:
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = float(np.corrcoef(a, b)[0, 1])
    return ToneSSIM(ssim=ssim, correlation=corr, sigma_px=sigma)


#: The face comparison is made with the face this wide (px): FaceMesh's own input is 192 px.
FACE_SIDE = 256
#: Landmark error at which :attr:`FaceLikeness.value` halves (in inter-ocular distances).
LANDMARK_HALF = 0.08
#: dlib's identity distance at which :attr:`FaceLikeness.value` halves: its own threshold for
#: "the same person" (a value above 0.5: the recogniser takes the drawing for the sitter).
IDENTITY_HALF = 0.6


#: What a face likeness number follows (:attr:`FaceLikeness.ranked_by`), in a few words and
#: in a sentence: the CLI's summary, the contact sheet and the Studio say it the same way.
RANKED_BY: dict[str, tuple[str, str]] = {
    "identity": (
        "dlib's identity distance",
        "how alike a face recogniser (dlib) finds the drawing and the photo "
        "(above 0.5: the same person)",
    ),
    "landmarks": (
        "FaceMesh's landmarks",
        "how well the face's landmarks are found again on the drawing (1: in place)",
    ),
    # no face found: :func:`chitrakar.output.variants_file.variant_likeness` falls back to the
    # tone's SSIM
    "tone": (
        "the tone's SSIM",
        "no face was found, so how closely the drawing's blurred tone follows the photo's "
        "(1: the same)",
    ),
}


def likeness_meaning(ranked_by: Any) -> str | None:
    """The sentence :data:`RANKED_BY` has for what the likeness numbers of a set of drawings
    follow (``ranked_by`` one name, or an iterable of them); None when they follow different
    things or none is known.

    >>> likeness_meaning(["landmarks", "landmarks"])
    "how well the face's landmarks are found again on the drawing (1: in place)"
    >>> likeness_meaning(["landmarks", "identity"]) is None
    True
    """
    names = {ranked_by} if isinstance(ranked_by, str) or ranked_by is None else set(ranked_by)
    if len(names) != 1:
        return None
    entry = RANKED_BY.get(str(next(iter(names))))
    return None if entry is None else entry[1]


@dataclass(frozen=True)
class FaceLikeness:
    """How well the face survives as drawn: the line at the pen's width, seen whole.

    Attributes
    ----------
    landmark_error : float
        FaceMesh run on the drawing: mean distance of its 468 landmarks from the photo's, in
        inter-ocular distances (0.05: features in place; > 0.15: the face is not found again).
    presence : float
        FaceMesh's own face-presence score on the drawing, in [0, 1].
    identity : float or None
        dlib's ResNet face-descriptor distance between the drawing and the photo (< 0.6: the
        same person); None where dlib cannot be imported (:func:`identity_available`).
    pen_px : float
        The pen's width the drawing was rendered with (working-image pixels).
    """

    landmark_error: float
    presence: float
    identity: float | None
    pen_px: float

    @property
    def value(self) -> float:
        """One number to rank drawings of one photo by, in (0, 1] (higher: more alike).

        With dlib's identity distance (a default dependency; :func:`face_likeness` with
        ``identity``) it is the recogniser's own verdict: it halves for every
        :data:`IDENTITY_HALF`. Without it, the landmark error: it halves for every
        :data:`LANDMARK_HALF`. Across photos and mappings the landmark error followed dlib's
        distance, but not among the seeds of one photo, so where the recogniser is installed
        it ranks. An SSIM of the blurred face followed neither: a blurred-tone score cannot see
        a face (the measurements: docs/decisions.md).
        """
        if self.identity is not None:
            return float(0.5 ** (max(self.identity, 0.0) / IDENTITY_HALF))
        return float(0.5 ** (self.landmark_error / LANDMARK_HALF))

    @property
    def ranked_by(self) -> str:
        """What :attr:`value` follows: ``"identity"`` (dlib) or ``"landmarks"`` (FaceMesh)."""
        return "landmarks" if self.identity is None else "identity"

    def as_dict(self) -> dict[str, float | bool | str | None]:
        return {
            "value": round(self.value, 4),
            "landmark_error": round(self.landmark_error, 4),
            "presence": round(self.presence, 4),
            "identity": None if self.identity is None else round(self.identity, 4),
            "ranked_by": self.ranked_by,
            "pen_px": round(self.pen_px, 3),
        }


def face_likeness(
    vertices: np.ndarray,
    photo_rgb: np.ndarray,
    landmarks: np.ndarray,
    *,
    pen_px: float,
    identity: bool = True,
    faces: list[Any] | None = None,
) -> FaceLikeness:
    """Score a curve's face against the photo's, as the pen draws it.

    Parameters
    ----------
    vertices : (N, 2) float ndarray
        The curve, in the photo's pixels.
    photo_rgb : (H, W, 3) float ndarray in [0, 1]
        The (working) photo the curve was made from.
    landmarks : (468, 2) float ndarray
        The sitter's FaceMesh landmarks on the photo.
    pen_px : float
        The pen's width in the photo's pixels.
    identity : bool
        Also compute dlib's identity distance when dlib imports.
    faces : list of chitrakar.person.face.Face, optional
        BlazeFace's detections on ``photo_rgb``, when the caller has them (else found here).

    Returns
    -------
    FaceLikeness
    """
    from ..person import face, face_geometry
    from .render import render_drawing

    height, width = photo_rgb.shape[:2]
    xy = np.asarray(landmarks, np.float64)[:, :2]
    k = _face_scale(xy)
    drawn = render_drawing(vertices, width, height, pen_px=pen_px, scale=k)
    drawing_rgb = np.repeat((np.asarray(drawn, np.float64) / 255.0)[..., None], 3, axis=2)
    marks = xy * k
    eyes = face_geometry.eye_distance(marks)
    # FaceMesh on the drawing, started (as MediaPipe starts it) from the face BlazeFace finds
    # on the photo: a crop made from the photo's own landmarks would align the drawing so well
    # that FaceMesh returns an average face on any texture (measured: docs/decisions.md)
    found = face.detect_faces(photo_rgb) if faces is None else faces
    if not found:
        return FaceLikeness(10.0, 0.0, None, pen_px)
    nearest = min(found, key=lambda f: float(np.linalg.norm(np.subtract(f.center, xy.mean(0)))))
    seed = dataclasses.replace(
        nearest,
        box=(nearest.box[0] * k, nearest.box[1] * k, nearest.box[2] * k, nearest.box[3] * k),
        keypoints=nearest.keypoints * k,
    )
    again = face._shared_landmarker().run(drawing_rgb, seed)
    error = float(np.linalg.norm(again.points[:, :2] - marks, axis=1).mean() / max(eyes, 1e-9))
    distance = _identity(drawing_rgb, _scaled(photo_rgb, k)) if identity else None
    return FaceLikeness(min(error, 10.0), float(again.presence), distance, pen_px)


def _face_scale(xy: np.ndarray) -> float:
    """The scale a face is scored at: FACE_SIDE px wide (a small working image is upscaled;
    the pen keeps its width relative to the drawing)."""
    return max(1.0, FACE_SIDE / max(float(xy[:, 0].max() - xy[:, 0].min()), 1.0))


def prepare_identity(photo_rgb: np.ndarray, landmarks: np.ndarray) -> bool:
    """Find dlib's face on the photo as :func:`face_likeness` will score it, ahead of the
    drawings: kept (for the last photo) in this process and in any process forked after it,
    so that variant workers do not each load dlib and find the face again. Returns whether
    a face was found (False also without dlib)."""
    if not identity_available():
        return False
    k = _face_scale(np.asarray(landmarks, np.float64)[:, :2])
    return _photo_face(_scaled(photo_rgb, k)) is not None


def _scaled(photo_rgb: np.ndarray, k: float) -> np.ndarray:
    """The photo at the drawing's scoring scale ``k`` (:func:`_face_scale`), as dlib sees it."""
    height, width = photo_rgb.shape[:2]
    return _resize(photo_rgb, round(height * k), round(width * k))


def photo_face_likeness(
    vertices: np.ndarray, photo_rgb: np.ndarray, *, pen_px: float, identity: bool = True
) -> FaceLikeness | None:
    """:func:`face_likeness` with the sitter's landmarks found on ``photo_rgb``; None if no face."""
    from ..person import face

    found = face.detect_faces(photo_rgb)
    marks = face.face_landmarks(photo_rgb, found[0]) if found else None
    if marks is None:
        return None
    return face_likeness(vertices, photo_rgb, marks, pen_px=pen_px, identity=identity, faces=found)


def _u8(rgb: np.ndarray) -> np.ndarray:
    """A [0, 1] float picture as the contiguous uint8 array PIL and dlib take."""
    return np.ascontiguousarray(np.round(np.clip(rgb, 0, 1) * 255).astype(np.uint8))


def _resize(rgb: np.ndarray, height: int, width: int) -> np.ndarray:
    from PIL import Image

    image = Image.fromarray(_u8(rgb))
    return np.asarray(image.resize((width, height), Image.Resampling.BICUBIC), np.float64) / 255


def identity_available() -> bool:
    """Whether dlib's face recogniser can be used: dlib and its model files import (a default
    dependency; where a platform has no wheel, or its shared library does not load, the
    landmarks rank instead: :attr:`FaceLikeness.value`)."""
    global _AVAILABLE
    if _AVAILABLE is None:
        try:
            import dlib  # noqa: F401
            import face_recognition_models as frm

            _AVAILABLE = all(
                Path(path).is_file()
                for path in (
                    frm.pose_predictor_five_point_model_location(),
                    frm.face_recognition_model_location(),
                )
            )
        except (ImportError, OSError, AttributeError):  # no wheel, a library that fails to load
            _AVAILABLE = False
    return _AVAILABLE


def resolve_identity(identity: bool | None) -> bool:
    """Whether a drawing is scored with dlib's identity distance: as asked, or for None the
    rule every command's drawings follow (a portrait, each variant, each photo of a batch):
    wherever dlib can be used (:func:`identity_available`), so that one curve has one likeness
    number whatever made or rescored it; without dlib the landmarks, as ``ranked_by`` says."""
    return identity_available() if identity is None else identity


def _identity(drawing_rgb: np.ndarray, photo_rgb: np.ndarray) -> float | None:
    """dlib's descriptor distance, landmarks (5 points) found on the photo; None without dlib."""
    if not identity_available():
        return None
    _detector, _predictor, recogniser = _dlib_models()
    found = _photo_face(photo_rgb)
    if found is None:
        return None
    shape, a = found
    b = np.asarray(recogniser.compute_face_descriptor(_u8(drawing_rgb), shape, 1))
    return float(np.linalg.norm(a - b))


def _photo_face(photo_rgb: np.ndarray) -> tuple[Any, np.ndarray] | None:
    """dlib's landmarks and descriptor of the photo's largest face (None: no face), kept for
    the last photo: the variants of one photo are scored against the same face, and finding
    it is most of the cost (0.7 of 0.8 s on the demo photo)."""
    global _PHOTO_FACE
    import hashlib

    photo = _u8(photo_rgb)
    key = (photo.shape, hashlib.blake2b(photo.tobytes(), digest_size=16).digest())
    if _PHOTO_FACE is not None and _PHOTO_FACE[0] == key:
        return _PHOTO_FACE[1]
    detector, predictor, recogniser = _dlib_models()
    faces = detector(photo, 1)
    found = None
    if faces:
        shape = predictor(photo, max(faces, key=lambda r: r.width() * r.height()))
        found = (shape, np.asarray(recogniser.compute_face_descriptor(photo, shape, 1)))
    _PHOTO_FACE = (key, found)
    return found


def _dlib_models() -> tuple[Any, Any, Any]:
    """dlib's HOG face detector, its 5-point landmark predictor and its ResNet recogniser.

    The 5-point predictor, not face_recognition_models' default 68-point one: its training
    data is dlib's own CC0 set (the 68-point model's, iBUG 300-W, excludes commercial use:
    chitrakar/models/NOTICE), it loads in a twentieth of the time, and the recogniser only
    aligns the face by 5 points anyway (its picks measured: docs/decisions.md)."""
    global _DLIB
    if _DLIB is None:
        import dlib
        import face_recognition_models as frm

        _DLIB = (
            dlib.get_frontal_face_detector(),
            dlib.shape_predictor(frm.pose_predictor_five_point_model_location()),
            dlib.face_recognition_model_v1(frm.face_recognition_model_location()),
        )
    return _DLIB


_DLIB: tuple[Any, Any, Any] | None = None
_AVAILABLE: bool | None = None
_PHOTO_FACE: tuple[Any, tuple[Any, np.ndarray] | None] | None = None
