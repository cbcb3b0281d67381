"""The Studio's job records: one folder per job under the data directory, and its ``job.json``.

Layout of ``DATA/jobs/<id>/`` (``id`` is a server-made uuid4 hex, never a user's name)::

    photo.<ext>     the uploaded photo as it came (its type checked by content, not by name)
    job.json        parameters, state, progress, times and error (format "chitrakar-job"),
                    and the sitter's name or ticket (``name``, optional, changed with
                    :meth:`JobStore.rename`)
    variant-NN/     what :func:`chitrakar.variants.make_variants` writes, with variants.json
    contact-sheet.png
    chosen/         the chosen variant's files; variants.json "chosen" records the choice
                    (:func:`chitrakar.output.variants_file.pick_variant`)
    framed.jpg      the photo cropped as the curves frame it, made when first shown

Each job runs in a process of its own (:mod:`chitrakar.web.runner`), which tells the store how
it goes; the store is the only writer of ``job.json``. At most ``max_jobs`` processes run at
once (default: as many as fit in :data:`~chitrakar.web.jobs.MEMORY_BOUND_MB`, at most one per
core); the others wait in state ``queued`` ("Busy, queued"). Upload checks decode at most
:data:`~chitrakar.web.jobs.DECODE_SLOTS` photos at once. A restarted store reads every ``job.json``
back; a job that was still queued or running when the server stopped is marked as an error
("interrupted"), unless its variants had all been written. One server per data directory: a
second one would take the first one's running jobs for interrupted.

Jobs are listed a page at a time (:meth:`JobStore.page`), and those of a day or older than some
days are found for deleting (:meth:`JobStore.created_on`, :meth:`JobStore.created_before`;
:mod:`chitrakar.web.retention` deletes them). Every delete first asks the store's ``held``
whether the job must be kept now.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import shutil
import stat
import threading
import unicodedata
import uuid
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import date, datetime
from pathlib import Path
from typing import Any

from .._fileio import atomic_write, check_writable_dir, load_json, read_input
from ..errors import ChitrakarError, InputImageError, OutputError, ParameterError
from ..machine.config import DrawingConfig
from ..output.score import likeness_meaning
from ..output.variants_file import (
    read_variants,
    repair_choice,
    variant_likeness,
    variant_ranked_by,
)
from ..params import STUDIO_MAX_VARIANTS, PortraitParams
from .framed import framed_jpeg
from .jobs import (
    HINTS,
    MEDIA_TYPES,
    Busy,
    Conflict,
    JobParams,
    NotFound,
    _describe,
    default_max_jobs,
)
from .runner import SHUT_DOWN_BEFORE, JobRunner, now

JOB_FORMAT = "chitrakar-job"
#: A deleted job's folder while it is removed (not a job id: never listed).
_DELETED = ".deleted"
#: A job id: what :func:`uuid.uuid4` ``.hex`` makes. Every route checks ids against it.
JOB_ID = re.compile(r"[0-9a-f]{32}")
FINAL_STATES = frozenset({"done", "error"})
#: Jobs that may wait for a free worker; beyond them a new job is refused (HTTP 503).
MAX_QUEUED = 32
#: The photo a job stores, as :meth:`JobStore.create` names it.
PHOTO_NAME = re.compile(r"photo\.(" + "|".join(MEDIA_TYPES) + ")")
STATES = frozenset({"queued", "running", "done", "error"})
#: How long a cancel waits for the job's runner to record how it ended (s).
CANCEL_WAIT_S = 30.0
#: The longest name or ticket a job may be given (characters).
NAME_MAX = 60
#: A photo the page took with a camera (the Studio's, or the browser's), named by when:
#: camera-2026-12-24-140509.jpg. Its job is named by that time unless given a name.
CAMERA_PHOTO = re.compile(
    r"camera-(\d{4}-\d\d-\d\d)-(\d\d)(\d\d)(\d\d)\.(?:" + "|".join(MEDIA_TYPES) + ")"
)
#: Zero-width non-joiner and joiner: part of how Indic scripts and emoji are written (a name
#: keeps them; other invisible characters are dropped).
_JOINERS = frozenset("\u200c\u200d")
#: Why a job must be kept now (a reason in the Studio's words), or None when it may be
#: deleted: a :class:`JobStore`'s ``held``.
JobHold = Callable[[str], str | None]
log = logging.getLogger("chitrakar.web")


@dataclass
class _Record:
    doc: dict[str, Any]
    version: int = 0
    variants: dict[str, Any] | None = None
    started_at: float | None = field(default=None, repr=False)
    cancelled: bool = False  # the person cancelled it: not started, or its process ended


class JobStore:
    """The jobs under ``DATA/jobs``: create, run, watch, list, choose.

    Its job processes are run by a :class:`~chitrakar.web.runner.JobRunner`, to which it is
    the :class:`~chitrakar.web.runner.JobBook`.

    Parameters
    ----------
    data_dir : Path
        The Studio's data directory (created if missing).
    max_jobs : int, optional
        Jobs that may run at once (default: :func:`default_max_jobs`, what fits in
        :data:`~chitrakar.web.jobs.MEMORY_BOUND_MB`, at most one per core).
    size_mm : float, optional
        The size the server's drawings are planned at (its ``[drawing] size``): a job that
        chooses none is made at it, its pictures and likeness drawing the pen to that scale
        (default: the portrait's own).

    Attributes
    ----------
    held : JobHold
        Asked before any job is deleted (a person's delete, "Delete this day's photos", the
        retention of ``serve --keep-days``): the reason a job must be kept now, e.g. that it
        waits in the robot's queue, or None. The robot's side sets it; by default no job is
        held (:meth:`chitrakar.web.studio.Studio.delete` refuses a job being drawn besides).
        It is called without the store's lock, inside the Studio's drawing lock (which it must
        not take again), and must answer quickly.
    """

    def __init__(
        self,
        data_dir: Path,
        *,
        max_jobs: int | None = None,
        size_mm: float | None = None,
        draw_config: DrawingConfig | None = None,
    ) -> None:
        from ..output.outdir import hold_lock

        self.size_mm = size_mm
        # the device a job's "How long can you sit?" is planned for (JobParams.sizing)
        self.draw_config = draw_config
        self.root = Path(data_dir).expanduser() / "jobs"
        try:
            # photos of people: readable by their owner only (an existing folder keeps its mode)
            self.root.mkdir(mode=0o700, parents=True, exist_ok=True)
        except OSError as exc:  # read-only, no permission, part of the path a file
            raise OutputError(
                f"cannot make the Studio's data folder {self.root}: {exc.strerror or exc}"
            ) from None
        check_writable_dir(self.root)  # one that exists, read-only or full
        self._real_root = self.root.resolve()
        # one server per data folder: a second one would take the first one's running jobs
        # for interrupted ones, and both would write their job.json files
        fd = hold_lock(
            self.root.parent / "studio.lock",
            f"{self.root.parent} is in use by another Chitrakar Studio{{who}}; stop it first, "
            "or give this one another --data folder",
        )
        self._unlock = weakref.finalize(self, os.close, fd)
        self._lock = threading.Lock()  # guards the records, briefly; never held during I/O
        self._changed = threading.Condition(self._lock)  # a record changed (cancel waits on it)
        # one write into a job folder at a time, and none once its delete has begun
        self._write_lock = threading.Lock()
        self._deleted: set[str] = set()  # tombstones: late writers must not re-create these
        self._choose_lock = threading.Lock()  # pick_variant reads, then rewrites variants.json
        self._jobs: dict[str, _Record] = {}
        if max_jobs is not None and max_jobs < 1:
            raise ParameterError(f"max_jobs must be at least 1, got {max_jobs}")
        self.max_jobs = max_jobs or default_max_jobs()
        self.max_queued = MAX_QUEUED
        self.held: JobHold = _never_held
        self.runner = JobRunner(self.root, self.max_jobs, self, self._lock)
        self._load()

    # -- reading --------------------------------------------------------------------------------

    def _load(self) -> None:
        try:
            for left in self.root.glob(f"*{_DELETED}"):
                shutil.rmtree(left, ignore_errors=True)  # a delete cut short: finish it
            folders = sorted(self.root.iterdir())
        except OSError as exc:
            raise OutputError(f"cannot read {self.root}: {exc.strerror or exc}") from None
        for folder in folders:
            if not JOB_ID.fullmatch(folder.name):
                continue  # not a job's folder (the server makes every name)
            path = folder / "job.json"
            if folder.is_symlink() or not folder.is_dir():
                log.warning("skipping job %s: %s is not a folder of its own", folder.name, folder)
                continue
            if path.is_symlink() or not path.is_file():
                what = "missing" if not path.exists() else "not a regular file"
                log.warning("skipping job %s: %s is %s", folder.name, path, what)
                continue
            try:
                doc = load_json(read_input(path, "state"), str(path), what="job record")
            except ChitrakarError as exc:
                # damaged by hand or by a disk: leave it alone, do not list it, say so
                log.warning("skipping job %s: %s", folder.name, exc)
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
            variants = read_variants(folder)
        except ChitrakarError as exc:
            log.warning("job %s: its variants are not shown: %s", folder.name, exc)
            return None
        try:  # variants.json is the choice; chosen/ follows it (a pick cut short: repaired)
            repair_choice(folder, variants)
        except ChitrakarError as exc:
            log.warning("job %s: chosen/ is not the chosen variant's copy: %s", folder.name, exc)
        return variants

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

    def page(self, offset: int = 0, limit: int | None = None) -> dict[str, Any]:
        """The jobs from ``offset`` on, newest first, at most ``limit`` of them (None: all),
        with ``total``, the number of jobs there are."""
        with self._lock:
            newest = sorted(
                self._jobs.items(), key=lambda item: (item[1].doc["created"], item[0]), reverse=True
            )
            end = None if limit is None else offset + limit
            jobs = [_public(record) for _, record in newest[offset:end]]
        return {"jobs": jobs, "total": len(newest), "offset": offset, "limit": limit}

    def created_before(self, cutoff: datetime) -> list[str]:
        """The jobs made before ``cutoff`` (an aware time), oldest first."""
        return [job_id for job_id, made in self._created() if made < cutoff]

    def created_on(self, day: date) -> list[str]:
        """The jobs made on ``day`` by this machine's clock (its local time), oldest first."""
        return [job_id for job_id, made in self._created() if made.astimezone().date() == day]

    def _created(self) -> list[tuple[str, datetime]]:
        with self._lock:
            made = [(job_id, r.doc["created"]) for job_id, r in self._jobs.items()]
        times = []
        for job_id, text in made:
            try:
                when = datetime.fromisoformat(text)
            except ValueError:
                log.warning("job %s: its creation time %r is not a time", job_id, text[:40])
                continue
            times.append((job_id, when if when.tzinfo else when.astimezone()))
        return sorted(times, key=lambda item: item[1])

    def summary(self, job_id: str) -> dict[str, Any]:
        """What a report of deleted jobs names of one: its id, name, photo and when it was made."""
        with self._lock:
            doc = self._record(job_id).doc
            return {key: doc.get(key) for key in ("id", "name", "photo_name", "created")}

    # after the methods annotated list[...]: from here on, in the class, the name is this method
    def list(self) -> list[dict[str, Any]]:
        """Every job, newest first."""
        return self.page(0, None)["jobs"]

    def photo(self, job_id: str) -> tuple[Path, str]:
        """The stored photo and its media type."""
        with self._lock:
            name = str(self._record(job_id).doc["photo"])
        # the name was checked when the job was read; the file must still be the job's own
        if not PHOTO_NAME.fullmatch(name):
            raise NotFound("this job's photo is missing")
        try:
            path = self.own_file(job_id, self.root / job_id / name)
        except NotFound:
            raise NotFound("this job's photo is missing") from None
        return path, MEDIA_TYPES[name.rpartition(".")[2]]

    def framed_photo(self, job_id: str) -> bytes:
        """The photo as the curves frame it (their ``source_box``), to show beside them: made
        once (:func:`~chitrakar.web.framed.framed_jpeg`) and kept as ``framed.jpg`` in the
        job's folder. Read without following a link (a tampered folder's ``framed.jpg`` linking
        elsewhere is made again), and not written once the job is deleted.

        Raises
        ------
        NotFound
            No such job (deleted meanwhile too), or its photo or curve is missing.
        Conflict
            It has no variants yet.
        """
        target = self.folder(job_id) / "framed.jpg"
        kept = self._read_own(job_id, target)
        if kept is not None:
            return kept
        variants = self._finished(job_id)
        first = self.variant_file(job_id, int(variants["variants"][0]["index"]), "curve.json")
        source, _ = self.photo(job_id)
        try:
            data = framed_jpeg(source, first)  # the slow part, outside every lock
        except InputImageError:
            self.folder(job_id)  # NotFound: deleted meanwhile, its photo with it
            raise
        self._write_file(job_id, "framed.jpg", data)
        return data

    def own_file(self, job_id: str, path: Path) -> Path:
        """``path`` if it is a regular file of the job's own: not a link, and inside its folder
        once every link on the way is followed (a tampered folder could link to any file of
        the machine, or be a link itself); raises :class:`NotFound` otherwise."""
        if path.is_symlink() or not path.is_file():
            raise NotFound(f"{path.name}: no such file for this job")
        try:
            inside = Path(os.path.realpath(path)).relative_to(self._real_root).parts
        except ValueError:
            inside = ()
        if not inside or inside[0] != job_id:
            raise NotFound(f"{path.name}: no such file for this job")
        return path

    def _read_own(self, job_id: str, path: Path) -> bytes | None:
        """The bytes of the job's own regular file ``path`` (opened without following a link
        at its end, its folders checked as :meth:`own_file` does), None if there is none."""
        try:
            self.own_file(job_id, path)
            fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | os.O_CLOEXEC)
        except (NotFound, OSError):
            return None
        with os.fdopen(fd, "rb") as handle:
            if not stat.S_ISREG(os.fstat(handle.fileno()).st_mode):
                return None
            return handle.read()

    def _write_file(self, job_id: str, name: str, data: bytes) -> None:
        """Write ``data`` as the job's file ``name``, unless the job was deleted meanwhile
        (a late writer must not make its folder again); raises :class:`NotFound` then."""
        with self._write_lock:
            with self._lock:
                gone = job_id in self._deleted or job_id not in self._jobs
            if gone:
                raise NotFound("this job was deleted")
            target = self.root / job_id / name
            if target.is_symlink():
                # a link planted in the job's own folder (the server makes none): the link goes,
                # never what it points to; atomic_write refuses to replace one
                log.warning("replacing the link %s in job %s with the file itself", name, job_id)
                target.unlink()
            atomic_write(target, lambda f: f.write(data))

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
        return self.own_file(job_id, self.variant_dir(job_id, index) / name)

    def job_file(self, job_id: str, name: str) -> Path:
        """A file of the job's folder (``contact-sheet.png``), a regular one of its own."""
        return self.own_file(job_id, self.folder(job_id) / name)

    def chosen(self, job_id: str) -> int | None:
        """The variant chosen (None: none yet); raises :class:`NotFound` for no such job."""
        with self._lock:
            variants = self._record(job_id).variants
        return None if variants is None else variants.get("chosen")

    # -- changing -------------------------------------------------------------------------------

    def create(
        self,
        photo: bytes,
        suffix: str,
        name: str,
        size: tuple[int, int],
        params: JobParams,
        *,
        sitter: str | None = None,
    ) -> dict[str, Any]:
        """Store a checked photo (its file's name ``name``) as a new job and queue it; returns
        the job. ``sitter`` is the sitter's name or ticket (:func:`clean_name`); without one,
        a camera's photo (:data:`CAMERA_PHOTO`) names its job by when it was taken."""
        params = params.with_size(self.size_mm)  # none chosen: the server's, recorded
        params.validate()
        sitter = clean_name(sitter) or camera_name(name)
        if suffix not in MEDIA_TYPES:
            raise InputImageError(f"{name}: unsupported photo type {suffix!r}")
        with self._lock:  # checked before anything is written (so, give or take a race, bound)
            waiting = sum(r.doc["state"] == "queued" for r in self._jobs.values())
        if waiting >= self.max_queued:
            raise Busy(f"{waiting} jobs are waiting already; try again when some have finished")
        job_id = uuid.uuid4().hex
        photo_file = f"photo.{suffix}"
        doc = {
            "format": JOB_FORMAT,
            "version": 1,
            "id": job_id,
            "created": now(),
            "photo": photo_file,
            "photo_name": name,
            "name": sitter,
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
        folder = self.root / job_id
        try:
            try:
                folder.mkdir()
            except OSError as exc:
                raise OutputError(f"cannot make {folder}: {exc.strerror or exc}") from None
            atomic_write(folder / photo_file, lambda f: f.write(photo))
            with self._lock:
                if self.runner.closing:
                    raise Conflict("the server is shutting down")
                self._jobs[job_id] = _Record(doc)
            self._save(job_id)
        except BaseException:
            # a refused upload (a full disk) leaves nothing behind: no record, no folder
            with self._lock:
                self._jobs.pop(job_id, None)
            shutil.rmtree(folder, ignore_errors=True)
            raise
        self.runner.submit(job_id, params.portrait_params(), params.sizing(self.draw_config))
        return self.get(job_id)

    def delete(self, job_id: str) -> None:
        """Remove a job that has ended, its photo and every file made from it.

        The record goes first (nothing serves it any more) and a tombstone stays (a late
        writer, :meth:`_save` or :meth:`framed_photo`, writes nothing and never makes the
        folder again); then the folder is renamed out of the way in one step, between two
        writes, and removed; a removal cut short is finished at the next start.

        Raises
        ------
        NotFound
            No such job.
        Conflict
            It is still queued or running (cancel it first), or :attr:`held`.
        """
        with self._lock:
            self._record(job_id)
        reason = self.held(job_id)  # outside the lock: it may ask the robot's side
        if reason is not None:
            raise Conflict(reason)
        with self._lock:
            record = self._record(job_id)
            if record.doc["state"] not in FINAL_STATES:
                raise Conflict("the job is still running; cancel it first")
            del self._jobs[job_id]
            self._deleted.add(job_id)
        folder = self.root / job_id
        doomed = self.root / f"{job_id}{_DELETED}"
        with self._write_lock:  # a write under way ends first; those after it see the tombstone
            try:
                os.rename(folder, doomed)
            except FileNotFoundError:
                return  # gone already
        shutil.rmtree(doomed, ignore_errors=True)

    def cancel(self, job_id: str) -> dict[str, Any]:
        """Stop a queued or running job (its process is ended, its worker slot freed); the
        job stays, as an error "cancelled", with its photo. Returns the job once its end is
        recorded (within :data:`CANCEL_WAIT_S`), so that what it says is so and a delete
        after it is taken.

        Raises
        ------
        NotFound
            No such job.
        Conflict
            The job has ended already, is finishing (its variants are all made), or finished
            before it could be stopped.
        """
        with self._lock:
            record = self._record(job_id)
            if record.doc["state"] in FINAL_STATES:
                raise Conflict(f"the job has ended already ({record.doc['state']})")
            if record.doc["state"] == "running" and record.doc.get("stage") == "finishing":
                raise Conflict(
                    "the job is already finishing: its variants are all made, and it is "
                    "done in a moment"
                )
            record.cancelled = True
            queued = record.doc["state"] == "queued"
        # a job not started yet finds itself cancelled when its worker comes free
        if not self.runner.end(job_id) and queued:
            self.fail(job_id, "cancelled before it started", "cancelled", finished=now())
        with self._changed:  # its runner records the end (a queued one's: at once, above)
            self._changed.wait_for(lambda: self._ended(job_id), CANCEL_WAIT_S)
            ended = self._jobs.get(job_id)
            if ended is not None and ended.doc["state"] == "done":
                ended.cancelled = False
                raise Conflict("the job finished before it could be cancelled")
        return self.get(job_id)

    def _ended(self, job_id: str) -> bool:
        """The job's end is recorded, or it is gone (call with the lock held)."""
        record = self._jobs.get(job_id)
        return record is None or record.doc["state"] in FINAL_STATES

    def choose(self, job_id: str, index: int) -> dict[str, Any]:
        """Mark variant ``index`` as the chosen one
        (:func:`~chitrakar.output.variants_file.pick_variant`); returns the job."""
        from ..output.variants_file import pick_variant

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

    def rename(self, job_id: str, name: str | None) -> dict[str, Any]:
        """Give the job a name or ticket (:func:`clean_name`; None or blank: none); returns the
        job. Any job may be renamed, running or not.

        Raises
        ------
        NotFound
            No such job.
        ParameterError
            The name is longer than :data:`NAME_MAX`.
        """
        cleaned = clean_name(name)
        with self._lock:
            self._record(job_id)
        self.update(job_id, name=cleaned)
        return self.get(job_id)

    # -- what the runner tells (the JobBook) ---------------------------------------------------

    def inputs(self, job_id: str) -> tuple[str, int] | None:
        """The job's photo name and variant count, None if it is not to run (lock held)."""
        record = self._jobs.get(job_id)
        if record is None or record.cancelled:
            return None
        return str(record.doc["photo"]), int(record.doc["total"])

    def photo_name(self, job_id: str) -> str:
        """The name the person gave the job's photo."""
        with self._lock:
            doc = self._jobs[job_id].doc
            return str(doc.get("photo_name") or doc["photo"])

    def finish(self, job_id: str, **fields: Any) -> None:
        """The job's variants are written: read them, and end the job in state done."""
        variants = self._read_variants(self.root / job_id)
        with self._lock:
            record = self._jobs.get(job_id)
            if record is not None:
                record.variants = variants
        self.update(job_id, state="done", stage="done", **fields)

    def clear_outputs(self, job_id: str, photo: str) -> None:
        """Remove what a cancelled job's process left in its folder; its record and photo stay."""
        folder = self.root / job_id
        for path in folder.iterdir() if folder.is_dir() else ():
            if path.name in ("job.json", photo):
                continue
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)

    def gone(self, job_id: str) -> bool:
        """Cancelled, or deleted after it was cancelled (call with the lock held)."""
        record = self._jobs.get(job_id)
        return record is None or record.cancelled

    def fail(self, job_id: str, error: str, kind: str, **fields: Any) -> None:
        """End a job in state error: ``error`` in the Studio's words, ``kind`` its type (a
        key of :data:`~chitrakar.web.jobs.HINTS`, or an error class's name)."""
        self.update(job_id, state="error", error=error, error_type=kind, **fields)

    def update(self, job_id: str, **fields: Any) -> None:
        """Record the job's new fields and write its ``job.json`` (a write that fails, on a
        full disk, is logged: the record the server shows keeps them)."""
        with self._lock:
            record = self._jobs.get(job_id)
            if record is None:
                return  # deleted meanwhile (cancelled while queued, then deleted)
            record.doc.update(fields)
            record.version += 1
            self._changed.notify_all()
        try:
            self._save(job_id)
        except OutputError as exc:
            log.warning("job %s: its job.json is not written: %s", job_id, exc)

    def _save(self, job_id: str) -> None:
        with self._write_lock:
            # the latest state, whoever changed it last: the file never goes backwards
            with self._lock:
                record = self._jobs.get(job_id)
                if record is None:
                    return  # deleted (a tombstone): its folder is gone, nothing to write
                text = json.dumps(record.doc, indent=1)
            atomic_write(self.root / job_id / "job.json", lambda f: f.write(text.encode()))

    def running(self) -> int:
        """How many job processes are running now."""
        return self.runner.running()

    def close(self) -> None:
        """End every job process and runner; jobs not finished are marked interrupted."""
        self.runner.close()
        with self._lock:
            waiting = [i for i, r in self._jobs.items() if r.doc["state"] == "queued"]
        for job_id in waiting:
            self.fail(job_id, SHUT_DOWN_BEFORE, "interrupted")
        self._unlock()  # another server may use the data folder now


