"""A Studio job's parts that run outside the store: what a person chooses (:class:`JobParams`),
the upload check (:func:`check_photo`), and the job process itself (:func:`run_job`).

The store that keeps the jobs, one folder and one process each, is :mod:`chitrakar.web.store`.
"""

from __future__ import annotations

import ctypes
import dataclasses
import io
import os
import re
import signal
import threading
import traceback
import unicodedata
import warnings
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from PIL import Image

from ..errors import ChitrakarError, InputImageError, MissingDependencyError, ParameterError
from ..machine.config import DrawingConfig
from ..params import (
    MIN_POINTS,
    MIN_SIDE,
    OPTIONS,
    STUDIO_MAX_POINTS,
    STUDIO_MAX_VARIANTS,
    Option,
    PortraitParams,
)
from ..params import label as table_label
from ..photo import capture
from ..photo.camera import photo_from_bytes

#: The largest photo accepted, in bytes (checked before and while the upload is read).
MAX_UPLOAD_BYTES = 25 * 2**20
#: Photo formats accepted (Pillow's names, decided from the content) and the suffix stored.
PHOTO_FORMATS = {
    "JPEG": "jpg",
    "MPO": "jpg",  # phones' JPEGs with a depth map or second frame
    "PNG": "png",
    "WEBP": "webp",
    "TIFF": "tif",
    "BMP": "bmp",
    "GIF": "gif",
    "PPM": "ppm",
}
MEDIA_TYPES = {
    "jpg": "image/jpeg",
    "png": "image/png",
    "webp": "image/webp",
    "tif": "image/tiff",
    "bmp": "image/bmp",
    "gif": "image/gif",
    "ppm": "image/x-portable-pixmap",
}
MAX_WORKING_SIZE = 4000
DEFAULT_VARIANTS = 6
#: The portrait parameters a job takes: those of the table with a label (the page offers
#: them), each with the web's tighter limits where it has them.
FORM_OPTIONS: dict[str, Option] = {
    name: row for name, row in OPTIONS.items() if row.label is not None
} | {
    "points": dataclasses.replace(
        OPTIONS["points"],
        high=STUDIO_MAX_POINTS,
        rule=f"must be between {MIN_POINTS} and {STUDIO_MAX_POINTS:,}",
    ),
    "max_size": dataclasses.replace(
        OPTIONS["max_size"],
        high=MAX_WORKING_SIZE,
        rule=f"must be between {MIN_SIDE} and {MAX_WORKING_SIZE} px",
    ),
}
#: The Studio's own fields' labels (the portrait parameters' are in the table).
LABELS = {"variants": "Variants", "draw_time_min": "How long can you sit? (min)"}
#: The times the form's "How long can you sit?" may ask for, minutes (the sizing refuses a
#: time the device cannot fill, naming its range: :func:`chitrakar.drawtime.size_to_time`).
DRAW_TIME_MIN = (0.5, 60.0)
#: The steps of the form's fractional fields (the page's spinners; any value in range is taken).
STEPS = {"contrast": 0.05, "white_cutoff": 0.01, "size_mm": 1.0, "pen_mm": 0.05}
#: Memory the Studio stays within (server, upload checks and job processes), MB, and what
#: each part takes at most, the worst photo under the limits counted (the measurements:
#: docs/decisions.md).
MEMORY_BOUND_MB = 2560
SERVER_MB = 300  # the server process itself, the pipeline and web stack loaded
DECODE_MB = 500  # one upload check
JOB_MB = 800  # one job process (prepare + variants, one worker)
#: Upload checks that decode at once; the others wait up to DECODE_WAIT_S ("busy, queued"),
#: then get 503 "busy".
DECODE_SLOTS = 1
DECODE_WAIT_S = 60.0
_DECODES = threading.BoundedSemaphore(DECODE_SLOTS)
#: What decoding a photo takes at its peak, bytes a pixel its header declares, by format:
#: Pillow's WebP decoder holds the whole picture several times over (16.1 bytes a pixel
#: measured), the others at most 4.9 (RGBA PNG and TIFF; the measurements: docs/studio.md).
#: A photo whose decode would not fit in :data:`DECODE_MB` is refused from its header, before
#: a pixel is decoded.
DECODE_BYTES_PER_PIXEL = {"WEBP": 17}
DECODE_BYTES_OTHERWISE = 6
#: The working size the upload check decodes at: it needs the decoder's errors, not pixels
#: (a working image of 4,000 px would cost the check 600 MB more).
CHECK_SIZE = MIN_SIDE
#: What a person can do about each kind of error, shown under the message.
HINTS = {
    "SegmentationError": (
        "Try another photo in which one person is clearly visible (head and shoulders, "
        "facing the camera), or tick 'No person detection' under More options."
    ),
    "NoFaceError": "Take the photo again, facing the camera, or choose another photo.",
    "InputImageError": "Try another photo file (JPEG or PNG, at least 32 pixels a side).",
    "ParameterError": "Try fewer points or a larger working size.",
    "GeometryError": "Try more points.",
    "interrupted": "Generate again: the job's photo and settings are still in the form.",
    "cancelled": "Generate again when you are ready: the photo and settings are still here.",
    "killed": (
        "The job's process was ended from outside (killed, or out of memory); try again, "
        "with fewer points or a smaller working size."
    ),
    "MissingDependency": (
        "This server lacks a part it needs for that choice (see the message); choose another "
        "option, or ask whoever runs the server to install it."
    ),
    "OutputError": "The server cannot write its files (disk full?); its log has the details.",
    "internal": "This is a bug in Chitrakar; the server's log has the details.",
}
#: What a shown file name may hold besides letters, marks and digits of any script (a name in
#: Devanagari or with accents stays readable): no controls, slashes or symbols that could be
#: read as markup or a path.
_SAFE_PUNCTUATION = frozenset("._ -")


