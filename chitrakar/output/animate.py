"""The time-lapse: the line drawn as the machine draws it, in its order and at its pace, as a
GIF or an MP4 (``chitrakar animate``, the Studio's "Download time-lapse").

The front door is :func:`animation_frames`: a :class:`Timeline` (the path the machine
travels, in the curve's pixel frame, and the planned time at which each vertex is reached:
:func:`timeline_from_plan` makes one from a :class:`~chitrakar.machine.plan.MotionPlan`) and
:class:`AnimationSettings` in, greyscale frames out, one at a time. The frames are drawn on
one canvas (each adds the stretch of line the pen travelled since the previous one), so memory
stays bounded by a few frames whatever the duration; :func:`write_animation` streams them into
the encoder and renames the finished file into place. GIF is written here with Pillow (the
default install); MP4 through the ``ffmpeg`` that the imageio-ffmpeg wheel bundles (the
``video`` extra), never a system one.
"""

from __future__ import annotations

import errno
import math
import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

import numpy as np
from PIL import Image, ImageChops, ImageDraw

from ..errors import ChitrakarError, MissingDependencyError, OutputError
from ..machine.plan import paused_clock
from .render import render_curve

if TYPE_CHECKING:
    from ..machine.place import Placement
    from ..machine.plan import MotionPlan

#: The file suffixes a time-lapse is written as, and their formats.
FORMATS = {".gif": "gif", ".mp4": "mp4"}
#: How long the finished drawing is held at the end (at most a fifth of the duration).
HOLD_S = 2.0
#: The limits of the settings: a frame rate a GIF can keep (its delays are in hundredths of a
#: second, and browsers slow any delay under 2 to 10), and a bound on the frames made.
MAX_FPS = 50.0
MAX_DURATION_S = 600.0
MIN_LONG_SIDE, MAX_LONG_SIDE = 64, 4096
#: What the MP4 needs: the extra that brings imageio-ffmpeg (and its bundled ffmpeg).
VIDEO_EXTRA = "pip install 'chitrakar[video]'"
_SS = 2  # supersampling, as output.render draws the still picture
#: The fewest characters of a caption cut short with an ellipsis ("U…" says nothing).
CAPTION_KEPT = 6


@dataclass(frozen=True)
class Timeline:
    """The line as the machine draws it.

    Attributes
    ----------
    path : (M, 2) ndarray
        The vertices in the order they are drawn, ``(x, y)`` pixels of the ``width`` x
        ``height`` frame (y down); a closed curve ends where it starts.
    times : (M,) ndarray
        The planned time (s) at which each vertex is reached: 0 first, never decreasing.
    width, height : int
        The frame.
    pen_px : float
        The pen's width in pixels of the frame.
    """

    path: np.ndarray
    times: np.ndarray
    width: int
    height: int
    pen_px: float

    def __post_init__(self) -> None:
        path, times = np.asarray(self.path, float), np.asarray(self.times, float)
        if path.ndim != 2 or path.shape[1] != 2 or len(path) < 2 or len(times) != len(path):
            raise ChitrakarError(
                f"a timeline needs at least 2 (x, y) vertices and a time for each, got "
                f"{path.shape} vertices and {times.shape} times"
            )
        if not (np.isfinite(path).all() and np.isfinite(times).all()):
            raise ChitrakarError("a timeline's vertices and times must be finite")
        if times[0] != 0 or (np.diff(times) < 0).any():
            raise ChitrakarError("a timeline's times must start at 0 and never decrease")
        if not (self.width >= 1 and self.height >= 1 and self.pen_px > 0):
            raise ChitrakarError(
                f"a timeline needs a frame of at least 1 x 1 px and a pen wider than 0, got "
                f"{self.width} x {self.height} px and {self.pen_px} px"
            )
        object.__setattr__(self, "path", path)
        object.__setattr__(self, "times", times)

    @property
    def total_s(self) -> float:
        """The planned time of the whole line."""
        return float(self.times[-1])


