"""The curve.json format: the document of a portrait (writer) and a checked reader.

``curve.json`` is machine-readable and exact (the vertices as computed); the pictures beside it
(curve.svg, curve.png, tone.png, stages.png) are :mod:`chitrakar.output.pictures`. Every file is
written to a temporary file in the output directory and renamed into place, so a reader never
sees half a file and an interrupted run leaves the previous files intact.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._fileio import atomic_write, load_json, read_input
from .._version import __version__
from ..params import MAX_POINTS
from .outdir import settled_path
from .portrait import Portrait

CURVE_FORMAT = "chitrakar-curve"
CURVE_VERSION = 1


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
        "score": None if portrait.tone_ssim is None else portrait.tone_ssim.as_dict(),
        "face_score": None if portrait.face_ssim is None else portrait.face_ssim.as_dict(),
        "face_box": None if portrait.face_box is None else list(portrait.face_box),
        "framing": None if portrait.framing is None else portrait.framing.as_dict(),
        "likeness": None if portrait.face_likeness is None else portrait.face_likeness.as_dict(),
        "skin": None if portrait.skin is None else portrait.skin.as_dict(),
        # --draw-time: the time asked, the points chosen and the planned time (null: --points)
        "draw_time": portrait.draw_time,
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


def write_outputs(
    portrait: Portrait, outdir: Path, *, command: list[str] | None = None, stages: bool = True
) -> list[Path]:
    """Write all output files of ``portrait`` into ``outdir``; return their paths."""
    from .pictures import write_pictures

    pictures = write_pictures(portrait, outdir, stages=stages)
    return [write_curve_json(portrait, outdir, command), *pictures]


def write_curve_json(portrait: Portrait, outdir: Path, command: list[str] | None = None) -> Path:
    """Write ``curve.json`` (the curve and everything about how it was made)."""
    text = json.dumps(curve_document(portrait, command), separators=(",", ":"))
    path = Path(outdir) / "curve.json"
    atomic_write(path, lambda f: f.write(text.encode()))
    return path


#: The largest frame side a curve file may declare, px (the pipeline's working images are far
#: smaller; this only keeps a damaged file from sizing a drawing to nothing).
MAX_FRAME_PX = 100_000

#: The most vertices a curve file may hold: twice the most points a portrait has
#: (:data:`chitrakar.params.MAX_POINTS`), refused before the planner's work (docs/decisions.md).
MAX_CURVE_VERTICES = 2 * MAX_POINTS

#: The ``version`` values of ``curve.json`` this reads.
CURVE_VERSIONS_READ = (CURVE_VERSION,)


@dataclass(frozen=True)
class CurveFile:
    """A ``curve.json`` read back and checked: the curve's geometry and the whole record.

    Attributes
    ----------
    vertices : (N, 2) float64 ndarray
        3 to :data:`MAX_CURVE_VERTICES`, each inside the frame (not yet checked simple: the
        drawing planner does that).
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

    @property
    def drawing_mm(self) -> tuple[float | None, float | None]:
        """The size and the pen (mm) the curve was made for (``drawing.size_mm`` and
        ``pen_mm``: ``portrait --size`` and ``--pen``), each None where the file records none
        or one ``portrait`` would not take (a damaged file is planned at the configured size).
        """
        from ..errors import ParameterError
        from ..params import OPTIONS

        drawing = self.doc.get("drawing")
        record = drawing if isinstance(drawing, dict) else {}
        out: list[float | None] = []
        for key in ("size_mm", "pen_mm"):
            value = record.get(key)
            if isinstance(value, bool) or not isinstance(value, int | float):
                out.append(None)
                continue
            try:
                OPTIONS[key].check(float(value))
            except ParameterError:
                out.append(None)
                continue
            out.append(float(value))
        size, pen = out
        if size is not None and pen is not None and pen > 0.1 * size:
            pen = None  # portrait's own rule: a pen of at most a tenth of the size
        return size, pen