class NotFound(ChitrakarError):
    """No such job, variant or file (HTTP 404)."""


class Conflict(ChitrakarError):
    """The job or robot is not in a state that allows this yet (HTTP 409)."""


class Busy(ChitrakarError):
    """No decoding slot came free in time, or too many jobs are waiting already (HTTP 503)."""


class TooLarge(InputImageError):
    """A photo whose decode would not fit in the Studio's memory bound (HTTP 413)."""


def default_max_jobs() -> int:
    """Job processes that fit in :data:`MEMORY_BOUND_MB` beside the server and the upload
    checks, at most one per core."""
    room = (MEMORY_BOUND_MB - SERVER_MB - DECODE_SLOTS * DECODE_MB) // JOB_MB
    return max(1, min(os.cpu_count() or 1, room))


@dataclass(frozen=True)
class JobParams:
    """What a person chooses for a job: how many variants, and the portrait parameters of
    :data:`FORM_OPTIONS` (with their defaults); the rest of :class:`PortraitParams` keeps its
    default. The API's form fields are these (:data:`chitrakar.web.forms.JobForm`).

    ``size_mm`` None is the server's drawing size (its ``[drawing] size``), which the store
    records in the job (:meth:`with_size`); the job's drawings are planned at its size.
    """

    points: int = OPTIONS["points"].default
    variants: int = DEFAULT_VARIANTS
    #: "How long can you sit?": the points are chosen so the drawing plans to it on the
    #: server's device (``--draw-time``), and ``points`` is not used; None: ``points``.
    draw_time_min: float | None = None
    max_size: int = OPTIONS["max_size"].default
    seed: int | None = OPTIONS["seed"].default
    segmenter: str = OPTIONS["segmenter"].default
    frame: str = OPTIONS["frame"].default
    person: int | None = OPTIONS["person"].default
    # More options: the artist's
    stippler: str = OPTIONS["stippler"].default
    contrast: float = OPTIONS["contrast"].default
    white_cutoff: float = OPTIONS["white_cutoff"].default
    importance: str = OPTIONS["importance"].default
    size_mm: float | None = None
    pen_mm: float = OPTIONS["pen_mm"].default
    # the looks (issue 29): auto spreads the variants over the styles
    style: str = OPTIONS["style"].default

    def portrait_params(self) -> PortraitParams:
        chosen = {name: getattr(self, name) for name in FORM_OPTIONS}
        if chosen["size_mm"] is None:  # not resolved (with_size): the table's default
            del chosen["size_mm"]
        return PortraitParams(**chosen)

    def with_size(self, size_mm: float | None) -> JobParams:
        """These parameters with ``size_mm`` as the size, unless one was chosen."""
        if self.size_mm is not None or size_mm is None:
            return self
        return dataclasses.replace(self, size_mm=float(size_mm))

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def validate(self) -> None:
        """Raise :class:`ParameterError` for values outside the web's or the library's range."""
        for name, row in FORM_OPTIONS.items():
            if name == "size_mm" and self.size_mm is None:
                continue  # the server's
            row.check(getattr(self, name))
        if not 1 <= self.variants <= STUDIO_MAX_VARIANTS:
            raise ParameterError(
                f"variants must be between 1 and {STUDIO_MAX_VARIANTS}, got {self.variants}",
                param="variants",
            )
        low, high = DRAW_TIME_MIN
        if self.draw_time_min is not None and not low <= self.draw_time_min <= high:
            raise ParameterError(
                f"draw time min must be between {low:g} and {high:g} minutes, "
                f"got {self.draw_time_min:g}",
                param="draw_time_min",
            )
        self.portrait_params().validate()

    def sizing(self, config: DrawingConfig | None) -> tuple[float, DrawingConfig] | None:
        """The draw time in seconds and the configuration it is planned with (``config`` at
        the job's size), for :func:`chitrakar.variants.make_variants`; None without one."""
        if self.draw_time_min is None or config is None:
            return None
        size = {"drawing": {"size_mm": self.size_mm}}
        return self.draw_time_min * 60.0, at_job_size(config, size)


