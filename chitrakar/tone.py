"""Stage 3: the tone image the stipples follow.

1. Grey through a Chromatic Adaptation Transform (the paper's "CAT" greyscale): the scene
   illuminant is estimated by grey world over the person, the linear-light colours are adapted
   from it to D65 with CAT16 (or CAT02), computed here in numpy (the tests check every step
   against ``colour-science``, which is not imported at run time), and the adapted luminance Y
   is expressed as CIE lightness L*/100, which is perceptually uniform, so equal steps of
   grey get equal steps of stipple density.
2. The paper's enhancement: a Laplacian of Gaussian (Gaussian sigma = 1, then the radius-1,
   3 x 3 Laplacian) combined with the grey image:

   * ``add`` (default): ``grey - weight * LoG``, the paper's text ("the negative of the
     resultant image is added to the original"). It is classic Laplacian sharpening: tone is
     kept in flat areas, and both sides of every edge gain contrast.
   * ``multiply``: ``grey * (1 - weight * LoG+ / scale)``, the figure caption's "image
     multiplication": only the dark side of edges (positive LoG) is darkened, by at most
     ``weight``; ``scale`` is the 99th percentile of the positive LoG over the person.

Everything outside the person is white (1.0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from .errors import ParameterError
from .params import ENHANCE_MODES


@dataclass(frozen=True)
class Tone:
    """Result of :func:`tone_image`: every intermediate, for previews and reuse.

    Attributes
    ----------
    grey : (H, W) float ndarray
        CAT greyscale (L*/100), background white.
    log : (H, W) float ndarray
        Laplacian of Gaussian of ``grey``.
    tone : (H, W) float ndarray in [0, 1]
        Enhanced image; 0 is black, 1 white; background exactly 1.
    illuminant_xy : (float, float)
        Estimated scene illuminant chromaticity.
    """

    grey: np.ndarray
    log: np.ndarray
    tone: np.ndarray
    illuminant_xy: tuple[float, float]


#: IEC 61966-2-1 sRGB to CIE XYZ (D65), the standard's 4-decimal matrix (as colour-science uses).
SRGB_TO_XYZ = np.array(
    [[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]]
)
#: CIE 1931 2-degree D65 white, Y = 1 (from x, y = 0.3127, 0.3290).
D65_XYZ = np.array([0.3127 / 0.3290, 1.0, (1.0 - 0.3127 - 0.3290) / 0.3290])
#: Chromatic adaptation transforms: XYZ to the sharpened cone space where von Kries scaling
#: happens. CAT16: Li et al. 2017; CAT02: CIECAM02 (CIE 159:2004).
CAT_MATRICES = {
    "CAT16": np.array(
        [
            [0.401288, 0.650173, -0.051461],
            [-0.250268, 1.204414, 0.045854],
            [-0.002079, 0.048952, 0.953127],
        ]
    ),
    "CAT02": np.array(
        [[0.7328, 0.4296, -0.1624], [-0.7036, 1.6975, 0.0061], [0.0030, 0.0136, 0.9834]]
    ),
}
CATS = tuple(CAT_MATRICES)


def srgb_to_linear(rgb: np.ndarray) -> np.ndarray:
    """The sRGB decoding function (IEC 61966-2-1)."""
    rgb = np.clip(rgb, 0.0, 1.0)
    return np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)


def von_kries_matrix(xyz_w: np.ndarray, xyz_wr: np.ndarray, cat: str = "CAT16") -> np.ndarray:
    """3 x 3 matrix adapting XYZ colours seen under white ``xyz_w`` to white ``xyz_wr``."""
    m = CAT_MATRICES[cat]
    gain = (m @ xyz_wr) / (m @ xyz_w)
    return np.linalg.inv(m) @ (gain[:, None] * m)


def lightness(luminance: np.ndarray) -> np.ndarray:
    """CIE 1976 lightness L*/100 of relative luminance Y in [0, 1]."""
    eps = (6.0 / 29.0) ** 3
    y = np.clip(luminance, 0.0, None)
    return np.where(y > eps, 1.16 * np.cbrt(y) - 0.16, y * (29.0 / 3.0) ** 3 / 100.0)


def cat_greyscale(
    rgb: np.ndarray, *, weights: np.ndarray | None = None, cat: str = "CAT16"
) -> tuple[np.ndarray, tuple[float, float]]:
    """Greyscale through a chromatic adaptation to D65.

    The arithmetic is a few 3 x 3 matrices, written here with numpy because importing
    colour-science costs 0.8 s per run; the test suite checks every step against
    colour-science (``cctf_decoding``, ``matrix_chromatic_adaptation_VonKries``,
    ``lightness_CIE1976``).

    Parameters
    ----------
    rgb : (H, W, 3) float ndarray
        sRGB-encoded colours in [0, 1].
    weights : (H, W) float ndarray, optional
        Where to estimate the illuminant (grey world); the person's alpha. Default: everywhere.
    cat : {"CAT16", "CAT02"}
        The chromatic adaptation transform.

    Returns
    -------
    grey : (H, W) float ndarray in [0, 1]
        CIE lightness L*/100 of the adapted colours.
    illuminant_xy : (float, float)
        Chromaticity of the estimated illuminant.
    """
    if cat not in CAT_MATRICES:
        raise ParameterError(f"unknown chromatic adaptation transform {cat!r}; choose {CATS}")
    linear = srgb_to_linear(rgb)
    flat = linear.reshape(-1, 3)
    if weights is None:
        mean_rgb = flat.mean(axis=0)
    else:
        w = weights.ravel()
        # numpy's own (pairwise) sums, not a BLAS product: BLAS splits a long dot product
        # by its thread count, and the last bits (so the curve) would follow the machine's cores
        mean_rgb = (flat * w[:, None]).sum(axis=0) / max(float(w.sum()), 1e-12)
    xyz_w = SRGB_TO_XYZ @ mean_rgb
    if xyz_w[1] <= 1e-6:  # a black photo has no colour cast to remove
        xyz_w = D65_XYZ
    xyz_w = xyz_w / xyz_w[1]
    # only the luminance row of (adaptation @ RGB->XYZ) is needed: one dot product per pixel
    y_row = (von_kries_matrix(xyz_w, D65_XYZ, cat) @ SRGB_TO_XYZ)[1]
    luminance = linear[..., 0] * y_row[0] + linear[..., 1] * y_row[1] + linear[..., 2] * y_row[2]
    grey = lightness(np.clip(luminance, 0.0, 1.0))
    xy = (float(xyz_w[0] / xyz_w.sum()), float(xyz_w[1] / xyz_w.sum()))
    return np.clip(grey, 0.0, 1.0), xy


def laplacian_of_gaussian(grey: np.ndarray, *, sigma: float = 1.0) -> np.ndarray:
    """Gaussian blur (``sigma``), then the radius-1 (3 x 3) discrete Laplacian."""
    return ndimage.laplace(ndimage.gaussian_filter(grey, sigma, mode="nearest"), mode="nearest")


def enhance(
    grey: np.ndarray,
    *,
    sigma: float = 1.0,
    mode: str = "add",
    weight: float = 1.0,
    region: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The paper's LoG enhancement; returns ``(enhanced, log)``, both (H, W).

    Parameters
    ----------
    grey : (H, W) float ndarray in [0, 1]
    sigma : float
        Gaussian sigma of the LoG (the paper: 1).
    mode : {"add", "multiply"}
        How the LoG is combined with the grey image (see the module docstring).
    weight : float
        Strength of the LoG term (0 turns enhancement off).
    region : (H, W) bool ndarray, optional
        Where to measure the LoG scale for ``multiply``; default everywhere.
    """
    if mode not in ENHANCE_MODES:
        raise ParameterError(f"unknown enhance mode {mode!r}; choose from {ENHANCE_MODES}")
    if sigma <= 0:
        raise ParameterError(f"sigma must be positive, got {sigma}")
    log = laplacian_of_gaussian(grey, sigma=sigma)
    if mode == "add":
        out = grey - weight * log
    else:
        positive = np.maximum(log, 0.0)
        sample = positive[region] if region is not None else positive
        scale = float(np.percentile(sample, 99)) if sample.size else 0.0
        edge = np.clip(positive / scale, 0.0, 1.0) if scale > 0 else np.zeros_like(grey)
        out = grey * (1.0 - weight * edge)
    return np.clip(out, 0.0, 1.0), log