def timeline_from_plan(
    plan: MotionPlan,
    placement: Placement,
    width: int,
    height: int,
    *,
    pen_mm: float,
    pauses: Sequence[tuple[int, float]] = (),
) -> Timeline:
    """The planned motion as a :class:`Timeline` in the curve's pixel frame.

    ``plan.path`` is on the sheet (metres, y up), placed by ``placement`` from a ``width`` x
    ``height`` px frame (:func:`chitrakar.machine.place.to_sheet`); this is that placing undone,
    with the time at which the plan reaches each vertex (the sum of ``plan.times`` before it),
    and a ``pen_mm`` pen at the scale the drawing was placed at. Only the plan's public
    ``path`` and ``times`` are read. ``pauses`` (``(vertex, seconds)``, a drawing job's
    :attr:`~chitrakar.machine.job.DrawingJob.pauses`) hold the pen at a vertex that long (a
    touch-down, a lift, the travel: :func:`chitrakar.machine.plan.paused_clock`), so that the
    clock ends at the planned time ``plan`` prints.
    """
    (cx, cy), scale = placement.centre, placement.scale
    sheet = np.asarray(plan.path, float)[:, :2]
    path = np.column_stack(
        [(sheet[:, 0] - cx) / scale + width / 2, height / 2 - (sheet[:, 1] - cy) / scale]
    )
    at, times = paused_clock(plan.times, pauses)
    return Timeline(path[at], times, width, height, pen_mm / 1000.0 / scale)


def drawn_with(doc: dict[str, Any]) -> tuple[float, float]:
    """The size and pen (mm) a curve was made for: its ``drawing`` record (``curve.json``),
    else its ``params``, else the portrait's defaults.

    Raises
    ------
    ChitrakarError
        A size or pen out of :class:`chitrakar.params.PortraitParams`' ranges.
    """
    from ..params import PortraitParams

    drawing = doc.get("drawing") if isinstance(doc.get("drawing"), dict) else None
    params = doc.get("params") if isinstance(doc.get("params"), dict) else None
    record = drawing or params or {}

    def number(key: str, default: float) -> float:
        value = record.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int | float):
            return default
        return float(value)

    drawn = PortraitParams(
        size_mm=number("size_mm", PortraitParams.size_mm),
        pen_mm=number("pen_mm", PortraitParams.pen_mm),
    )
    try:
        drawn.validate()
    except ChitrakarError as exc:
        raise ChitrakarError(f"the curve's drawing record is not one: {exc.render()}") from None
    return drawn.size_mm, drawn.pen_mm


