"""The Studio's job store: one folder per job under the data directory, each run in its own process.

Layout of ``DATA/jobs/<id>/`` (``id`` is a server-made uuid4 hex, never a user's name)::

    photo.<ext>     the uploaded photo as it came (its type checked by content, not by name)
    job.json        parameters, state, progress, times and error (format "chitrakar-job")
    variant-NN/     what :func:`chitrakar.variants.make_variants` writes, with variants.json
    contact-sheet.png
    chosen/         the chosen variant's files (:func:`chitrakar.variants.pick_variant`);
                    variants.json "chosen" records the choice
    framed.jpg      the photo cropped as the curves frame it, made when first shown

Each job runs in a process of its own (``spawn``: the server has threads, and forking a
threaded process can deadlock the child) that calls ``make_variants`` with one worker and
reports over a pipe; a thread of the server waits for it and is the only writer of
``job.json``. At most ``max_jobs`` processes run at once (default: as many as fit in
:data:`MEMORY_BOUND_MB`, at most one per core); the others wait in state ``queued`` ("Busy,
queued"). Upload checks decode at most :data:`DECODE_SLOTS` photos at once. A process of its
own per job, rather than a shared pool, so that one job that crashes (a numba segfault, the
OOM killer) fails only itself, and so that a job can be ended at shutdown. A restarted store
reads every ``job.json`` back; a job that was still queued or running when the server stopped
is marked as an error ("interrupted"), unless its variants had all been written. One server
per data directory: a second one would take the first one's running jobs for interrupted.
"""

from __future__ import annotations

import ctypes
import dataclasses
import io
import json
import logging
import math
import multiprocessing
import os
import re
import signal
import threading
import time
import traceback
import uuid
import weakref
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from datetime import UTC, datetime
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from .._fileio import atomic_write
from ..errors import ChitrakarError, InputImageError, MissingDependencyError, ParameterError
from ..output.export import read_curve
from ..params import MIN_POINTS, MIN_SIDE, OPTIONS, Option, PortraitParams
from ..params import label as table_label
from ..photo import capture
from ..photo.camera import photo_from_bytes
from ..variants import read_variants, variant_likeness