def adjust_levels(
    tone: np.ndarray,
    *,
    black: float = 0.0,
    white: float = 1.0,
    contrast: float = 1.0,
    invert: bool = False,
) -> np.ndarray:
    """The tone controls TSP-art users expect, applied to a tone image in [0, 1].

    ``black`` and ``white`` are the input levels mapped to 0 and 1 (everything darker or
    lighter clips), ``contrast`` stretches around mid grey (1: unchanged), ``invert`` swaps
    dark and light (a white line portrait of a dark subject, drawn on dark paper).
    """
    if not 0.0 <= black < white <= 1.0:
        raise ParameterError(f"need 0 <= black < white <= 1, got black={black}, white={white}")
    if contrast <= 0:
        raise ParameterError(f"contrast must be positive, got {contrast}")
    out = np.clip((tone - black) / (white - black), 0.0, 1.0)
    if contrast != 1.0:
        out = np.clip(0.5 + (out - 0.5) * contrast, 0.0, 1.0)
    return 1.0 - out if invert else out


def tone_image(
    rgb: np.ndarray,
    alpha: np.ndarray | None = None,
    *,
    cat: str = "CAT16",
    sigma: float = 1.0,
    mode: str = "add",
    weight: float = 1.0,
) -> Tone:
    """Greyscale, blank the background, and enhance: the image the stippler follows.

    Parameters
    ----------
    rgb : (H, W, 3) float ndarray in [0, 1]
    alpha : (H, W) float ndarray in [0, 1], optional
        The person's feathered mask; the background (alpha 0) becomes white.

    Examples
    --------
    >>> import numpy as np
    >>> t = tone_image(np.full((40, 40, 3), 0.5))
    >>> bool(np.allclose(t.tone, t.grey))  # flat image: nothing to enhance
    True
    """
    grey, xy = cat_greyscale(rgb, weights=alpha, cat=cat)
    if alpha is not None:
        grey = alpha * grey + (1.0 - alpha)
    enhanced, log = enhance(
        grey, sigma=sigma, mode=mode, weight=weight, region=None if alpha is None else alpha > 0
    )
    if alpha is not None:
        enhanced = alpha * enhanced + (1.0 - alpha)
    return Tone(grey=grey, log=log, tone=enhanced, illuminant_xy=xy)