@dataclass(frozen=True)
class AnimationSettings:
    """How the time-lapse is made.

    ``duration_s`` is the whole video, the finished drawing's hold (:data:`HOLD_S`, at most a
    fifth of it) included; ``long_side_px`` the drawing's long side (the frame adds a strip
    below it for the clock); ``caption`` is written beside the clock (the device, say).
    """

    duration_s: float = 20.0
    fps: float = 30.0
    long_side_px: int = 1080
    caption: str = ""
    clock: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and 0 < self.duration_s <= MAX_DURATION_S):
            raise ChitrakarError(
                f"duration must be more than 0 and at most {MAX_DURATION_S:g} s, "
                f"got {self.duration_s:g} s",
                param="duration",
            )
        if not (math.isfinite(self.fps) and 1 <= self.fps <= MAX_FPS):
            raise ChitrakarError(
                f"fps must be between 1 and {MAX_FPS:g}, got {self.fps:g}", param="fps"
            )
        if not MIN_LONG_SIDE <= self.long_side_px <= MAX_LONG_SIDE:
            raise ChitrakarError(
                f"resolution must be between {MIN_LONG_SIDE} and {MAX_LONG_SIDE} px, got "
                f"{self.long_side_px} px",
                param="resolution",
            )
        if self.frames < 2:
            raise ChitrakarError(
                f"duration x fps must make at least 2 frames, got {self.frames}",
                param="duration",
            )

    @property
    def frames(self) -> int:
        """How many frames the video has: ``duration_s x fps``, rounded."""
        return round(self.duration_s * self.fps)

    @property
    def hold_frames(self) -> int:
        """The frames at the end that hold the finished drawing."""
        return min(round(HOLD_S * self.fps), self.frames // 5)


@dataclass(frozen=True)
class FrameLayout:
    """Where a frame's parts go: the drawing (``drawing_size``) at its top left, the clock's
    strip below it, the whole ``size`` even both ways (H.264's 4:2:0 colour needs it)."""

    size: tuple[int, int]
    drawing_size: tuple[int, int]
    scale: float  # frame pixels per curve pixel
    strip: int  # the clock strip's height (0: no clock)


def frame_layout(timeline: Timeline, settings: AnimationSettings) -> FrameLayout:
    """The frame's size and the drawing's place in it."""
    scale = settings.long_side_px / max(timeline.width, timeline.height)
    w, h = max(1, round(timeline.width * scale)), max(1, round(timeline.height * scale))
    strip = max(24, round(settings.long_side_px / 28)) if settings.clock else 0
    return FrameLayout((w + w % 2, h + strip + (h + strip) % 2), (w, h), scale, strip)


def whole_seconds(seconds: float) -> int:
    """``seconds`` to the nearest second, half up (as the Studio's pages say every time, with
    JavaScript's ``Math.round``), never below 0.

    >>> whole_seconds(4.55), whole_seconds(13.99), whole_seconds(2.5), whole_seconds(-0.2)
    (5, 14, 3, 0)
    """
    return max(0, math.floor(seconds + 0.5))


def clock_text(seconds: float, total: float) -> str:
    """``12:34 / 40:00`` (hours when the total has them: ``1:02:03 / 1:30:00``), each to the
    nearest second (:func:`whole_seconds`): the finished clock says the planned time as
    ``plan`` prints it, rounded to the second (4.55 s ends at ``0:05``, not ``0:04``), as the
    Studio's preview clock and its words do.

    >>> clock_text(754.4, 2400)
    '12:34 / 40:00'
    >>> clock_text(3723, 5400)
    '1:02:03 / 1:30:00'
    >>> clock_text(4.55, 4.55)
    '0:05 / 0:05'
    """
    hours = whole_seconds(total) >= 3600

    def text(s: float) -> str:
        m, sec = divmod(whole_seconds(s), 60)
        return f"{m // 60}:{m % 60:02d}:{sec:02d}" if hours else f"{m}:{sec:02d}"

    return f"{text(seconds)} / {text(total)}"


def fit_caption(caption: str, room: float, width_of: Callable[[str], float]) -> str:
    """``caption`` shortened to at most ``room`` wide (``width_of`` measures a text): whole
    clauses dropped from its end (``"UR5, 150 mm, 0.5 mm pen"`` becomes ``"UR5, 150 mm"``),
    then its first clause cut with an ellipsis, keeping :data:`CAPTION_KEPT` characters at
    least; ``""`` where not even that fits.

    >>> fit_caption("UR5, 150 mm, 0.5 mm pen", 11, len)
    'UR5, 150 mm'
    >>> fit_caption("Universal Robots UR5, 150 mm", 9, len), fit_caption("Universal", 5, len)
    ('Universa…', '')
    """
    if width_of(caption) <= room:
        return caption
    clauses = caption.split(", ")
    for k in range(len(clauses) - 1, 0, -1):
        if width_of(", ".join(clauses[:k])) <= room:
            return ", ".join(clauses[:k])
    first = clauses[0]
    for k in range(len(first) - 1, CAPTION_KEPT - 1, -1):
        if width_of(first[:k].rstrip() + "…") <= room:
            return first[:k].rstrip() + "…"
    return ""


def animation_frames(timeline: Timeline, settings: AnimationSettings) -> Iterator[Image.Image]:
    """The time-lapse's frames, greyscale (``"L"``), each made when it is asked for (one image,
    changed in place: copy a frame to keep it).

    Frame ``k`` of the ``n`` drawing frames shows the line as far as the pen has got at the
    planned time ``k / (n - 1)`` of the whole (the first: nothing yet; the pen's place inside
    a segment interpolated), at the pen's width, on one canvas that each frame adds to; then
    the finished drawing is held (:attr:`AnimationSettings.hold_frames`). The last frames are
    the still picture itself (:func:`chitrakar.output.render.render_curve` of the path at the
    pen's width), and no frame has ink where it has none, so the ink only grows. With
    ``settings.clock`` a strip below the drawing shows the planned time (:func:`clock_text`)
    and the caption.

    Examples
    --------
    >>> square = np.array([[10, 10], [90, 10], [90, 90], [10, 90], [10, 10]], float)
    >>> line = Timeline(square, np.arange(5.0), 100, 100, pen_px=2.0)
    >>> settings = AnimationSettings(duration_s=2, fps=10, long_side_px=100)
    >>> sizes = [frame.size for frame in animation_frames(line, settings)]
    >>> len(sizes), sizes[0]  # the drawing's 100 x 100 px and the clock's strip
    (20, (100, 124))
    """
    layout = frame_layout(timeline, settings)
    w, h = layout.drawing_size
    if _closed(timeline.path):
        full = render_curve(
            timeline.path[:-1],
            timeline.width,
            timeline.height,
            scale=layout.scale,
            line_px=timeline.pen_px * layout.scale,
        )
    else:  # render_curve closes the ring: an open path is drawn by the pen itself
        full = _open_line(timeline, layout)
    canvas = Image.new("L", (w * _SS, h * _SS), 255)
    pen = _Pen(timeline, canvas, (w * _SS / timeline.width, h * _SS / timeline.height), layout)
    frame = Image.new("L", layout.size, 255)
    total, drawing = timeline.total_s, settings.frames - settings.hold_frames
    clock = _Clock(frame, layout, settings.caption, total) if settings.clock else None
    for k in range(settings.frames):
        t = total if k >= drawing - 1 else total * k / (drawing - 1)
        if t >= total:
            frame.paste(full, (0, 0))
        elif (box := pen.draw_to(t)) is not None:
            # only the box the new piece touched is reduced; and only the line's own pixels
            # take ink (a piece's round end never reaches past the still picture's line)
            x0, y0, x1, y1 = box
            fine = canvas.crop((x0 * _SS, y0 * _SS, x1 * _SS, y1 * _SS)).reduce(_SS)
            frame.paste(ImageChops.lighter(fine, full.crop(box)), box[:2])
        if clock is not None:
            clock.show(t, total)
        yield frame


def _closed(path: np.ndarray) -> bool:
    return len(path) > 3 and bool(np.array_equal(path[0], path[-1]))


def _open_line(timeline: Timeline, layout: FrameLayout) -> Image.Image:
    """The still picture of an open path (render_curve draws closed rings)."""
    w, h = layout.drawing_size
    canvas = Image.new("L", (w * _SS, h * _SS), 255)
    pen = _Pen(timeline, canvas, (w * _SS / timeline.width, h * _SS / timeline.height), layout)
    pen.draw_to(timeline.total_s)
    return canvas.reduce(_SS)


class _Pen:
    """Draws the path onto a supersampled canvas up to a time, from where it last stopped."""

    def __init__(
        self,
        timeline: Timeline,
        canvas: Image.Image,
        factor: tuple[float, float],
        layout: FrameLayout,
    ) -> None:
        self._path = timeline.path * factor
        self._times = timeline.times
        self._draw = ImageDraw.Draw(canvas)
        self._width = max(1, round(timeline.pen_px * layout.scale * _SS))
        self._size = layout.drawing_size
        self._reached = 0  # the last vertex drawn to
        self._at = self._path[0]  # where the pen is (inside the segment after it)

    def draw_to(self, t: float) -> tuple[int, int, int, int] | None:
        """Add the line the pen travels until the planned time ``t``; the box of frame
        pixels (not supersampled) it may have touched, or None if it drew nothing."""
        times, path = self._times, self._path
        last = len(path) - 1
        j = min(int(np.searchsorted(times, t, side="right")) - 1, last)
        if j < self._reached:
            return None
        points = np.vstack([self._at, path[self._reached + 1 : j + 1]])
        if j < last and times[j + 1] > times[j]:
            share = (t - times[j]) / (times[j + 1] - times[j])
            points = np.vstack([points, path[j] + share * (path[j + 1] - path[j])])
        if (points == points[0]).all():
            return None  # the pen has not moved: no dot before it does
        self._draw.line(points.ravel().tolist(), fill=0, width=self._width, joint="curve")
        if self._width > 2:  # the round pen where this piece meets the previous one
            (x, y), r = points[0], (self._width - 1) / 2
            self._draw.ellipse((x - r, y - r, x + r, y + r), fill=0)
        self._reached, self._at = j, points[-1]
        reach = self._width / 2 + 2  # the line's half width, and Pillow's rounding
        lo = np.floor((points.min(axis=0) - reach) / _SS).astype(int)
        hi = np.ceil((points.max(axis=0) + reach) / _SS).astype(int)
        x0, y0 = np.maximum(lo, 0)
        x1, y1 = np.minimum(hi, self._size)
        return (int(x0), int(y0), int(x1), int(y1)) if x1 > x0 and y1 > y0 else None


class _Clock:
    """The strip below the drawing: the caption on the left, the planned time on the right.

    The clock always fits (its font shrinks in a narrow frame); the caption takes what room
    the widest clock leaves, shortened to fit (:func:`fit_caption`), or is left out.
    """

    def __init__(self, frame: Image.Image, layout: FrameLayout, caption: str, total: float) -> None:
        from PIL import ImageFont

        self._draw = ImageDraw.Draw(frame)
        top, width = layout.drawing_size[1], layout.size[0]
        size = max(10, round(layout.strip * 0.55))
        # the widest the clock gets: every digit its widest (the font's digits differ)
        widest = clock_text(total, total)
        while True:
            self._font = ImageFont.load_default(size=size)
            self._pad = max(2, min(size // 2, width // 32))
            digit = max("0123456789", key=lambda d: self._draw.textlength(d, font=self._font))
            clock_w = self._draw.textlength(
                "".join(digit if c.isdigit() else c for c in widest), font=self._font
            )
            if clock_w <= width - 2 * self._pad or size <= 6:
                break
            size -= 1
        self._y = top + (layout.strip - size) // 2
        self._right = width - self._pad
        self._shown: tuple[float, float, float, float] | None = None
        self._draw.line((0, top, width, top), fill=224, width=1)
        room = self._right - clock_w - self._pad - 2 * self._pad  # a gap before the clock
        caption = fit_caption(caption, room, lambda t: self._draw.textlength(t, font=self._font))
        if caption:  # drawn once: only the time changes
            self._draw.text((self._pad, self._y), caption, fill=96, font=self._font)

    def show(self, t: float, total: float) -> None:
        text = clock_text(t, total)
        at = (self._right - self._draw.textlength(text, font=self._font), self._y)
        if self._shown is not None:
            self._draw.rectangle(self._shown, fill=255)
        self._shown = self._draw.textbbox(at, text, font=self._font)
        self._draw.text(at, text, fill=0, font=self._font)


# -- the file ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class AnimationReport:
    """What :func:`write_animation` wrote."""

    path: Path
    fmt: str
    frames: int
    size: tuple[int, int]
    duration_s: float
    planned_s: float
    bytes: int


def animation_format(path: Path) -> str:
    """The format ``path``'s suffix names (``gif`` or ``mp4``), or a one-line error.

    >>> animation_format(Path("drawing.MP4"))
    'mp4'
    """
    fmt = FORMATS.get(Path(path).suffix.lower())
    if fmt is None:
        raise ChitrakarError(
            f"{path}: a time-lapse is written as {' or '.join(FORMATS)}, not "
            f"{Path(path).suffix or 'a file without a suffix'}",
            param="out",
        )
    return fmt


def check_encoder(fmt: str) -> None:
    """Refuse, before any work, a format whose encoder is not installed (MP4 needs the
    ``video`` extra; GIF needs nothing more)."""
    if fmt == "mp4" and not encoder_available(fmt):
        raise MissingDependencyError(
            "writing an MP4 needs imageio-ffmpeg (its wheel bundles ffmpeg): "
            f"{VIDEO_EXTRA}, or write a .gif"
        )


def encoder_available(fmt: str) -> bool:
    """Whether this install can write ``fmt``."""
    if fmt != "mp4":
        return fmt in FORMATS.values()
    import importlib.util

    return importlib.util.find_spec("imageio_ffmpeg") is not None


def write_animation(
    path: Path,
    timeline: Timeline,
    settings: AnimationSettings,
    *,
    on_frame: Callable[[int], None] | None = None,
) -> AnimationReport:
    """Write the time-lapse of ``timeline`` to ``path`` (``.gif`` or ``.mp4``), atomically.

    The frames (:func:`animation_frames`) are streamed into the encoder, one at a time, and
    written to a temp file beside ``path`` that replaces it once complete; ``path``'s folder
    must exist (nothing is made). ``on_frame(k)`` is called after frame ``k`` is encoded.

    Raises
    ------
    ChitrakarError
        A suffix that is not ``.gif`` or ``.mp4``.
    MissingDependencyError
        An MP4 without imageio-ffmpeg.
    OutputError
        ``path`` cannot be written (:func:`chitrakar._fileio.check_output_file`, no
        permission, disk full, a folder that went away); ``path`` is left as it was.
    """
    path = Path(path)
    fmt = animation_format(path)
    check_encoder(fmt)
    layout = frame_layout(timeline, settings)
    frames = animation_frames(timeline, settings)
    with _staged(path) as (handle, tmp):
        if fmt == "gif":
            _write_gif(handle, frames, layout.size, settings, on_frame)
        else:
            handle.close()  # ffmpeg writes the file by its name
            _write_mp4(tmp, path, frames, layout.size, settings, on_frame)
    return AnimationReport(
        path,
        fmt,
        settings.frames,
        layout.size,
        settings.frames / settings.fps,
        timeline.total_s,
        path.stat().st_size,
    )


@contextmanager
def _staged(path: Path) -> Iterator[tuple[BinaryIO, Path]]:
    """A temp file beside ``path`` (open, and its name) that replaces ``path`` when the block
    ends well and is removed when it does not."""
    from .._fileio import WRITE_ERRNOS, check_output_file, fresh_file

    check_output_file(path)
    try:
        fd, tmp = fresh_file(path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
    handle: BinaryIO = os.fdopen(fd, "wb")
    try:
        yield handle, tmp
        if handle.closed:
            handle = open(tmp, "rb+")  # ffmpeg wrote it by name: flushed to disk below
        handle.flush()
        os.fsync(handle.fileno())
        handle.close()
        os.replace(tmp, path)
    except BaseException as exc:
        handle.close()
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError) and exc.errno in WRITE_ERRNOS | {errno.ENOENT}:
            raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
        raise


# GIF: a grey palette with one transparent index, each frame only the box that changed (its
# unchanged pixels transparent), written as it comes: Pillow's own writer keeps every frame.
#: The palette index left transparent; the grey of that level is drawn as white instead.
_TRANSPARENT = 254
_GIF_PALETTE = bytes(v for g in range(256) for v in (g, g, g))
_NOT_TRANSPARENT = [v if v != _TRANSPARENT else 255 for v in range(256)]
_UNCHANGED = [255] + [0] * 255  # a difference of 0 -> the mask of pixels left as they were


def _gif_delays(frames: int, fps: float) -> Iterator[int]:
    """Each frame's delay in hundredths of a second, rounded so that the sum keeps time."""
    for k in range(frames):
        yield round(100 * (k + 1) / fps) - round(100 * k / fps)


def _write_gif(
    handle: BinaryIO,
    frames: Iterator[Image.Image],
    size: tuple[int, int],
    settings: AnimationSettings,
    on_frame: Callable[[int], None] | None,
) -> None:
    from PIL import GifImagePlugin

    w, h = size
    # GIF89a, the logical screen with a 256-entry global colour table, looping for ever
    handle.write(b"GIF89a" + w.to_bytes(2, "little") + h.to_bytes(2, "little") + b"\xf7\x00\x00")
    handle.write(_GIF_PALETTE)
    handle.write(b"!\xff\x0bNETSCAPE2.0\x03\x01\x00\x00\x00")
    previous: Image.Image | None = None
    delays = _gif_delays(settings.frames, settings.fps)
    for k, (frame, delay) in enumerate(zip(frames, delays, strict=True)):
        params: dict[str, Any] = {"duration": delay * 10, "disposal": 1}
        if previous is None:
            box = (0, 0, w, h)
            part = frame.point(_NOT_TRANSPARENT)
        else:
            # nothing changed: one transparent pixel carries the delay
            box = ImageChops.difference(previous, frame).getbbox() or (0, 0, 1, 1)
            part = frame.crop(box).point(_NOT_TRANSPARENT)
            same = ImageChops.difference(previous.crop(box), frame.crop(box))
            part.paste(_TRANSPARENT, mask=same.point(_UNCHANGED, "1"))
            params["transparency"] = _TRANSPARENT
        for chunk in GifImagePlugin.getdata(part, offset=box[:2], **params):
            handle.write(chunk)
        previous = frame.copy()  # the frames come on one canvas, changed in place
        if on_frame is not None:
            on_frame(k)
    handle.write(b";")


def _write_mp4(
    tmp: Path,
    path: Path,
    frames: Iterator[Image.Image],
    size: tuple[int, int],
    settings: AnimationSettings,
    on_frame: Callable[[int], None] | None,
) -> None:
    """H.264 by the ffmpeg of the imageio-ffmpeg wheel, the raw frames piped in (its own
    writer leaves its pipes open); ffmpeg's messages go to a file, never filling a pipe."""
    import subprocess
    import tempfile
    from fractions import Fraction

    import imageio_ffmpeg

    w, h = size
    command = [
        imageio_ffmpeg.get_ffmpeg_exe(),
        *("-hide_banner", "-nostdin", "-loglevel", "error", "-y"),
        *("-f", "rawvideo", "-pix_fmt", "gray", "-s", f"{w}x{h}"),
        *("-r", str(Fraction(settings.fps).limit_denominator(1001)), "-i", "pipe:0", "-an"),
        # ultrafast: a third of veryfast's time here, twice its size (1.4 MB for 20 s of a
        # 10,000-point portrait at 1080 px); 4:2:0 for every player
        *("-c:v", "libx264", "-preset", "ultrafast", "-crf", "15", "-pix_fmt", "yuv420p"),
        *("-movflags", "+faststart", "-f", "mp4", str(tmp)),
    ]
    with tempfile.TemporaryFile() as said:
        # a session of its own: Ctrl-C reaches this process, which stops ffmpeg itself
        ffmpeg = subprocess.Popen(
            command,
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=said,
            start_new_session=True,
        )
        assert ffmpeg.stdin is not None
        try:
            try:
                for k, frame in enumerate(frames):
                    ffmpeg.stdin.write(frame.tobytes())
                    if on_frame is not None:
                        on_frame(k)
            finally:
                ffmpeg.stdin.close()
        except BrokenPipeError:
            pass  # ffmpeg ended early: its status and message say why, below
        except BaseException:
            ffmpeg.kill()
            ffmpeg.wait()
            raise
        if ffmpeg.wait() != 0:
            said.seek(0)
            message = said.read().decode("utf-8", "replace").strip()
            first = message.splitlines()[0] if message else f"exit status {ffmpeg.returncode}"
            raise OutputError(f"cannot write {path}: ffmpeg failed ({first})")