def at_job_size(config: DrawingConfig, curve: dict[str, Any]) -> DrawingConfig:
    """The configuration a job's curve is planned with: the server's, at the size the curve
    was made for (its ``drawing.size_mm``: the job's "Size (mm)"); a curve that records none,
    or one out of the table's range, is planned at the server's own size. Whether it fits the
    sheet or paper is the placement's to say (:func:`chitrakar.machine.place.to_sheet`)."""
    drawing = curve.get("drawing")
    size = drawing.get("size_mm") if isinstance(drawing, dict) else None
    row = OPTIONS["size_mm"]
    if isinstance(size, bool) or not isinstance(size, int | float):
        return config
    try:
        row.check(float(size))
    except ParameterError:
        return config
    if abs(size / 1000.0 - config.drawing.size) < 1e-9:
        return config
    return dataclasses.replace(
        config, drawing=dataclasses.replace(config.drawing, size=size / 1000.0)
    )


def label(name: str) -> str:
    """How the Studio names parameter ``name`` (a job's field, or any of the table's)."""
    return LABELS.get(name) or table_label(name)


def message(error: ChitrakarError) -> str:
    """``error`` as the Studio says it: parameters by their labels, no command-line advice
    (the page shows its own hint, :data:`HINTS`)."""
    return error.render(label, advice=False)


def form_fields() -> dict[str, dict[str, Any]]:
    """The form's fields for the page: label, default, and choices (with their labels) or
    limits, from the table (and the web's own limits and fields). A fractional field also
    has its ``step`` (:data:`STEPS`), ``unit`` and which of its bounds are excluded
    (``open``: low, high); its ``min`` and ``max`` are the table's bounds."""
    fields: dict[str, dict[str, Any]] = {}
    defaults = JobParams()
    for spec in dataclasses.fields(JobParams):
        row = FORM_OPTIONS.get(spec.name)
        field_: dict[str, Any] = {
            "label": label(spec.name),
            "default": getattr(defaults, spec.name),
        }
        if spec.name == "draw_time_min":
            field_["min"], field_["max"] = DRAW_TIME_MIN
            field_["open"], field_["step"], field_["unit"] = [False, False], 0.5, "min"
        elif row is None:  # variants
            field_["min"], field_["max"] = 1, STUDIO_MAX_VARIANTS
        elif row.choices is not None:
            field_["choices"] = list(row.choices)
            field_["choice_labels"] = list(row.choice_labels or row.choices)
        elif row.type is float:
            field_["min"], field_["max"] = row.low, row.high
            field_["open"] = [row.low_open, row.high_open]
            field_["step"], field_["unit"] = STEPS[spec.name], row.unit
        else:  # whole numbers: an open bound is the next one in
            low = None if row.low is None else int(row.low) + row.low_open
            high = None if row.high is None else int(row.high) - row.high_open
            field_["min"], field_["max"] = low, high
        fields[spec.name] = field_
    return fields


