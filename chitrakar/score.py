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

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

#: Gaussian blur of the comparison, as a fraction of the image's long side.
BLUR_FRACTION = 0.01


@dataclass(frozen=True)
class Likeness:
    ssim: float
    correlation: float
    sigma_px: float

    def as_dict(self) -> dict[str, float]:
        return {
            "ssim": round(self.ssim, 4),
            "correlation": round(self.correlation, 4),
            "sigma_px": round(self.sigma_px, 2),
        }


def line_darkness(vertices: np.ndarray, width: int, height: int) -> np.ndarray:
    """Ink coverage in [0, 1] of the closed curve drawn 1 px wide (anti-aliased)."""
    from .export import render_curve

    image = np.asarray(render_curve(vertices, width, height, line_px=1.0), np.float32)
    return 1.0 - image / np.float32(255.0)


def likeness(
    vertices: np.ndarray,
    tone: np.ndarray,
    alpha: np.ndarray | None = None,
    *,
    sigma_px: float | None = None,
    box: tuple[float, float, float, float] | None = None,
) -> Likeness:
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
        return Likeness(ssim=float("nan"), correlation=float("nan"), sigma_px=sigma)
    window = (slice(rows.min(), rows.max() + 1), slice(cols.min(), cols.max() + 1))
    d, t = drawn[window], target[window]
    scale = float((d * t).sum() / max((d * d).sum(), 1e-12))
    d = np.clip(d * scale, 0.0, 1.0)
    ssim = float(structural_similarity(d, t, data_range=1.0))
    inside = region[window]
    corr = float(np.corrcoef(d[inside], t[inside])[0, 1]) if inside.sum() > 2 else 0.0
    return Likeness(ssim=ssim, correlation=corr, sigma_px=sigma)