def _never_held(job_id: str) -> str | None:
    return None


def clean_name(name: str | None) -> str | None:
    """A sitter's name or ticket as a job keeps it: NFC, controls and separators as spaces,
    invisible format characters dropped (but the joiners that Indic scripts and emoji are
    written with), runs of spaces as one, trimmed; None when nothing is left.

    Raises
    ------
    ParameterError
        Longer than :data:`NAME_MAX` characters.

    Examples
    --------
    >>> clean_name("  Ana\tMaría  ")
    'Ana María'
    >>> clean_name("   ") is None
    True
    """
    if name is None:
        return None
    text = unicodedata.normalize("NFC", name)
    text = "".join(_name_character(c) for c in text)
    text = " ".join(text.split())
    if len(text) > NAME_MAX:
        raise ParameterError(
            f"a name or ticket is at most {NAME_MAX} characters, got {len(text)}", param="name"
        )
    return text or None


def _name_character(c: str) -> str:
    kind = unicodedata.category(c)
    if kind == "Cf":
        return c if c in _JOINERS else ""
    return " " if kind[0] in "CZ" else c


def camera_photo_name(suffix: str, when: datetime | None = None) -> str:
    """The file name of a photo a camera took at ``when`` (default: now, this machine's local
    time), as :data:`CAMERA_PHOTO` reads it back.

    Examples
    --------
    >>> camera_photo_name("jpg", datetime(2026, 12, 24, 14, 5, 9))
    'camera-2026-12-24-140509.jpg'
    """
    return f"camera-{(when or datetime.now()):%Y-%m-%d-%H%M%S}.{suffix}"