def safe_name(filename: str | None) -> str:
    """A display name for an uploaded file: its base name, plain characters, at most 80."""
    base = unicodedata.normalize("NFC", re.split(r"[\\/]", filename or "")[-1])
    plain = "".join(
        c if c in _SAFE_PUNCTUATION or unicodedata.category(c)[0] in "LMN" else "_" for c in base
    )
    cleaned = re.sub(r"_+", "_", plain).strip(" .")[:80]
    return cleaned or "photo"


def decode_megabytes(width: int, height: int, fmt: str | None) -> float:
    """What decoding a ``width`` x ``height`` photo of Pillow format ``fmt`` takes at its
    peak, MB (:data:`DECODE_BYTES_PER_PIXEL`)."""
    per_pixel = DECODE_BYTES_PER_PIXEL.get(fmt or "", DECODE_BYTES_OTHERWISE)
    return width * height * per_pixel / 2**20


def check_decode_size(data: bytes, label: str) -> None:
    """Refuse, from its header, a photo whose decode would not fit in :data:`DECODE_MB` (a
    38-byte WebP may declare 80 Mpx: 1.3 GB to decode); a header Pillow cannot read, or one
    above :data:`~chitrakar.photo.capture.MAX_PIXELS`, is left to the decoder to refuse.

    Raises
    ------
    TooLarge
        Its decode would take more than :data:`DECODE_MB`.
    """
    # TODO(fileio): its estimate of the pixels a decode makes, once it is there; Pillow's
    # header until then (Image.open reads no pixel)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(io.BytesIO(data)) as image:
                (width, height), fmt = image.size, image.format
    except Exception:  # not an image, damaged, a bomb: the decoder says which, in its words
        return
    if width * height > capture.MAX_PIXELS:
        return
    cost = decode_megabytes(width, height, fmt)
    if cost > DECODE_MB:
        per_pixel = DECODE_BYTES_PER_PIXEL.get(fmt or "", DECODE_BYTES_OTHERWISE)
        most = DECODE_MB * 2**20 / per_pixel / 1e6
        raise TooLarge(
            f"{label}: this {width} x {height} px {fmt} photo ({width * height / 1e6:.1f} Mpx) "
            f"would take about {cost:,.0f} MB to read, more than the {DECODE_MB} MB the Studio "
            f"reads a photo in; use a smaller one (at most {most:.0f} Mpx as {fmt}), or a JPEG"
        )


def check_photo(data: bytes, label: str, *, max_size: int) -> tuple[str, tuple[int, int]]:
    """Check that ``data`` is a photo the pipeline can read; return its suffix and size.

    The type is decided by the content (Pillow identifies the format from its magic bytes),
    never by the file name. The photo is decoded as the job will decode it (at the small
    working size :data:`CHECK_SIZE`: the check needs the decoder's errors, not the pixels),
    so every problem the job would meet (truncated, too small, a decompression bomb) is
    reported now, with :mod:`chitrakar.photo.capture`'s own words; a photo whose decode would
    not fit in the memory bound is refused from its header first (:func:`check_decode_size`).

    Raises
    ------
    InputImageError
        Empty, not an image, an image format we do not take, damaged, too small or above
        :data:`chitrakar.photo.capture.MAX_PIXELS`.
    TooLarge
        Its decode would take more than :data:`DECODE_MB`.
    Busy
        No decoding slot came free within :data:`DECODE_WAIT_S`.
    """
    if not data:
        raise InputImageError(f"{label}: file is empty (0 bytes)")
    check_decode_size(data, label)
    # at most DECODE_SLOTS photos are decoded at once, whatever the number of uploads; the
    # decoder itself refuses a photo above its pixel limit from the header, before decoding
    if not _DECODES.acquire(timeout=DECODE_WAIT_S):
        raise Busy(
            f"{label}: the server is busy reading other photos (queued {DECODE_WAIT_S:g} s); "
            "try again in a minute"
        )
    try:
        photo = photo_from_bytes(data, label, max_size=min(max_size, CHECK_SIZE))
    finally:
        _release_freed_memory()
        _DECODES.release()
    with Image.open(io.BytesIO(data)) as image:  # decoded already: only the format is read
        fmt = image.format
    if fmt not in PHOTO_FORMATS:
        raise InputImageError(
            f"{label}: {fmt} images are not accepted; use JPEG, PNG, WebP, TIFF, BMP or GIF"
        )
    return PHOTO_FORMATS[fmt], photo.source_size


