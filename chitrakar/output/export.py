"""Writing a portrait: curve.json (machine-readable, exact), curve.svg, curve.png, stages.png.

Every file is written to a temporary file in the output directory and renamed into place, so
a reader never sees half a file and an interrupted run leaves the previous files intact.
"""

from __future__ import annotations

import dataclasses
import io
import json
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from PIL import Image, ImageDraw

from .._fileio import atomic_write
from .._version import __version__
from .outdir import settled_path
from .portrait import Portrait
from .render import grey_panel, render_drawing, tone_png

CURVE_FORMAT = "chitrakar-curve"
CURVE_VERSION = 1
#: curve.png is rendered at least this large (long side, px) so the line stays readable.
PNG_LONG_SIDE = 1600


def curve_document(portrait: Portrait, command: list[str] | None = None) -> dict[str, Any]:
    """The ``curve.json`` document (see the README for the format)."""
    params = dataclasses.asdict(portrait.params)
    report = portrait.curve.uncross_report
    return {
        "format": CURVE_FORMAT,
        "version": CURVE_VERSION,
        "generator": f"chitrakar {__version__}",
        "width": portrait.photo.width,
        "height": portrait.photo.height,
        "vertices": portrait.curve.vertices.tolist(),
        "source": portrait.photo.source,
        # where to read it again: an absolute path (or sample:NAME), whatever folder the
        # command ran in; None for an array given directly
        "source_path": None if portrait.photo.path is None else settled_path(portrait.photo.path),
        "source_size": list(portrait.photo.source_size),
        "source_box": list(portrait.photo.source_box),
        "seed": portrait.seed,
        "points": len(portrait.curve.vertices),
        "length_px": portrait.curve.length_px,
        "params": params,
        "tour": {
            "solver": portrait.curve.tour_info.solver,
            "kicks": portrait.curve.tour_info.kicks,
            "kicks_kept": portrait.curve.tour_info.kicks_kept,
            "seconds": portrait.curve.tour_info.seconds,
        },
        "uncross": {
            "method": portrait.params.uncross,
            "raster": None
            if portrait.curve.raster_report is None
            else dataclasses.asdict(portrait.curve.raster_report),
            "crossings_found": report.crossings_found,
            "fixes": report.fixes,
            "rounds": report.rounds,
            "nudged_points": report.nudged,
            "max_nudge_px": report.max_nudge_px,
            "tour_length_px": portrait.curve.tour_length_px,
        },
        "verified_simple": True,
        # the longest edge, and the longest stretch of any edge over the background (outside
        # the person), after the repair of chitrakar.curve.scratch; null without a person mask
        "scratch": None
        if portrait.curve.scratch is None
        else {
            **portrait.curve.scratch.as_dict(),
            # pixels of the person region dropped as detached (segment.drop_detached)
            "mask_dropped_px": portrait.segmentation.dropped_px,
        },
        "score": None if portrait.score is None else portrait.score.as_dict(),
        "face_score": None if portrait.face_score is None else portrait.face_score.as_dict(),
        "face_box": None if portrait.face_box is None else list(portrait.face_box),
        "framing": None if portrait.framing is None else portrait.framing.as_dict(),
        "likeness": None if portrait.likeness is None else portrait.likeness.as_dict(),
        "drawing": {
            "size_mm": portrait.params.size_mm,
            "pen_mm": portrait.params.pen_mm,
            "pen_px": portrait.params.pen_px(portrait.photo.width, portrait.photo.height),
            "ink": portrait.ink,
        },
        "illuminant_xy": list(portrait.tone.illuminant_xy),
        "timings_s": portrait.timings_s,
        "command": command if command is not None else sys.argv,
    }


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


def write_outputs(
    portrait: Portrait, outdir: Path, *, command: list[str] | None = None, stages: bool = True
) -> list[Path]:
    """Write all output files of ``portrait`` into ``outdir``; return their paths."""
    pictures = write_pictures(portrait, outdir, stages=stages)
    return [write_curve_json(portrait, outdir, command), *pictures]


def write_curve_json(portrait: Portrait, outdir: Path, command: list[str] | None = None) -> Path:
    """Write ``curve.json`` (the curve and everything about how it was made)."""
    text = json.dumps(curve_document(portrait, command), separators=(",", ":"))
    path = Path(outdir) / "curve.json"
    atomic_write(path, lambda f: f.write(text.encode()))
    return path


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


#: The largest frame side a curve file may declare, px (the pipeline's working images are far
#: smaller; this only keeps a damaged file from sizing a drawing to nothing).
MAX_FRAME_PX = 100_000


@dataclass(frozen=True)
class CurveFile:
    """A ``curve.json`` read back and checked: the curve's geometry and the whole record.

    Attributes
    ----------
    vertices : (N, 2) float64 ndarray
        At least 3, all finite (not yet checked simple: the drawing planner does that).
    width, height : int
        The working image's frame the vertices are in, 1 to :data:`MAX_FRAME_PX` px a side.
    doc : dict
        Everything the file records (seed, params, framing, likeness, timings, ...).
    label : str
        How messages name the file.
    """

    vertices: np.ndarray
    width: int
    height: int
    doc: dict[str, Any]
    label: str


def read_curve(path: Path | str, *, text: str | None = None, label: str | None = None) -> CurveFile:
    """Read a ``curve.json`` (the only reader of the format): parsed, format and geometry checked.

    Parameters
    ----------
    path : path
        The file; with ``text`` given, only its name for messages.
    text : str, optional
        The file's content, already read (standard input).
    label : str, optional
        How messages name the file (default: ``path``).

    Raises
    ------
    InputImageError
        No such file, not readable JSON, not a chitrakar curve, or a missing or malformed
        ``width``, ``height`` or ``vertices``: one line naming the file.
    """
    from ..errors import InputImageError

    label = str(path) if label is None else label
    try:
        doc = json.loads(Path(path).read_text() if text is None else text)
    except FileNotFoundError:
        raise InputImageError(f"{label}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputImageError(f"{label}: not a readable curve.json ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != CURVE_FORMAT:
        raise InputImageError(f"{label}: not a chitrakar curve file (format {CURVE_FORMAT})")
    vertices, width, height = _curve_geometry(doc, label)
    return CurveFile(vertices, width, height, doc, label)


def _curve_geometry(doc: dict[str, Any], label: str) -> tuple[np.ndarray, int, int]:
    """The checked vertices and frame of a curve.json document (see :func:`read_curve`)."""
    from ..curve.records import as_vertices
    from ..errors import GeometryError, InputImageError

    frame = []
    for key in ("width", "height"):
        value = doc.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_FRAME_PX:
            raise InputImageError(
                f"{label}: {key!r} must be a whole number of pixels in 1..{MAX_FRAME_PX:,}, "
                f"got {value!r}"[:200]
            )
        frame.append(value)
    raw = doc.get("vertices")
    try:
        if not isinstance(raw, list):
            raise GeometryError("the curve's vertices are not a list of [x, y] numbers")
        vertices = as_vertices(raw)
    except GeometryError as exc:
        raise InputImageError(f"{label}: {exc}") from None
    return vertices, frame[0], frame[1]
