"""Many photos, one folder each: a batch on this machine's cores or on a Dask cluster.

Each photo becomes ``OUT/<photo stem>/`` holding what ``chitrakar portrait PHOTO -o
OUT/<stem>`` writes (or, with ``variants > 1``, what ``--variants K`` writes), made by the
same functions with the same seed, so each curve is the one ``portrait`` makes, vertex for
vertex. ``OUT/summary.csv`` and ``OUT/summary.json`` list every photo (status, seconds, points,
likeness and the measure it follows, error), rewritten atomically as each one ends.

* **Where the work runs.** :func:`run_batch` sends each photo's job (:class:`PhotoJob`) to
  :func:`make_photo` in a process pool on this machine (forked workers that import and load
  the kernels once each: :func:`chitrakar.warm.warm`), or on a Dask cluster (``scheduler=``;
  the ``cluster`` extra), whose workers load the kernels when they join (a worker plugin).
* **Who writes.** Each photo's folder is written as a whole
  (:func:`chitrakar.output.outdir.staged_folder`: nothing of a photo is in ``OUT`` until all
  of it is). A local worker writes it itself. A cluster's workers never write into ``OUT``
  (they may not see this machine's files): the job carries the photo's bytes, the worker
  makes the portrait in a temporary folder of its own and returns the files' bytes, and this
  process writes the folder. So no shared file system is needed, and a worker lost
  mid-photo leaves nothing behind while the scheduler runs its photo again elsewhere.
* **Failures and reruns.** A photo that fails (no face, unreadable) is reported and the batch
  goes on; a photo whose folder is finished with the same options (and seed, when one is
  given) is skipped (:func:`finished_outcome`).
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import json
import math
import os
import tempfile
import time
from collections.abc import Callable, Generator, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ._fileio import atomic_write, load_json, read_input
from .errors import ChitrakarError, DeviceError, ParameterError
from .params import MAX_VARIANTS, PortraitParams, flag, replay_command
from .warm import Choices

if TYPE_CHECKING:
    from .output.portrait import Portrait

#: The file name suffixes a folder's photos are found by (lower case).
PHOTO_SUFFIXES = frozenset(".jpg .jpeg .png .tif .tiff .webp .ppm .pgm .bmp .gif".split())
#: The summary's columns, in order (``summary.csv``; the keys of ``summary.json``'s rows).
COLUMNS = ("photo", "status", "seconds", "points", "likeness", "likeness_by", "error")
SUMMARY_FORMAT = "chitrakar-batch"
#: A photo's likeness and what it follows (:attr:`PhotoOutcome.likeness_by`).
Likeness = tuple[float, str]
#: Seconds to wait for a Dask scheduler to answer.
CONNECT_TIMEOUT_S = 30.0
#: Seconds a TCP connection to the scheduler's port may take to open before Dask's own wait
#: (:data:`CONNECT_TIMEOUT_S`) decides; a refused one fails at once (:func:`connect_scheduler`).
PROBE_TIMEOUT_S = 3.0


@dataclass(frozen=True)
class PhotoJob:
    """One photo's work, as sent to a worker (picklable).

    Attributes
    ----------
    photo : str
        The photo as given (a path or ``sample:NAME``): the summary's name for it.
    path : str
        Its absolute path (or ``sample:NAME``): what ``curve.json`` records and replays.
    folder : str
        The photo's output folder (absolute), named in the replay command.
    params : PortraitParams
        With a concrete seed, drawn here before sending, so a photo run again after a lost
        worker gives the same curve.
    variants : int
    stages : bool
        Write ``stages.png``.
    require_face : bool
        Refuse a photo with no face (as ``portrait`` without ``--allow-no-face``).
    data : bytes, optional
        The photo file's bytes, for a worker that may not see ``path`` (a cluster).
    write : bool
        The worker writes ``folder`` itself (it sees this machine's files: a local worker),
        instead of returning the files' bytes.
    """

    photo: str
    path: str
    folder: str
    params: PortraitParams
    variants: int = 1
    stages: bool = True
    require_face: bool = True
    data: bytes | None = None
    write: bool = False


@dataclass(frozen=True)
class PhotoOutcome:
    """What became of one photo: a row of the summary, and the files made (bytes by the path
    inside the photo's folder; empty unless ``status`` is ``done``)."""

    photo: str
    folder: str
    status: str  # done, skipped, failed (pending in a summary written mid-batch)
    seconds: float | None = None
    points: int | None = None
    likeness: float | None = None
    #: What ``likeness`` follows: a key of :data:`chitrakar.output.score.RANKED_BY`
    #: (``identity``, dlib's; ``landmarks``, its fallback; ``tone``, no face found).
    likeness_by: str | None = None
    error: str | None = None
    files: dict[str, bytes] = field(default_factory=dict, repr=False)
    #: The worker wrote the folder itself (:attr:`PhotoJob.write`).
    written: bool = False

    def row(self) -> dict[str, Any]:
        """The summary's row (:data:`COLUMNS`)."""
        seconds = None if self.seconds is None else round(self.seconds, 3)
        likeness = None if self.likeness is None else round(self.likeness, 4)
        return {
            "photo": self.photo,
            "status": self.status,
            "seconds": seconds,
            "points": self.points,
            "likeness": likeness,
            "likeness_by": self.likeness_by,
            "error": self.error,
        }


@dataclass(frozen=True)
class BatchReport:
    """What :func:`run_batch` did, one outcome per photo in the order given."""

    outcomes: tuple[PhotoOutcome, ...]
    seconds: float

    def count(self, status: str) -> int:
        """How many photos ended with ``status``."""
        return sum(o.status == status for o in self.outcomes)

    @property
    def failed(self) -> tuple[PhotoOutcome, ...]:
        return tuple(o for o in self.outcomes if o.status == "failed")


# --- what the batch is made of -----------------------------------------------------------


def find_photos(sources: Iterable[str]) -> list[str]:
    """The photos of ``sources``: each file (or ``sample:NAME``) as given, and each folder's
    photo files (by :data:`PHOTO_SUFFIXES`, hidden files left out, not recursing), sorted.

    Raises
    ------
    ParameterError
        A source does not exist, or none of them holds a photo.
    """
    photos: list[str] = []
    for source in sources:
        if source.startswith("sample:"):
            photos.append(source)
            continue
        path = Path(source)
        if path.is_dir():
            photos += sorted(
                str(p)
                for p in path.iterdir()
                if p.suffix.lower() in PHOTO_SUFFIXES and not p.name.startswith(".") and p.is_file()
            )
        elif path.exists():
            photos.append(source)
        else:
            raise ParameterError(f"{source}: no such file or folder", param="photos")
    if not photos:
        raise ParameterError(
            "no photos found (a folder's photos are its "
            f"{', '.join(sorted(PHOTO_SUFFIXES))} files)",
            param="photos",
        )
    return photos


def folder_name(photo: str) -> str:
    """The name of ``photo``'s output folder: its file stem (``sample:NAME``: NAME)."""
    if photo.startswith("sample:"):
        return photo.removeprefix("sample:") or "sample"
    return Path(photo).stem or "portrait"


def plan_jobs(
    photos: Sequence[str],
    params: PortraitParams,
    out: Path,
    *,
    variants: int = 1,
    stages: bool = True,
    require_face: bool = True,
) -> list[PhotoJob]:
    """One :class:`PhotoJob` a photo, each with its seed (``params.seed``, or one drawn a
    photo: a given seed makes every photo's curve the one ``portrait --seed`` makes).

    Raises
    ------
    ParameterError
        Impossible parameters, or two photos that would share an output folder.
    """
    if not 1 <= variants <= MAX_VARIANTS:
        raise ParameterError(
            f"variants must be between 1 and {MAX_VARIANTS}, got {variants}", param="variants"
        )
    params.validate()
    out = Path(out).absolute()
    seen: dict[str, str] = {}
    jobs = []
    for photo in dict.fromkeys(photos):  # a photo named twice is made once
        name = folder_name(photo)
        if name in seen:
            raise ParameterError(
                f"{seen[name]} and {photo} would both be written to {out / name}/: "
                "rename one, or run them in separate batches",
                param="photos",
            )
        seen[name] = photo
        path = photo if photo.startswith("sample:") else str(Path(photo).resolve())
        jobs.append(
            PhotoJob(
                photo=photo,
                path=path,
                folder=str(out / name),
                params=params.with_seed(),
                variants=variants,
                stages=stages,
                require_face=require_face,
            )
        )
    return jobs


# --- one photo (what a worker runs) -----------------------------------------------------


def make_photo(job: PhotoJob) -> PhotoOutcome:
    """Make ``job``'s portrait (or variants) in a temporary folder; its files as bytes.

    Runs in a worker. Every :class:`~chitrakar.errors.ChitrakarError` (and any other error)
    becomes a ``failed`` outcome with a one-line message, so one photo never stops a batch.
    """
    start = time.perf_counter()
    ensure_warm(Choices(job.params.stippler, job.params.solver, job.params.uncross))
    try:
        if job.write:
            from .output.outdir import staged_folder

            with staged_folder(Path(job.folder)) as staging:
                points, likeness = _make_into(job, job.path, staging)
            files: dict[str, bytes] = {}
        else:
            points, likeness, files = _make_files(job)
    except ChitrakarError as error:
        return _failed(job, start, error.render(flag))
    except Exception as error:  # a bug: reported for this photo, the others go on
        return _failed(job, start, f"internal error: {type(error).__name__}: {error}")
    return PhotoOutcome(
        job.photo,
        job.folder,
        "done",
        seconds=time.perf_counter() - start,
        points=points,
        likeness=None if likeness is None else likeness[0],
        likeness_by=None if likeness is None else likeness[1],
        files=files,
        written=job.write,
    )


def _make_files(job: PhotoJob) -> tuple[int, Likeness | None, dict[str, bytes]]:
    """``job`` made in a temporary folder (in memory where there is one: ``/dev/shm``):
    its points, likeness and files."""
    scratch = "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else None
    with tempfile.TemporaryDirectory(prefix="chitrakar-batch-", dir=scratch) as tmp:
        work = Path(tmp) / "out"
        work.mkdir()
        source = job.path
        if job.data is not None:
            # the worker reads a copy of the photo under its own name (curve.json's
            # "source"); the path it records is the one the client knows (below)
            source = str(Path(tmp) / Path(job.path).name)
            Path(source).write_bytes(job.data)
        points, likeness = _make_into(job, source, work)
        files = {
            p.relative_to(work).as_posix(): p.read_bytes()
            for p in sorted(work.rglob("*"))
            if p.is_file()
        }
    if job.data is not None:
        files = {
            k: _source_path_as(v, job.path) if k.endswith("curve.json") else v
            for k, v in files.items()
        }
    return points, likeness, files


def _failed(job: PhotoJob, start: float, message: str) -> PhotoOutcome:
    return PhotoOutcome(
        job.photo, job.folder, "failed", seconds=time.perf_counter() - start, error=message
    )


def _make_into(job: PhotoJob, source: str, work: Path) -> tuple[int, Likeness | None]:
    """The portrait (or variants) of ``job`` into ``work``; its points and likeness (scored as
    ``portrait`` and ``score`` score it: :func:`chitrakar.output.score.resolve_identity`)."""
    folder = Path(job.folder)
    if job.variants == 1:
        from .pipeline import portrait_into_folder, prepare_portrait

        prepared = prepare_portrait(source, job.params, require_face=job.require_face)
        portrait, _ = portrait_into_folder(
            prepared,
            job.params,
            work,
            command=lambda p: replay(job, p.params, folder, p.curve.tour_info.kicks),
            stages=job.stages,
        )
        return len(portrait.curve.vertices), _portrait_likeness(portrait)
    from .variants import make_variants

    doc = make_variants(
        source,
        job.params,
        job.variants,
        work,
        workers=1,  # the batch's workers are the parallelism
        stages=job.stages,
        command_for=lambda p, vfolder: replay(job, p, folder / vfolder.name, 0),
        require_face=job.require_face,
    )
    return job.params.points, _best_variant_likeness(doc)


def _portrait_likeness(portrait: Portrait) -> Likeness | None:
    """As ``portrait`` says it: the face as drawn, else (no face found) the tone's SSIM."""
    face = portrait.face_likeness
    if face is not None:
        return face.value, face.ranked_by
    tone = portrait.tone_ssim
    return None if tone is None or not math.isfinite(tone.ssim) else (tone.ssim, "tone")


def _best_variant_likeness(doc: dict[str, Any]) -> Likeness | None:
    """The likeness of a variants.json's most alike variant, and what it follows
    (:func:`chitrakar.output.variants_file.variant_likeness`)."""
    from .output.variants_file import variant_likeness, variant_ranked_by

    scored = [(variant_likeness(v), variant_ranked_by(v)) for v in doc["variants"]]
    known = [(value, by) for value, by in scored if value is not None and by is not None]
    return max(known, default=None, key=lambda pair: pair[0])


def replay(job: PhotoJob, params: PortraitParams, folder: Path, kicks: int) -> list[str]:
    """The ``chitrakar portrait`` command recorded in a curve of ``job``: the one that makes
    the same curve again (:func:`chitrakar.params.replay_command`)."""
    argv = replay_command(job.path, params, folder, kicks)
    return argv if job.require_face else [*argv, "--allow-no-face"]


def _source_path_as(curve_json: bytes, path: str) -> bytes:
    """``curve.json`` naming ``path`` as where its photo is (not the worker's copy)."""
    doc = json.loads(curve_json)
    doc["source_path"] = path
    # as output.export writes it (floats as repr: the vertices' text is unchanged)
    return json.dumps(doc, separators=(",", ":")).encode()


_WARMED: set[Choices] = set()


def ensure_warm(choices: Choices) -> None:
    """Load (or compile) the kernels of ``choices`` into this process, once."""
    if choices in _WARMED:
        return
    from . import warm

    try:
        warm.warm(choices)
    except Exception:  # warming is only a head start: the photo's own run reports a problem
        pass
    _WARMED.add(choices)


# --- a finished folder ------------------------------------------------------------------


def finished_outcome(job: PhotoJob, *, seed_given: bool) -> PhotoOutcome | None:
    """A ``skipped`` outcome if ``job.folder`` already holds this job's result: its files, a
    ``curve.json`` (``variants.json``) of the same photo, made with the same parameters, and
    the same seed when one was given; else None."""
    folder = Path(job.folder)
    single = job.variants == 1
    listed = folder / ("curve.json" if single else "variants.json")
    try:
        doc = load_json(read_input(listed, "curve"), str(listed), what=listed.name)
    except (ChitrakarError, OSError):
        return None
    if not isinstance(doc, dict):
        return None
    # a curve.json records the style drawn (auto resolved); variants.json the style asked for
    params = job.params.with_style() if single else job.params
    wanted = json.loads(json.dumps(dataclasses.asdict(params)))
    recorded = doc.get("params")
    if not isinstance(recorded, dict):
        return None
    if single:
        same_seed = recorded.get("seed") == wanted["seed"] or not seed_given
        recorded = {k: v for k, v in recorded.items() if k != "seed"}
        same_photo = doc.get("source_path") == job.path
        names = _single_files(job.stages)
    else:
        same_seed = doc.get("base_seed") == wanted["seed"] or not seed_given
        same_photo = doc.get("source") == Path(job.path).name or doc.get("source") == job.path
        variants = doc.get("variants")
        if not isinstance(variants, list) or len(variants) != job.variants:
            return None
        names = ["contact-sheet.png"] + [
            f"variant-{k:02d}/{name}"
            for k in range(1, job.variants + 1)
            for name in _single_files(job.stages)
        ]
    wanted.pop("seed")
    if recorded != wanted or not same_seed or not same_photo:
        return None
    if not all((folder / name).is_file() for name in names):
        return None
    if single:
        points, likeness = doc.get("points"), _recorded_likeness(doc)
    else:
        points, likeness = job.params.points, _best_variant_likeness(doc)
    return PhotoOutcome(
        job.photo,
        job.folder,
        "skipped",
        seconds=0.0,
        points=points if isinstance(points, int) else None,
        likeness=None if likeness is None else likeness[0],
        likeness_by=None if likeness is None else likeness[1],
    )


def _single_files(stages: bool) -> list[str]:
    names = ["curve.json", "curve.svg", "curve.png", "tone.png"]
    return [*names, "stages.png"] if stages else names


def _recorded_likeness(doc: dict[str, Any]) -> Likeness | None:
    """A finished curve.json's likeness, read as a variant's is (the face, else the tone)."""
    from .output.variants_file import variant_likeness, variant_ranked_by

    value, by = variant_likeness(doc), variant_ranked_by(doc)
    return None if value is None or by is None else (value, by)


# --- writing ----------------------------------------------------------------------------


def write_photo_folder(outcome: PhotoOutcome) -> PhotoOutcome:
    """Write a ``done`` outcome's files into its folder, all at once; the outcome (``failed``
    with the reason if the folder cannot be written)."""
    if outcome.status != "done" or outcome.written:
        return outcome
    from .output.outdir import staged_folder

    try:
        with staged_folder(Path(outcome.folder)) as staging:
            for name, data in outcome.files.items():
                atomic_write(staging / name, lambda f, data=data: f.write(data))  # type: ignore[misc]
    except ChitrakarError as error:
        return dataclasses.replace(outcome, status="failed", error=error.render(flag), files={})
    return dataclasses.replace(outcome, files={})


def write_summary(
    out: Path, outcomes: Sequence[PhotoOutcome], *, params: PortraitParams, variants: int
) -> None:
    """``OUT/summary.csv`` and ``OUT/summary.json``, each written atomically."""
    rows = [o.row() for o in outcomes]
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows({k: "" if v is None else v for k, v in r.items()} for r in rows)
    counts = {s: sum(r["status"] == s for r in rows) for s in ("done", "skipped", "failed")}
    doc = {
        "format": SUMMARY_FORMAT,
        "version": 1,
        "params": {k: v for k, v in dataclasses.asdict(params).items() if k != "seed"},
        "seed": params.seed,
        "variants": variants,
        "counts": counts,
        "photos": [
            {**r, "folder": Path(o.folder).name} for r, o in zip(rows, outcomes, strict=True)
        ],
    }
    data = text.getvalue().encode()
    atomic_write(Path(out) / "summary.csv", lambda f: f.write(data))
    blob = json.dumps(doc, indent=1).encode()
    atomic_write(Path(out) / "summary.json", lambda f: f.write(blob))


# --- the batch --------------------------------------------------------------------------


def run_batch(
    jobs: Sequence[PhotoJob],
    out: Path,
    *,
    seed_given: bool,
    jobs_at_once: int | None = None,
    scheduler: str | None = None,
    on_done: Callable[[PhotoOutcome], None] | None = None,
) -> BatchReport:
    """Make every job's folder in ``out``, skipping the finished ones; the summary.

    Parameters
    ----------
    jobs : sequence of PhotoJob
        From :func:`plan_jobs`.
    out : Path
        Where each photo's folder and the summary go.
    seed_given : bool
        The seed was the user's (a finished folder must then have it to be skipped).
    jobs_at_once : int, optional
        Worker processes on this machine (default: one per core); ignored with ``scheduler``.
    scheduler : str, optional
        A Dask scheduler's address (``tcp://HOST:PORT``): run the photos on its workers.
    on_done : callable, optional
        Called in this process with each photo's outcome as it ends (skipped ones first).

    Raises
    ------
    DeviceError
        The scheduler cannot be reached (or ``distributed`` is missing:
        :class:`~chitrakar.errors.MissingDependencyError`).
    """
    start = time.perf_counter()
    if not jobs:
        raise ParameterError("no photos to make", param="photos")
    params = jobs[0].params
    outcomes: dict[str, PhotoOutcome] = {
        j.folder: PhotoOutcome(j.photo, j.folder, "pending") for j in jobs
    }
    order = [j.folder for j in jobs]

    def record(outcome: PhotoOutcome) -> None:
        outcomes[outcome.folder] = outcome
        write_summary(
            out,
            [outcomes[f] for f in order],
            params=params if seed_given else dataclasses.replace(params, seed=None),
            variants=jobs[0].variants,
        )
        if on_done is not None:
            on_done(outcome)

    todo = []
    for job in jobs:
        skipped = finished_outcome(job, seed_given=seed_given)
        if skipped is not None:
            record(skipped)
            continue
        refused = _refused_folder(job)
        if refused is not None:
            record(refused)
            continue
        todo.append(job)
    if todo:
        made = (
            _on_cluster(todo, scheduler)
            if scheduler is not None
            else _on_this_machine(todo, jobs_at_once)
        )
        # closed at once on an error or Ctrl-C too: that stops the workers
        with contextlib.closing(made):
            for outcome in made:
                record(write_photo_folder(outcome))
    return BatchReport(tuple(outcomes[f] for f in order), time.perf_counter() - start)


def _refused_folder(job: PhotoJob) -> PhotoOutcome | None:
    """A ``failed`` outcome, before any work, for a folder a run must not replace."""
    from .output.outdir import check_output_folder

    try:
        check_output_folder(Path(job.folder))
    except ChitrakarError as error:
        return PhotoOutcome(job.photo, job.folder, "failed", error=error.render(flag))
    return None


def default_jobs() -> int:
    """Worker processes by default: the cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


# --- on this machine --------------------------------------------------------------------


def _init_local(choices: Choices, parent_pid: int) -> None:
    """A local worker's start: end with the batch, have the kernels (inherited from the
    parent, loaded by it), then keep the collector away from the long-lived objects numba and
    scipy made (chitrakar.cli.main)."""
    import gc
    import signal

    from .worker import die_with_parent

    die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C: the batch stops its workers
    ensure_warm(choices)
    gc.collect()
    gc.freeze()
    gc.enable()


def _on_this_machine(
    jobs: Sequence[PhotoJob], workers: int | None
) -> Generator[PhotoOutcome, None, None]:
    """Each job's outcome, as it ends, from a pool of forked processes.

    A worker process that dies (killed, out of memory) breaks the pool: every photo not yet
    made goes to a fresh pool, as a cluster's scheduler does, and a photo whose worker was
    lost :data:`LOST_WORKER_ATTEMPTS` times fails.
    """
    from concurrent.futures import FIRST_COMPLETED, wait
    from concurrent.futures.process import BrokenProcessPool

    from . import pipeline  # noqa: F401  (imported once here: the workers inherit it)

    if workers is not None and workers < 1:
        raise ParameterError(f"jobs must be at least 1, got {workers}", param="jobs")
    count = workers or default_jobs()
    choices = Choices(jobs[0].params.stippler, jobs[0].params.solver, jobs[0].params.uncross)
    # loaded here once, before the workers fork: each inherits them (no load of its own)
    ensure_warm(choices)
    lost = [0] * len(jobs)
    # a local worker sees OUT: it writes the photo's folder itself (no copy through a pipe)
    local = [dataclasses.replace(job, write=True) for job in jobs]
    left = list(range(len(jobs)))
    while left:
        pool = _local_pool(max(1, min(len(left), count)), choices)
        try:
            pending = {pool.submit(make_photo, local[i]): i for i in left}
            left = []
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    i = pending.pop(future)
                    try:
                        outcome = future.result()
                    except BrokenProcessPool as error:
                        lost[i] += 1
                        if lost[i] < LOST_WORKER_ATTEMPTS:
                            left.append(i)
                            continue
                        outcome = PhotoOutcome(
                            jobs[i].photo,
                            jobs[i].folder,
                            "failed",
                            error=f"its worker process was lost {lost[i]} times ({error})",
                        )
                    yield outcome
        finally:
            _stop(pool)
        left.sort()


#: How many times a photo's local worker process may be lost before the photo fails (as
#: Dask's ``distributed.scheduler.allowed-failures``, 3, lets a cluster's workers).
LOST_WORKER_ATTEMPTS = 4


def _local_pool(count: int, choices: Choices) -> Any:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from .worker import prepare_die_with_parent

    prepare_die_with_parent()
    return ProcessPoolExecutor(
        count,
        mp_context=multiprocessing.get_context("fork"),
        initializer=_init_local,
        initargs=(choices, os.getpid()),
    )


def _stop(pool: Any) -> None:
    """Stop the pool's processes at once (after the last photo, an error or Ctrl-C)."""
    processes = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(timeout=5.0)


# --- on a Dask cluster ------------------------------------------------------------------


def _on_cluster(jobs: Sequence[PhotoJob], address: str) -> Generator[PhotoOutcome, None, None]:
    """Each job's outcome, as it ends, from the workers of the Dask scheduler at ``address``.

    The scheduler runs again, on another worker, a photo whose worker was lost (up to
    ``distributed.scheduler.allowed-failures`` times, 3 by default); the photos are sent a
    few at a time (twice the workers' threads), so a large batch's bytes are never all held
    by the scheduler at once.
    """
    from .errors import MissingDependencyError

    try:
        from distributed import Client, as_completed
    except ImportError:
        raise MissingDependencyError(
            "running on a Dask cluster needs the cluster extra: pip install 'chitrakar[cluster]'"
        ) from None
    client = connect_scheduler(address, Client)
    try:
        choices = Choices(jobs[0].params.stippler, jobs[0].params.solver, jobs[0].params.uncross)
        client.register_plugin(_warm_plugin(choices), name="chitrakar-warm")
        threads = sum(client.nthreads().values()) or 1
        queue = list(jobs)
        pending = as_completed()
        key = {}

        def send() -> None:
            job = queue.pop(0)
            future = client.submit(make_photo, _with_bytes(job), pure=False, retries=1)
            key[future.key] = job
            pending.add(future)

        for _ in range(min(len(queue), 2 * threads)):
            send()
        for future in pending:
            job = key.pop(future.key)
            try:
                outcome = future.result()
            except Exception as error:  # lost more often than the scheduler allows
                outcome = PhotoOutcome(
                    job.photo, job.folder, "failed", error=f"{type(error).__name__}: {error}"
                )
            future.release()
            if queue:
                send()
            yield outcome
    finally:
        client.close()


def connect_scheduler(address: str, client_class: Any) -> Any:
    """A ``distributed.Client`` (``client_class``) of the Dask scheduler at ``address``.

    Dask retries a refused connection until its timeout (30 s here, for a scheduler that is
    slow to answer), so first a plain TCP connection to a ``tcp://`` or ``tls://`` address's
    port is opened: refused, a name that does not resolve or a network that cannot be reached
    fails at once; one that opens, or only takes long (over :data:`PROBE_TIMEOUT_S`), is left
    to the client's own wait (:data:`CONNECT_TIMEOUT_S`).

    Raises
    ------
    DeviceError
        The scheduler cannot be reached, in one line.
    """
    import socket

    from distributed.comm.addressing import parse_address, parse_host_port

    def unreachable(why: object) -> DeviceError:
        return DeviceError(f"cannot reach the Dask scheduler at {address}: {why}")

    try:
        scheme, location = parse_address(address)
        host, port = parse_host_port(location) if scheme in ("tcp", "tls") else (None, 0)
    except ValueError as error:
        raise unreachable(error) from None
    if host is not None:
        try:
            with socket.create_connection((host, port), timeout=PROBE_TIMEOUT_S):
                pass  # it listens: the scheduler's handshake is the client's
        except TimeoutError:
            pass  # a slow network: Dask's own wait decides
        except ConnectionRefusedError:
            why = f"connection refused (no scheduler listens on {host}:{port})"
            raise unreachable(why) from None
        except socket.gaierror as error:
            raise unreachable(f"cannot resolve {host} ({error.strerror})") from None
        except OSError as error:
            raise unreachable(error.strerror or error) from None
    try:
        return client_class(address, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as error:
        raise unreachable(error) from None


def _with_bytes(job: PhotoJob) -> PhotoJob:
    """``job`` carrying its photo's bytes (a worker may not see this machine's files)."""
    if job.path.startswith("sample:"):
        return job  # the bundled samples are in every install
    try:
        data = read_input(Path(job.path), "photo")
    except ChitrakarError:
        return job  # the worker's own attempt reports the problem, for this photo only
    return dataclasses.replace(job, data=data)


def _warm_plugin(choices: Choices) -> Any:
    """A Dask worker plugin that loads the kernels of ``choices`` on each worker as it joins
    (defined here, on first use, as ``distributed`` is an optional extra)."""
    from distributed import WorkerPlugin

    class WarmKernels(WorkerPlugin):
        def __init__(self, choices: Choices) -> None:
            self.choices = choices

        def setup(self, worker: Any) -> None:
            ensure_warm(self.choices)

    return WarmKernels(choices)