def camera_name(photo_name: str) -> str | None:
    """The name a camera's photo gives its job: when it was taken (``camera 2026-12-24
    14:05:09``), or None for another photo.

    Examples
    --------
    >>> camera_name("camera-2026-12-24-140509.jpg")
    'camera 2026-12-24 14:05:09'
    >>> camera_name("me.png") is None
    True
    """
    match = CAMERA_PHOTO.fullmatch(photo_name)
    if match is None:
        return None
    day, hours, minutes, seconds = match.groups()
    return f"camera {day} {hours}:{minutes}:{seconds}"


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
        "name": (str, type(None)),  # none in a job.json older than names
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
    if not 1 <= doc["total"] <= STUDIO_MAX_VARIANTS or not 0 <= doc["done"] <= doc["total"]:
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
            "name",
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
    # "How long can you sit?": the time asked, the points chosen, the planned time
    out["draw_time"] = None if variants is None else variants.get("draw_time")
    listed = (variants or {}).get("variants", [])
    # the pen and size the gallery's pictures are drawn with (the portrait's parameters)
    drawn = (variants or {}).get("params") or {}
    out["drawing"] = {
        "size_mm": drawn.get("size_mm", PortraitParams.size_mm),
        "pen_mm": drawn.get("pen_mm", PortraitParams.pen_mm),
    }
    # what the likeness numbers are, in the words of the CLI and the contact sheet
    out["likeness_meaning"] = likeness_meaning(variant_ranked_by(v) for v in listed)
    out["variants"] = [
        {
            "index": v["index"],
            "seed": v["seed"],
            "likeness": variant_likeness(v),
            # what that number follows: "identity" (dlib), "landmarks" or
            # "tone" (no face found)
            "ranked_by": variant_ranked_by(v),
            "correlation": None if v.get("score") is None else v["score"].get("correlation"),
            "length_px": v["length_px"],
            "points": v["points"],
            # the longest stretch of an edge over the background; "scratch" flags one longer
            # than chitrakar.curve.scratch.SCRATCH_SHARE of the long side (the gallery marks it)
            "background_px": (v.get("scratch") or {}).get("longest_background_px"),
            "background_share": (v.get("scratch") or {}).get("longest_background_share"),
            "scratch": bool((v.get("scratch") or {}).get("scratches", 0)),
            # the variant's looks (issue 29; None in files from before the styles)
            "style": v.get("style"),
        }
        for v in listed
    ]
    return out