JOB_FORMAT = "chitrakar-job"
#: A job id: what :func:`uuid.uuid4` ``.hex`` makes. Every route checks ids against it.
JOB_ID = re.compile(r"[0-9a-f]{32}")
FINAL_STATES = frozenset({"done", "error"})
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
# The web's limits are tighter than the library's (1,000,000 points, 64 variants): a request
# from the page should never tie the machine up for an hour.
MAX_POINTS = 100_000
MAX_VARIANTS = 24
MAX_WORKING_SIZE = 4000
DEFAULT_VARIANTS = 6
#: The portrait parameters a job takes: those of the table with a label (the page offers
#: them), each with the web's tighter limits where it has them.
FORM_OPTIONS: dict[str, Option] = {
    name: row for name, row in OPTIONS.items() if row.label is not None
} | {
    "points": dataclasses.replace(
        OPTIONS["points"], high=MAX_POINTS, rule=f"must be between {MIN_POINTS} and {MAX_POINTS:,}"
    ),
    "max_size": dataclasses.replace(
        OPTIONS["max_size"],
        high=MAX_WORKING_SIZE,
        rule=f"must be between {MIN_SIDE} and {MAX_WORKING_SIZE} px",
    ),
}
#: The Studio's own fields' labels (the portrait parameters' are in the table).
LABELS = {"variants": "Variants"}
#: Memory the Studio stays within (server, upload checks and job processes), MB, and what
#: each part takes at most, the worst photo under the limits counted (a flat 79 Mpx RGBA PNG:
#: 480 MB to decode). benchmarks/memory.py, 4 uploads of a 60 Mpx PNG at once: 1,326 MB in
#: all (the server 556 MB, the largest job 513 MB).
MEMORY_BOUND_MB = 2560
SERVER_MB = 300  # the server process itself, the pipeline and web stack loaded: 225-255 MB
DECODE_MB = 500  # one upload check: a 60 Mpx PNG 300 MB, a 79 Mpx RGBA PNG 480 MB
JOB_MB = 800  # one job process (prepare + variants, one worker): 513 MB on a 60 Mpx PNG
#: Upload checks that decode at once; the others wait up to DECODE_WAIT_S ("busy, queued"),
#: then get 503 "busy".
DECODE_SLOTS = 1
DECODE_WAIT_S = 60.0
_DECODES = threading.BoundedSemaphore(DECODE_SLOTS)
#: Long side of the framed photo shown beside the curves, px.
FRAMED_SIZE = 1200
#: What a person can do about each kind of error, shown under the message.
HINTS = {
    "SegmentationError": (
        "Try another photo in which one person is clearly visible (head and shoulders, "
        "facing the camera), or tick 'No person detection' under More options."
    ),
    "InputImageError": "Try another photo file (JPEG or PNG, at least 32 pixels a side).",
    "ParameterError": "Try fewer points or a larger working size.",
    "GeometryError": "Try more points.",
    "interrupted": "Upload the photo again and generate.",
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
#: Jobs that may wait for a free worker; beyond them a new job is refused (HTTP 503).
MAX_QUEUED = 32
#: The photo a job stores, as :meth:`JobStore.create` names it.
PHOTO_NAME = re.compile(r"photo\.(" + "|".join(MEDIA_TYPES) + ")")
STATES = frozenset({"queued", "running", "done", "error"})
log = logging.getLogger("chitrakar.web")
_SAFE_NAME = re.compile(r"[^A-Za-z0-9._ -]+")


class NotFound(ChitrakarError):
    """No such job, variant or file (HTTP 404)."""


class Conflict(ChitrakarError):
    """The job or robot is not in a state that allows this yet (HTTP 409)."""


class Busy(ChitrakarError):
    """No decoding slot came free in time, or too many jobs are waiting already (HTTP 503)."""


def default_max_jobs() -> int:
    """Job processes that fit in :data:`MEMORY_BOUND_MB` beside the server and the upload
    checks, at most one per core."""
    room = (MEMORY_BOUND_MB - SERVER_MB - DECODE_SLOTS * DECODE_MB) // JOB_MB
    return max(1, min(os.cpu_count() or 1, room))


@dataclass(frozen=True)
class JobParams:
    """What a person chooses for a job: how many variants, and the portrait parameters of
    :data:`FORM_OPTIONS` (with their defaults); the rest of :class:`PortraitParams` keeps its
    default. The API's form fields are these (:func:`chitrakar.web.app.create_app`)."""

    points: int = OPTIONS["points"].default
    variants: int = DEFAULT_VARIANTS
    max_size: int = OPTIONS["max_size"].default
    seed: int | None = OPTIONS["seed"].default
    segmenter: str = OPTIONS["segmenter"].default
    frame: str = OPTIONS["frame"].default
    person: int | None = OPTIONS["person"].default

    def portrait_params(self) -> PortraitParams:
        return PortraitParams(**{name: getattr(self, name) for name in FORM_OPTIONS})

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def validate(self) -> None:
        """Raise :class:`ParameterError` for values outside the web's or the library's range."""
        for name, row in FORM_OPTIONS.items():
            row.check(getattr(self, name))
        if not 1 <= self.variants <= MAX_VARIANTS:
            raise ParameterError(
                f"variants must be between 1 and {MAX_VARIANTS}, got {self.variants}",
                param="variants",
            )
        self.portrait_params().validate()


def label(name: str) -> str:
    """How the Studio names parameter ``name`` (a job's field, or any of the table's)."""
    return LABELS.get(name) or table_label(name)


def message(error: ChitrakarError) -> str:
    """``error`` as the Studio says it: parameters by their labels, no command-line advice
    (the page shows its own hint, :data:`HINTS`)."""
    return error.render(label, advice=False)


def form_fields() -> dict[str, dict[str, Any]]:
    """The form's fields for the page: label, default, and choices (with their labels) or
    limits, from the table (and the web's own limits and fields)."""
    fields: dict[str, dict[str, Any]] = {}
    defaults = JobParams()
    for spec in dataclasses.fields(JobParams):
        row = FORM_OPTIONS.get(spec.name)
        field_: dict[str, Any] = {
            "label": label(spec.name),
            "default": getattr(defaults, spec.name),
        }
        if row is None:  # variants
            field_["min"], field_["max"] = 1, MAX_VARIANTS
        elif row.choices is not None:
            field_["choices"] = list(row.choices)
            field_["choice_labels"] = list(row.choice_labels or row.choices)
        else:  # the form's fields are whole numbers: an open bound is the next one in
            low = None if row.low is None else int(row.low) + row.low_open
            high = None if row.high is None else int(row.high) - row.high_open
            field_["min"], field_["max"] = low, high
        fields[spec.name] = field_
    return fields


def safe_name(filename: str | None) -> str:
    """A display name for an uploaded file: its base name, plain characters, at most 80."""
    base = re.split(r"[\\/]", filename or "")[-1]
    cleaned = _SAFE_NAME.sub("_", base).strip(" .")[:80]
    return cleaned or "photo"


def check_photo(data: bytes, label: str, *, max_size: int) -> tuple[str, tuple[int, int]]:
    """Check that ``data`` is a photo the pipeline can read; return its suffix and size.

    The type is decided by the content (Pillow identifies the format from its magic bytes),
    never by the file name. The photo is decoded exactly as the job will decode it, so every
    problem the job would meet (truncated, too small, a decompression bomb) is reported now,
    with :mod:`chitrakar.capture`'s own words.

    Raises
    ------
    InputImageError
        Empty, not an image, an image format we do not take, damaged, too small or above
        :data:`chitrakar.capture.MAX_PIXELS`.
    Busy
        No decoding slot came free within :data:`DECODE_WAIT_S`.
    """
    if not data:
        raise InputImageError(f"{label}: file is empty (0 bytes)")
    # at most DECODE_SLOTS photos are decoded at once, whatever the number of uploads; the
    # decoder itself refuses a photo above its pixel limit from the header, before decoding
    if not _DECODES.acquire(timeout=DECODE_WAIT_S):
        raise Busy(
            f"{label}: the server is busy reading other photos (queued {DECODE_WAIT_S:g} s); "
            "try again in a minute"
        )
    try:
        photo = photo_from_bytes(data, label, max_size=max_size)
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
    (measured: the server at 1,072 MB after 4 uploads of a 60 Mpx PNG, 1 decode at a time).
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
) -> None:
    """Entry point of a job process: make the variants, reporting progress over ``conn``.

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


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


@dataclass
class _Record:
    doc: dict[str, Any]
    version: int = 0
    variants: dict[str, Any] | None = None
    started_at: float | None = field(default=None, repr=False)


class JobStore:
    """The jobs under ``DATA/jobs``: create, run, watch, list, choose.

    Parameters
    ----------
    data_dir : Path
        The Studio's data directory (created if missing).
    max_jobs : int, optional
        Jobs that may run at once (default: :func:`default_max_jobs`, what fits in
        :data:`MEMORY_BOUND_MB`, at most one per core).
    """

    def __init__(self, data_dir: Path, *, max_jobs: int | None = None) -> None:
        from ..output.outdir import hold_lock

        self.root = Path(data_dir).expanduser() / "jobs"
        # photos of people: readable by their owner only (an existing folder keeps its mode)
        self.root.mkdir(mode=0o700, parents=True, exist_ok=True)
        # one server per data folder: a second one would take the first one's running jobs
        # for interrupted ones, and both would write their job.json files
        fd = hold_lock(
            self.root.parent / "studio.lock",
            f"{self.root.parent} is in use by another Chitrakar Studio{{who}}; stop it first, "
            "or give this one another --data folder",
        )
        self._unlock = weakref.finalize(self, os.close, fd)
        self._lock = threading.Lock()  # guards the records, briefly; never held during I/O
        self._write_lock = threading.Lock()  # one job.json write at a time
        self._choose_lock = threading.Lock()  # pick_variant reads, then rewrites variants.json
        self._jobs: dict[str, _Record] = {}
        self._processes: dict[str, BaseProcess] = {}
        self._closing = False
        if max_jobs is not None and max_jobs < 1:
            raise ParameterError(f"max_jobs must be at least 1, got {max_jobs}")
        self.max_jobs = max_jobs or default_max_jobs()
        self.max_queued = MAX_QUEUED
        self._runners = ThreadPoolExecutor(self.max_jobs, thread_name_prefix="chitrakar-job")
        self._load()

    # -- reading --------------------------------------------------------------------------------

    def _load(self) -> None:
        for folder in sorted(self.root.iterdir()):
            if not (JOB_ID.fullmatch(folder.name) and (folder / "job.json").is_file()):
                continue
            path = folder / "job.json"
            try:
                doc = json.loads(path.read_text())
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
                # damaged by hand or by a disk: leave it alone, do not list it, say so
                log.warning("skipping job %s: %s is not readable JSON (%s)", folder.name, path, exc)
                continue
            problem = job_problem(doc, folder.name)
            if problem is not None:
                log.warning("skipping job %s: %s: %s", folder.name, path, problem)
                continue
            record = _Record(doc)
            record.variants = self._read_variants(folder)
            self._jobs[folder.name] = record
            if doc.get("state") not in FINAL_STATES:
                self._recover(folder.name, record)

    def _recover(self, job_id: str, record: _Record) -> None:
        # the server stopped while this job was queued or running
        total = record.doc.get("total")
        if record.variants is not None and len(record.variants.get("variants", [])) == total:
            # its process finished writing after the server went away
            record.doc.update(state="done", stage="done", done=total)
        else:
            record.doc.update(
                state="error",
                error="interrupted: the server stopped before this job finished",
                error_type="interrupted",
            )
        self._save(job_id)

    @staticmethod
    def _read_variants(folder: Path) -> dict[str, Any] | None:
        if not (folder / "variants.json").exists():
            return None  # not finished (yet)
        try:
            return read_variants(folder)
        except ChitrakarError as exc:
            log.warning("job %s: its variants are not shown: %s", folder.name, exc)
            return None

    def _record(self, job_id: str) -> _Record:
        record = self._jobs.get(job_id) if JOB_ID.fullmatch(job_id or "") else None
        if record is None:
            raise NotFound(f"no job {job_id[:40]!r}")
        return record

    def folder(self, job_id: str) -> Path:
        """The job's folder; raises :class:`NotFound` for an unknown or malformed id."""
        with self._lock:
            self._record(job_id)
        return self.root / job_id

    def get(self, job_id: str) -> dict[str, Any]:
        """The job as the API shows it."""
        return self.snapshot(job_id)[0]

    def snapshot(self, job_id: str) -> tuple[dict[str, Any], int]:
        """The job as the API shows it, and a number that changes whenever the job does."""
        with self._lock:
            record = self._record(job_id)
            return _public(record), record.version

    def list(self) -> list[dict[str, Any]]:
        """Every job, newest first."""
        with self._lock:
            jobs = [_public(r) for r in self._jobs.values()]
        return sorted(jobs, key=lambda j: (j["created"], j["id"]), reverse=True)

    def photo(self, job_id: str) -> tuple[Path, str]:
        """The stored photo and its media type."""
        with self._lock:
            name = str(self._record(job_id).doc["photo"])
        path = self.root / job_id / name
        # the name was checked when the job was read; the file must still be the job's own
        if not PHOTO_NAME.fullmatch(name) or path.is_symlink() or not path.is_file():
            raise NotFound("this job's photo is missing")
        return path, MEDIA_TYPES[name.rpartition(".")[2]]

    def framed_photo(self, job_id: str) -> Path:
        """The photo as the curves frame it (their ``source_box``), to show beside them.

        Made once with :func:`chitrakar.capture.load_image` (EXIF, transparency and all) and
        kept as ``framed.jpg`` in the job's folder.
        """
        target = self.root / job_id / "framed.jpg"
        if target.is_file():
            return target
        variants = self._finished(job_id)
        first = self.variant_dir(job_id, int(variants["variants"][0]["index"]))
        box = read_curve(first / "curve.json")["source_box"]
        source, _ = self.photo(job_id)
        photo = capture.load_image(
            str(source), max_size=FRAMED_SIZE, crop=(box[0], box[1], box[2], box[3])
        )
        image = Image.fromarray(np.round(photo.rgb * 255).astype(np.uint8))
        atomic_write(target, lambda f: image.save(f, format="JPEG", quality=88))
        return target

    def _finished(self, job_id: str) -> dict[str, Any]:
        with self._lock:
            variants = self._record(job_id).variants
        if variants is None:
            raise Conflict("this job has no variants yet")
        return variants

    def variant_dir(self, job_id: str, index: int) -> Path:
        """The folder of variant ``index`` (1-based) of a finished job."""
        variants = self._finished(job_id)
        for v in variants["variants"]:
            if v["index"] == index:
                folder = self.root / job_id / str(v["dir"])  # a variant-NN name (checked)
                if folder.is_symlink() or not folder.is_dir():
                    raise NotFound(f"variant {index} has no files")
                return folder
        raise NotFound(f"no variant {index}; this job has 1..{len(variants['variants'])}")

    def variant_file(self, job_id: str, index: int, name: str) -> Path:
        """A file of variant ``index``, which must be a regular file of its own (no link)."""
        return own_file(self.variant_dir(job_id, index) / name)

    def chosen(self, job_id: str) -> int | None:
        with self._lock:
            variants = self._record(job_id).variants
        return None if variants is None else variants.get("chosen")

    # -- changing -------------------------------------------------------------------------------

    def create(
        self, photo: bytes, suffix: str, name: str, size: tuple[int, int], params: JobParams
    ) -> dict[str, Any]:
        """Store a checked photo as a new job and queue it; returns the job."""
        params.validate()
        if suffix not in MEDIA_TYPES:
            raise InputImageError(f"{name}: unsupported photo type {suffix!r}")
        with self._lock:  # checked before anything is written (so, give or take a race, bound)
            waiting = sum(r.doc["state"] == "queued" for r in self._jobs.values())
        if waiting >= self.max_queued:
            raise Busy(f"{waiting} jobs are waiting already; try again when some have finished")
        job_id = uuid.uuid4().hex
        folder = self.root / job_id
        folder.mkdir()
        photo_file = f"photo.{suffix}"
        atomic_write(folder / photo_file, lambda f: f.write(photo))
        doc = {
            "format": JOB_FORMAT,
            "version": 1,
            "id": job_id,
            "created": _now(),
            "photo": photo_file,
            "photo_name": name,
            "photo_size": list(size),
            "params": params.as_dict(),
            "state": "queued",
            "stage": "queued",
            "done": 0,
            "total": params.variants,
            "error": None,
            "error_type": None,
            "started": None,
            "finished": None,
            "seconds": None,
        }
        with self._lock:
            if self._closing:
                raise Conflict("the server is shutting down")
            self._jobs[job_id] = _Record(doc)
        self._save(job_id)
        self._runners.submit(self._run, job_id, params.portrait_params())
        return self.get(job_id)

    def choose(self, job_id: str, index: int) -> dict[str, Any]:
        """Mark variant ``index`` as the chosen one (:func:`pick_variant`); returns the job."""
        from ..variants import pick_variant

        folder = self.folder(job_id)
        with self._choose_lock:
            self.variant_dir(job_id, index)  # NotFound / Conflict before anything is copied
            pick_variant(folder, index)
            variants = self._read_variants(folder)
            with self._lock:
                record = self._record(job_id)
                record.variants = variants
                record.version += 1
        return self.get(job_id)

    def _update(self, job_id: str, **fields: Any) -> None:
        with self._lock:
            record = self._jobs[job_id]
            record.doc.update(fields)
            record.version += 1
        self._save(job_id)

    def _save(self, job_id: str) -> None:
        with self._write_lock:
            # the latest state, whoever changed it last: the file never goes backwards
            with self._lock:
                text = json.dumps(self._jobs[job_id].doc, indent=1)
            atomic_write(self.root / job_id / "job.json", lambda f: f.write(text.encode()))

    # -- running --------------------------------------------------------------------------------

    def _run(self, job_id: str, params: PortraitParams) -> None:
        try:
            self._execute(job_id, params)
        except Exception as exc:
            # never leave a job "running" with nobody watching it (disk full, no processes)
            traceback.print_exc()
            try:
                self._update(
                    job_id,
                    state="error",
                    error=f"internal error: {type(exc).__name__}: {exc}",
                    error_type="internal",
                    finished=_now(),
                )
            except Exception:
                traceback.print_exc()

    def _execute(self, job_id: str, params: PortraitParams) -> None:
        ctx = multiprocessing.get_context("spawn")
        with self._lock:
            if self._closing:
                return
            doc = self._jobs[job_id].doc
            photo, count = str(doc["photo"]), int(doc["total"])
        reader, writer = ctx.Pipe(duplex=False)
        process = ctx.Process(
            target=run_job,
            args=(str(self.root / job_id), photo, params, count, writer, os.getpid()),
            name=f"chitrakar-job-{job_id[:8]}",
            daemon=True,  # ended with the server if it exits without closing the store
        )
        started = time.monotonic()
        self._update(job_id, state="running", stage="starting", started=_now())
        try:
            with self._lock:
                if not self._closing:
                    process.start()
                    self._processes[job_id] = process
        except BaseException:
            reader.close()
            raise
        finally:
            writer.close()  # the child has its own end; EOF on ours means it has exited
        if process.pid is None:  # the store closed meanwhile
            reader.close()
            process.close()
            self._update(
                job_id,
                state="error",
                error="interrupted: the server shut down before this job started",
                error_type="interrupted",
            )
            return
        outcome: tuple[Any, ...] | None = None
        try:
            while True:
                try:
                    message = reader.recv()
                except EOFError:
                    break
                if message[0] in ("done", "error"):
                    outcome = message
                else:
                    self._progress(job_id, message)
        finally:
            reader.close()
            process.join()
            with self._lock:
                self._processes.pop(job_id, None)
                closing = self._closing
            code = process.exitcode
            process.close()
        seconds = round(time.monotonic() - started, 2)
        if outcome is not None and outcome[0] == "done":
            variants = self._read_variants(self.root / job_id)
            with self._lock:
                self._jobs[job_id].variants = variants
            self._update(
                job_id, state="done", stage="done", done=count, finished=_now(), seconds=seconds
            )
        elif outcome is not None:
            self._update(
                job_id,
                state="error",
                error=str(outcome[2]),
                error_type=str(outcome[1]),
                finished=_now(),
                seconds=seconds,
            )
        else:
            if closing:
                why, kind = (
                    "interrupted: the server shut down while this job was running",
                    "interrupted",
                )
            elif code is not None and code < 0:
                # a signal from outside: the OOM killer, a kill, a segfault
                name = signal.Signals(-code).name if -code in signal.valid_signals() else -code
                why, kind = (
                    f"the job's process was ended by signal {name} (exit code {code})",
                    "killed",
                )
            else:
                why, kind = f"the job's process stopped unexpectedly (exit code {code})", "internal"
            self._update(
                job_id,
                state="error",
                error=why,
                error_type=kind,
                finished=_now(),
                seconds=seconds,
            )

    def _progress(self, job_id: str, message: tuple[Any, ...]) -> None:
        if message[0] == "stage":
            self._update(job_id, stage=str(message[1]))
        elif message[0] == "variant":
            done, total = int(message[1]), int(message[2])
            self._update(job_id, stage="finishing" if done >= total else "variants", done=done)

    def running(self) -> int:
        """How many job processes are running now."""
        with self._lock:
            return len(self._processes)

    def close(self) -> None:
        """End every job process and runner; jobs not finished are marked interrupted."""
        with self._lock:
            self._closing = True
            processes = list(self._processes.values())
        self._runners.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            try:
                process.terminate()
            except ValueError:
                pass  # already closed by its runner
        self._runners.shutdown(wait=True)
        with self._lock:
            waiting = [i for i, r in self._jobs.items() if r.doc["state"] == "queued"]
        for job_id in waiting:
            self._update(
                job_id,
                state="error",
                error="interrupted: the server shut down before this job started",
                error_type="interrupted",
            )
        self._unlock()  # another server may use the data folder now


