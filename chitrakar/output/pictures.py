"""The pictures of a portrait: curve.svg (plot-ready), curve.png, tone.png, stages.png, and the
contact sheet of variants.

None of them shows the likeness score, so they can be written while it is computed
(:func:`write_pictures`); each file is written to a temporary file and renamed into place.
"""

from __future__ import annotations

import io
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from .._fileio import atomic_write
from .portrait import Portrait
from .render import grey_panel, render_curve, render_drawing, tone_png

#: curve.png is rendered at least this large (long side, px) so the line stays readable.
PNG_LONG_SIDE = 1600


def svg_text(
    vertices: np.ndarray,
    width: int,
    height: int,
    stroke_px: float = 0.6,
    *,
    size: str | float | None = None,
) -> str:
    """The curve ready to plot: one closed path and nothing else (no background shape, which
    a plotter would draw as a frame), its page ``size`` on the long side (a length such as
    ``"150mm"``, or metres; default: the packaged ``[drawing] size``), coordinates in
    working-image pixels (the viewBox).

    ``curve.png`` is the picture of it on a white page.
    """
    number, unit = _svg_length(default_drawing_size() if size is None else size)
    per_px = number / max(width, height)
    coords = " ".join(f"{x:.4f},{y:.4f}" for x, y in vertices)
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width * per_px:.4f}{unit}" '
        f'height="{height * per_px:.4f}{unit}" viewBox="0 0 {width} {height}">\n'
        f'<path d="M {coords} Z" fill="none" stroke="black" stroke-width="{stroke_px:.4g}" '
        'stroke-linejoin="round"/>\n</svg>\n'
    )


def _svg_length(size: str | float) -> tuple[float, str]:
    """A length as a number and a unit SVG knows: a ``"150mm"`` (cm, in, pt, pc) is kept as
    written; anything else is read by :func:`chitrakar.machine.units.parse_length` (vpype) into mm.
    Keeping the unit spares a portrait run the import of vpype."""
    if isinstance(size, str):
        match = re.fullmatch(r"\s*(\d+(?:\.\d*)?|\.\d+)\s*(mm|cm|in|pt|pc)\s*", size)
        if match and float(match.group(1)) > 0:
            return float(match.group(1)), match.group(2)
    from ..machine.units import parse_length

    metres = parse_length(size, name="drawing.size", bare_metres=not isinstance(size, str))
    if not metres > 0:
        raise ValueError(f"drawing.size must be positive, got {size!r}")
    return metres * 1000.0, "mm"


def curve_svg(portrait: Portrait) -> str:
    """``curve.svg``: plot-ready at the portrait's ``--size``, stroked at its ``--pen`` width."""
    w, h = portrait.photo.width, portrait.photo.height
    pen_px = portrait.params.pen_px(w, h)
    size_m = portrait.params.size_mm / 1000.0
    return svg_text(portrait.curve.vertices, w, h, pen_px, size=size_m)


def default_drawing_size() -> str:
    """The packaged ``[drawing] size`` as written (``"150mm"``): the long side of curve.svg."""
    from ..machine.config import default_document

    return str(default_document()["drawing"]["size"])


def pen_label(portrait: Portrait) -> str:
    """``"0.5 mm pen, 150 mm"``: what the picture shows (said on it)."""
    return f"{portrait.params.pen_mm:g} mm pen, {portrait.params.size_mm:g} mm"


def _png_bytes(image: Image.Image) -> Callable[[BinaryIO], object]:
    return lambda handle: image.save(handle, format="PNG", compress_level=1)