def read_curve(
    path: Path | str, *, text: str | bytes | None = None, label: str | None = None
) -> CurveFile:
    """Read a ``curve.json`` (the only reader of the format): parsed, format and geometry checked.

    Strict: a known ``version`` (:data:`CURVE_VERSIONS_READ`), whole-number ``width`` and
    ``height``, and ``vertices`` a list of at most :data:`MAX_CURVE_VERTICES` ``[x, y]`` pairs
    of finite numbers (not strings, not booleans) inside the ``width`` x ``height`` frame. The
    file is read as :func:`chitrakar._fileio.read_input` reads (a regular file of at most
    ``READ_LIMITS["curve"]`` bytes) and parsed by :func:`chitrakar._fileio.load_json`.

    Parameters
    ----------
    path : path
        The file; with ``text`` given, only its name for messages.
    text : str or bytes, optional
        The file's content, already read (standard input).
    label : str, optional
        How messages name the file (default: ``path``).

    Raises
    ------
    InputImageError
        No such file, not a regular file, too large, not readable JSON, not a chitrakar curve,
        a version this does not read, or a missing or malformed ``width``, ``height`` or
        ``vertices``: one line naming the file.
    """
    from ..errors import InputImageError

    label = str(path) if label is None else label
    if text is None:
        text = read_input(Path(path), "curve", error=InputImageError, label=label)
    data = text.encode("utf-8", "surrogateescape") if isinstance(text, str) else text
    # every vertex is an array: more arrays than that many vertices is refused unparsed
    if data.count(b"[") > MAX_CURVE_VERTICES + _OTHER_ARRAYS:
        raise InputImageError(
            f"{label}: more than {MAX_CURVE_VERTICES:,} vertices, the most a curve file may hold"
        )
    doc = load_json(data, label, error=InputImageError, what="curve.json")
    if not isinstance(doc, dict) or doc.get("format") != CURVE_FORMAT:
        raise InputImageError(f"{label}: not a chitrakar curve file (format {CURVE_FORMAT})")
    _check_version(doc.get("version"), label)
    vertices, width, height = _curve_geometry(doc, label)
    return CurveFile(vertices, width, height, doc, label)


#: Arrays a curve file holds beside its vertices (boxes, sizes, the command, ...), at most.
_OTHER_ARRAYS = 10_000


def _check_version(version: object, label: str) -> None:
    from ..errors import InputImageError

    read = ", ".join(str(v) for v in CURVE_VERSIONS_READ)
    if isinstance(version, int) and not isinstance(version, bool):
        if version in CURVE_VERSIONS_READ:
            return
        if version > max(CURVE_VERSIONS_READ):
            raise InputImageError(
                f"{label}: curve.json version {version} is newer than this chitrakar "
                f"{__version__} reads (version {read}); update chitrakar"
            )
    raise InputImageError(
        f"{label}: unknown curve.json version {_brief(version)} (this reads version {read})"
    )


def _brief(value: object) -> str:
    """A value as a message shows it: escaped (no raw control characters), at most 60 long."""
    text = ascii(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _curve_geometry(doc: dict[str, Any], label: str) -> tuple[np.ndarray, int, int]:
    """The checked vertices and frame of a curve.json document (see :func:`read_curve`)."""
    from ..errors import InputImageError

    frame = []
    for key in ("width", "height"):
        value = doc.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_FRAME_PX:
            raise InputImageError(
                f"{label}: {key!r} must be a whole number of pixels in 1..{MAX_FRAME_PX:,}, "
                f"got {_brief(value)}"
            )
        frame.append(value)
    width, height = frame
    raw = doc.get("vertices")
    if not isinstance(raw, list):
        raise InputImageError(f"{label}: the curve's vertices are not a list of [x, y] numbers")
    if len(raw) < 3:
        raise InputImageError(
            f"{label}: a closed curve needs at least 3 vertices, this one has {len(raw)}"
        )
    if len(raw) > MAX_CURVE_VERTICES:
        raise InputImageError(
            f"{label}: {len(raw):,} vertices, more than the {MAX_CURVE_VERTICES:,} a curve file "
            "may hold"
        )
    numbers = (int, float)  # exactly: a bool is not a coordinate, nor is a string
    if not all(
        type(p) is list and len(p) == 2 and type(p[0]) in numbers and type(p[1]) in numbers
        for p in raw
    ):
        k, pair = next(
            (k, p)
            for k, p in enumerate(raw)
            if not (type(p) is list and len(p) == 2 and all(type(x) in numbers for x in p))
        )
        raise InputImageError(
            f"{label}: the curve's vertices must be [x, y] pairs of numbers; vertex {k} is "
            f"{_brief(pair)}"
        )
    try:
        vertices = np.asarray(raw, dtype=np.float64)
        bad = ~np.isfinite(vertices).all(axis=1)
        infinite = int(np.argmax(bad)) if bad.any() else None
    except OverflowError:  # an integer beyond any float
        infinite = next(k for k, p in enumerate(raw) if _huge(p))
    if infinite is not None:
        raise InputImageError(
            f"{label}: vertex {infinite} of the curve is not finite: {_brief(raw[infinite])}"
        )
    x, y = vertices[:, 0], vertices[:, 1]
    outside = (x < 0) | (x > width) | (y < 0) | (y > height)
    if outside.any():
        k = int(np.argmax(outside))
        raise InputImageError(
            f"{label}: vertex {k} at ({_brief(raw[k][0])}, {_brief(raw[k][1])}) px lies outside "
            f"the curve's {width} x {height} px frame"
        )
    return vertices, width, height


def _huge(pair: list[Any]) -> bool:
    """An [x, y] pair holding an integer too large for a float."""
    try:
        np.asarray(pair, dtype=np.float64)
    except OverflowError:
        return True
    return False