def _release_freed_memory() -> None:
    """Hand the decode's freed pages back to the system.

    glibc keeps what a thread freed in that thread's own malloc arena; uploads are decoded on
    the server's worker threads, so without this each of them would keep its largest decode
    (measured: docs/decisions.md).
    """
    try:
        ctypes.CDLL(None).malloc_trim(0)
    except (OSError, AttributeError):  # not glibc: nothing kept this way, or nothing to do
        pass


def run_job(
    folder: str,
    photo: str,
    params: PortraitParams,
    count: int,
    conn: Connection,
    parent_pid: int | None = None,
    sizing: tuple[float, DrawingConfig] | None = None,
) -> None:
    """Entry point of a job process: make the variants, reporting progress over ``conn``;
    with ``sizing`` (seconds and the device's configuration) their points are chosen for
    that drawing time first (:func:`chitrakar.drawtime.size_to_time`).

    Messages: ``("stage", name)``, ``("variant", done, total)``, then ``("done",)`` or
    ``("error", kind, message)`` where ``kind`` is the error class's name or ``"internal"``.
    With ``parent_pid`` (the server's), the process ends when the server does, however it
    ends (:func:`chitrakar.worker.die_with_parent`).
    """
    if parent_pid is not None:
        from ..worker import die_with_parent

        die_with_parent(parent_pid)
    # Ctrl-C on the server's terminal reaches its whole process group; the server ends its
    # jobs itself (and marks them), so a job must not die of it half-way with a traceback
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        from .. import warm
        from ..params import replay_command
        from ..variants import make_variants

        outdir = Path(folder)
        source = str(outdir / photo)
        conn.send(("stage", "preparing"))
        # loads the kernels, or waits for the server's background compile of them
        warm.warm(warm.Choices(params.stippler, params.solver, params.uncross))
        if sizing is not None:
            conn.send(("stage", "sizing"))
        announced = False

        def command_for(p: PortraitParams, variant_dir: Path) -> list[str]:
            # make_variants asks for the commands once the photo is prepared, just before the
            # variants start: the one sign we get that segmentation and tone are done
            nonlocal announced
            if not announced:
                announced = True
                conn.send(("stage", "variants"))
            return replay_command(source, p, variant_dir, 0)

        make_variants(
            source,
            params,
            count,
            outdir,
            command_for=command_for,
            workers=1,  # one process per job already; parallel jobs share the cores
            stages=False,
            on_done=lambda done, total: conn.send(("variant", done, total)),
            require_face=True,  # a booth draws sitters: a cup or a cat is refused
            draw_time=sizing,
        )
        conn.send(("done",))
    except MissingDependencyError as exc:
        # whatever stage it was needed in
        conn.send(("error", "MissingDependency", message(exc)))
    except ChitrakarError as exc:
        conn.send(("error", type(exc).__name__, message(exc)))
    except Exception as exc:
        traceback.print_exc()
        conn.send(("error", "internal", f"internal error: {type(exc).__name__}: {exc}"))
    finally:
        conn.close()


def _describe(doc: dict[str, Any]) -> str:
    """The job's progress in plain words."""
    state, stage = doc.get("state"), doc.get("stage")
    done, total = int(doc.get("done") or 0), int(doc.get("total") or 0)
    if state == "error":
        # in the Studio's words already (message): no command-line advice; the hint is apart
        text = str(doc.get("error"))
        return text[:1].upper() + text[1:] + ("" if text.endswith(".") else ".")
    if state == "done":
        return f"{total} variant{'s' if total != 1 else ''} ready"
    if state == "queued":
        return "Busy, queued: waiting for a free worker"
    return {
        "starting": "Starting a worker",
        "preparing": "Reading the photo, finding the person, computing the tone",
        "sizing": "Choosing the number of points for the time you have",
        "variants": f"Drawing variant {min(done + 1, total)} of {total}",
        "finishing": "Making the contact sheet",
    }.get(str(stage), str(stage))