def stages_figure(portrait: Portrait, *, panel_height: int = 400) -> bytes:
    """PNG of the stages side by side: the whole photo with its faces and the crop (when the
    portrait knows its framing), photo, mask, grey, LoG, stipples, curve (2 rows)."""
    from PIL import ImageFont

    h, w = portrait.photo.height, portrait.photo.width
    scale = panel_height / h
    pw, ph = max(1, round(w * scale)), panel_height
    log = portrait.tone.log
    lim = float(np.percentile(np.abs(log), 99.5)) or 1.0
    stipples = grey_panel(0.65 + 0.35 * portrait.tone.tone).resize((pw, ph))
    dots = ImageDraw.Draw(stipples)
    dots.point([tuple(p) for p in (portrait.curve.stipples * scale).tolist()], fill=(0, 0, 0))
    p = portrait.params
    region = "model" if portrait.framing is None else portrait.framing.region
    mask_title = {
        "face": "2. person: grown from the face",
        "whole": "2. person: the whole photo",
    }.get(region, f"2. person mask ({p.segmenter})")
    panels = [
        (mask_title, grey_panel(portrait.segmentation.alpha)),
        (f"3. {p.cat} greyscale", grey_panel(portrait.tone.grey)),
        (f"4. -LoG (sigma {p.sigma:g})", grey_panel(-log, -lim, lim)),
        (f"5. tone ({p.enhance}), {len(portrait.curve.stipples):,} stipples", stipples),
        (
            f"6. Jordan curve, {pen_label(portrait)}",
            render_drawing(
                portrait.curve.vertices, w, h, pen_px=p.pen_px(w, h), scale=scale
            ).convert("RGB"),
        ),
    ]
    photo = Image.fromarray(np.round(portrait.photo.rgb * 255).astype(np.uint8)).resize((pw, ph))
    if portrait.framing is None:
        panels.insert(0, ("1. photo", photo))
    else:
        count = len(portrait.framing.faces)
        panels[:0] = [
            (f"0. {count} face{'s' if count != 1 else ''}, crop", framing_panel(portrait, pw, ph)),
            (f"1. photo, {w} x {h} px", photo),
        ]
    title_h, gap = 30, 10
    columns = (len(panels) + 1) // 2
    sheet = Image.new(
        "RGB", (columns * pw + (columns + 1) * gap, 2 * (ph + title_h) + 3 * gap), "white"
    )
    draw = ImageDraw.Draw(sheet)
    font = ImageFont.load_default(size=18)
    for k, (title, image) in enumerate(panels):
        x = gap + (k % columns) * (pw + gap)
        y = gap + (k // columns) * (ph + title_h + gap)
        draw.text((x, y + 4), title, fill="black", font=font)
        sheet.paste(image.resize((pw, ph)), (x, y + title_h))
    buffer = io.BytesIO()
    sheet.save(buffer, format="PNG", compress_level=1)
    return buffer.getvalue()


def framing_panel(portrait: Portrait, width: int, height: int) -> Image.Image:
    """The whole photo, fitted into ``width x height``, with every face found (yellow), the
    sitter's (red) and the portrait crop (blue) marked."""
    framing = portrait.framing
    assert framing is not None
    panel = Image.new("RGB", (width, height), "white")
    preview = Image.fromarray(framing.preview)
    k = min(width / preview.width, height / preview.height)
    size = (max(1, round(preview.width * k)), max(1, round(preview.height * k)))
    left, top = (width - size[0]) // 2, (height - size[1]) // 2
    panel.paste(preview.resize(size), (left, top))
    draw = ImageDraw.Draw(panel)
    bx0, by0, bx1, by1 = framing.preview_box
    kx, ky = size[0] / (bx1 - bx0), size[1] / (by1 - by0)

    def place(box: tuple[float, float, float, float]) -> list[float]:
        return [
            left + (box[0] - bx0) * kx,
            top + (box[1] - by0) * ky,
            left + (box[2] - bx0) * kx,
            top + (box[3] - by0) * ky,
        ]

    for box in framing.faces:
        draw.rectangle(place(box), outline=(250, 200, 0), width=2)
    if framing.face is not None:
        draw.rectangle(place(framing.face), outline=(220, 30, 30), width=2)
    if framing.crop is not None:
        draw.rectangle(place(framing.crop), outline=(30, 90, 220), width=3)
    return panel


def write_pictures(portrait: Portrait, outdir: Path, *, stages: bool = True) -> list[Path]:
    """Write ``curve.svg``, ``curve.png``, ``tone.png`` (and ``stages.png``).

    None of them shows the likeness score, so they can be written while it is computed.
    """
    from concurrent.futures import ThreadPoolExecutor

    outdir = Path(outdir)
    w, h = portrait.photo.width, portrait.photo.height
    scale = max(1.0, PNG_LONG_SIDE / max(w, h))

    pen_px = portrait.params.pen_px(w, h)

    def curve_png(f: BinaryIO) -> None:
        image = render_drawing(
            portrait.curve.vertices, w, h, pen_px=pen_px, scale=scale, label=pen_label(portrait)
        )
        _png_bytes(image)(f)

    def tone_file(f: BinaryIO) -> None:
        _png_bytes(tone_png(portrait.tone.tone, portrait.segmentation.alpha))(f)

    files: list[tuple[str, Callable[[BinaryIO], object]]] = [
        ("curve.svg", lambda f: f.write(curve_svg(portrait).encode())),
        ("curve.png", curve_png),
        ("tone.png", tone_file),
    ]
    if stages:
        files.append(("stages.png", lambda f: f.write(stages_figure(portrait))))
    # Pillow and zlib release the GIL while they draw and compress: write the files side by
    # side, the slowest (stages.png) first
    with ThreadPoolExecutor(max_workers=3) as pool:
        done = [pool.submit(atomic_write, outdir / name, write) for name, write in files[::-1]]
        for future in done:
            future.result()  # re-raise the first failure
    return [outdir / name for name, _ in files]


#: The contact sheet's text: its font size, the height of a line (a card's title, a line of
#: the footer), and the margin around and between the cards (px).
SHEET_FONT_PX, SHEET_LINE_PX, SHEET_GAP_PX = 20, 34, 12


def contact_sheet(
    curves: list[np.ndarray],
    width: int,
    height: int,
    scores: list[dict[str, float] | None],
    *,
    thumb_height: int = 360,
    pen_px: float = 1.0,
    label: str | None = None,
    styles: list[str] | None = None,
) -> Image.Image:
    """Numbered thumbnails of the curves with their likeness scores, in a grid.

    ``pen_px`` is the pen's width in working-image pixels: the thumbnails draw the line to
    scale, so the choice is made on what the pen will draw; ``label`` is said under the grid,
    wrapped to the sheet's width; ``styles`` names each curve's look beside its number
    (``--style``). Each card is as wide as its thumbnail or its title, whichever is wider,
    so that no title runs into the next card or off the sheet.
    """
    n = len(curves)
    columns = min(n, 4 if n > 6 else max(1, n))
    rows = -(-n // columns)
    scale = thumb_height / height
    tw, th = max(1, round(width * scale)), thumb_height
    label_h, gap = SHEET_LINE_PX, SHEET_GAP_PX
    font = ImageFont.load_default(size=SHEET_FONT_PX)
    titles = []
    for k, score in enumerate(scores):
        value = None if score is None else score.get("value", score.get("ssim"))
        text = f"{k + 1}" + (f"  {styles[k]}" if styles else "")
        titles.append(text + (f"   likeness {value:.3f}" if value is not None else ""))
    card_w = max(tw, *(math.ceil(font.getlength(t)) for t in titles))
    sheet_w = columns * (card_w + gap) + gap
    lines = wrap_text(label or "", sheet_w - 2 * gap, font.getlength)
    footer = label_h * len(lines)
    sheet = Image.new("RGB", (sheet_w, rows * (th + label_h + gap) + gap + footer), "white")
    draw = ImageDraw.Draw(sheet)
    for k, line in enumerate(lines):
        draw.text((gap, sheet.height - footer + k * label_h), line, fill=(90, 90, 90), font=font)
    for k, (vertices, title) in enumerate(zip(curves, titles, strict=True)):
        x = gap + (k % columns) * (card_w + gap)
        y = gap + (k // columns) * (th + label_h + gap)
        thumb = render_curve(vertices, width, height, scale=scale, line_px=pen_px * scale)
        sheet.paste(thumb.convert("RGB"), (x, y + label_h))
        draw.text((x, y + 6), title, fill="black", font=font)
        draw.rectangle([x - 1, y + label_h - 1, x + tw, y + label_h + th], outline=(200, 200, 200))
    return sheet


def wrap_text(text: str, room: float, width_of: Callable[[str], float]) -> list[str]:
    """``text`` in lines at most ``room`` wide (``width_of`` measures one): on one line if it
    fits, else a line a clause (``;``), each clause broken between words where it is too wide
    (a word wider than ``room`` alone, between characters).

    >>> wrap_text("drawn as a pen draws it; likeness: how alike", 16, len)
    ['drawn as a pen', 'draws it', 'likeness: how', 'alike']
    >>> wrap_text("", 10, len)
    []
    """
    if not text or width_of(text) <= room:
        return [text] if text else []
    lines: list[str] = []
    for clause in (part.strip() for part in text.split(";")):
        line = ""
        for word in clause.split():
            while width_of(word) > room and len(word) > 1:  # no space to break at: cut it
                cut = max(k for k in range(1, len(word)) if width_of(word[:k]) <= room or k == 1)
                if line:
                    lines.append(line)
                    line = ""
                lines.append(word[:cut])
                word = word[cut:]
            candidate = f"{line} {word}" if line else word
            if line and width_of(candidate) > room:
                lines.append(line)
                line = word
            else:
                line = candidate
        if line:
            lines.append(line)
    return lines
