"""Pictures of arrays: the curve as a pen draws it, grey panels, the tone as a PNG.

Plain arrays in, Pillow images out; the figures that need a whole portrait are in
:mod:`chitrakar.output.export`.
"""

from __future__ import annotations

from pathlib import Path
from typing import BinaryIO

import numpy as np
from PIL import Image, ImageDraw


def render_curve(
    vertices: np.ndarray, width: int, height: int, *, scale: float = 1.0, line_px: float = 1.0
) -> Image.Image:
    """The closed curve drawn black on white, anti-aliased by 2x supersampling.

    Corners are round, as a round pen tip draws them (Pillow's mitre-less joins leave a
    notch at every vertex of a wide line); Pillow rounds joins of lines wider than 4 px.
    """
    ss = 2
    out_w, out_h = max(1, round(width * scale)), max(1, round(height * scale))
    canvas = Image.new("L", (out_w * ss, out_h * ss), 255)
    draw = ImageDraw.Draw(canvas)
    pts = np.vstack([vertices, vertices[:1]]) * (out_w * ss / width, out_h * ss / height)
    line = max(1, round(line_px * ss))
    draw.line(pts.ravel().tolist(), fill=0, width=line, joint="curve")
    if line > 4:  # the join where the closed line meets its start
        (x, y), r = pts[0], (line - 1) / 2
        draw.ellipse((x - r, y - r, x + r, y + r), fill=0)
    return canvas.reduce(ss)  # box-filter 2 x 2 -> 1: the anti-aliasing, and fast


def render_drawing(
    vertices: np.ndarray,
    width: int,
    height: int,
    *,
    pen_px: float,
    scale: float = 1.0,
    label: str | None = None,
) -> Image.Image:
    """The curve as the pen draws it: the line at the pen's width to scale, optionally labelled.

    ``pen_px`` is the pen's width in pixels of the ``width`` x ``height`` working image
    (:meth:`chitrakar.pipeline.PortraitParams.pen_px`); a 1 px line would flatter the drawing.
    """
    image = render_curve(vertices, width, height, scale=scale, line_px=pen_px * scale)
    if label:
        from PIL import ImageFont

        draw = ImageDraw.Draw(image)
        size = max(10, round(image.height / 60))
        font = ImageFont.load_default(size=size)
        at = (size // 2, image.height - size * 1.4)
        # on a white ground: over the line (a dark sweater, hair) grey text cannot be read
        x0, y0, x1, y1 = draw.textbbox(at, label, font=font)
        pad = max(2, size // 4)
        draw.rectangle((x0 - pad, y0 - pad, x1 + pad, y1 + pad), fill=255)
        draw.text(at, label, fill=64, font=font)
    return image


def grey_panel(values: np.ndarray, lo: float = 0.0, hi: float = 1.0) -> Image.Image:
    scaled = np.clip((values - lo) / (hi - lo), 0.0, 1.0)
    return Image.fromarray(np.round(scaled * 255).astype(np.uint8), "L").convert("RGB")


def tone_png(tone: np.ndarray, alpha: np.ndarray) -> Image.Image:
    """The target the curve was made for: grey = tone, alpha = person (``chitrakar score``)."""
    grey = np.round(np.clip(tone, 0, 1) * 255).astype(np.uint8)
    mask = np.round(np.clip(alpha, 0, 1) * 255).astype(np.uint8)
    return Image.fromarray(np.dstack([grey, mask]), "LA")


def read_tone_png(path: Path | BinaryIO) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`tone_png`: ``(tone, alpha)`` as floats in [0, 1]."""
    with Image.open(path) as image:
        data = np.asarray(image.convert("LA"), np.float64) / 255.0
    return data[..., 0], data[..., 1]