def own_file(path: Path) -> Path:
    """``path`` if it is a regular file and not a link (a tampered folder could hold a link
    to any file of the machine); raises :class:`NotFound` otherwise."""
    if path.is_symlink() or not path.is_file():
        raise NotFound(f"{path.name}: no such file for this job")
    return path


def _ended(code: int | None, closing: bool) -> tuple[str, str]:
    """Why a job's process ended without a word, and the kind of error that is."""
    if closing:
        return "interrupted: the server shut down while this job was running", "interrupted"
    if code is not None and code < 0:
        # a signal from outside (the OOM killer, a kill) or a crash (SIGSEGV): not the input
        name = signal.Signals(-code).name if -code in signal.valid_signals() else str(-code)
        return f"the job's process was ended by signal {name} (exit code {code})", "killed"
    return f"the job's process stopped unexpectedly (exit code {code})", "internal"


def job_problem(doc: Any, job_id: str) -> str | None:
    """What is wrong with a ``job.json`` document read back from disk, or None.

    Every field the store and the API use is checked with its type, and the photo's name
    against :data:`PHOTO_NAME`, so that a damaged or tampered file fails only its own job
    and cannot point the server at a file outside its folder.
    """
    if not isinstance(doc, dict) or doc.get("format") != JOB_FORMAT:
        return "not a chitrakar job file"
    if doc.get("id") != job_id:
        return f"'id' {str(doc.get('id'))[:40]!r} is not its folder's name"
    if not isinstance(doc.get("photo"), str) or not PHOTO_NAME.fullmatch(doc["photo"]):
        return f"'photo' {str(doc.get('photo'))[:40]!r} is not a photo.<type> name"
    if doc.get("state") not in STATES:
        return f"'state' {str(doc.get('state'))[:20]!r} is not one of {sorted(STATES)}"
    kinds: dict[str, tuple[type, ...]] = {
        "created": (str,),
        "photo_name": (str,),
        "params": (dict,),
        "total": (int,),
        "done": (int,),
        "stage": (str, type(None)),
        "error": (str, type(None)),
        "error_type": (str, type(None)),
        "started": (str, type(None)),
        "finished": (str, type(None)),
        "seconds": (int, float, type(None)),
    }
    for key, types in kinds.items():
        value = doc.get(key)
        if not isinstance(value, types) or isinstance(value, bool):
            return (
                f"{key!r} is {type(value).__name__}, not {' or '.join(t.__name__ for t in types)}"
            )
    if isinstance(doc["seconds"], float) and not math.isfinite(doc["seconds"]):
        return "'seconds' is not a finite number"
    if not 1 <= doc["total"] <= MAX_VARIANTS or not 0 <= doc["done"] <= doc["total"]:
        return f"'done' {doc['done']} of 'total' {doc['total']} is out of range"
    size = doc.get("photo_size")
    if not (isinstance(size, list) and len(size) == 2 and all(type(x) is int for x in size)):
        return "'photo_size' is not [width, height]"
    return None


def _public(record: _Record) -> dict[str, Any]:
    """The job as the API shows it (called with the store's lock held)."""
    doc = record.doc
    out = {
        key: doc.get(key)
        for key in (
            "id",
            "created",
            "state",
            "stage",
            "done",
            "total",
            "error",
            "error_type",
            "params",
            "photo_name",
            "photo_size",
            "started",
            "finished",
            "seconds",
        )
    }
    out["message"] = _describe(doc)
    out["hint"] = HINTS.get(str(doc.get("error_type"))) if doc.get("state") == "error" else None
    variants = record.variants
    out["chosen"] = None if variants is None else variants.get("chosen")
    out["base_seed"] = None if variants is None else variants.get("base_seed")
    out["variants"] = [
        {
            "index": v["index"],
            "seed": v["seed"],
            "likeness": variant_likeness(v),
            "correlation": None if v.get("score") is None else v["score"].get("correlation"),
            "length_px": v["length_px"],
            "points": v["points"],
            # the longest stretch of an edge over the background; "scratch" flags one longer
            # than chitrakar.scratch.SCRATCH_SHARE of the long side (the gallery marks it)
            "background_px": (v.get("scratch") or {}).get("longest_background_px"),
            "background_share": (v.get("scratch") or {}).get("longest_background_share"),
            "scratch": bool((v.get("scratch") or {}).get("scratches", 0)),
        }
        for v in (variants or {}).get("variants", [])
    ]
    return out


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
        "variants": f"Drawing variant {min(done + 1, total)} of {total}",
        "finishing": "Making the contact sheet",
    }.get(str(stage), str(stage))
