"""The Studio's job processes: each job runs in a process of its own, at most ``max_jobs`` at once.

``spawn``: the server has threads, and forking a threaded process can deadlock the child. The
process (:func:`chitrakar.web.jobs.run_job`) calls :func:`chitrakar.variants.make_variants` with
one worker and reports over a pipe; a thread of the server's pool waits for it and tells the
job records (:class:`JobBook`, the store) what happened: they are the only writer of
``job.json``. The jobs beyond ``max_jobs`` wait in the pool's queue (state ``queued``). A
process of its own per job, rather than a shared pool, so that one job that crashes (a numba
segfault, the OOM killer) fails only itself, and so that a job can be ended at shutdown.
"""

from __future__ import annotations

import multiprocessing
import os
import re
import signal
import threading
import time
import traceback
from concurrent.futures import ThreadPoolExecutor
from datetime import UTC, datetime
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import Any, Protocol

from ..errors import ChitrakarError
from ..machine.config import DrawingConfig
from ..params import PortraitParams
from .jobs import message as in_studio_words
from .jobs import run_job

SHUT_DOWN_BEFORE = "interrupted: the server shut down before this job started"


def now() -> str:
    """The time as a job's record says it (UTC, milliseconds)."""
    return datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


class JobBook(Protocol):
    """What the runner asks of the job records and tells them
    (:class:`~chitrakar.web.store.JobStore`)."""

    def inputs(self, job_id: str) -> tuple[str, int] | None:
        """The job's photo name and variant count, or None if it is not to run (cancelled or
        deleted); called with the shared lock held."""

    def gone(self, job_id: str) -> bool:
        """True if the job was cancelled or deleted; called with the shared lock held."""

    def update(self, job_id: str, **fields: Any) -> None:
        """Record the job's new fields (state, stage, done, times)."""

    def fail(self, job_id: str, error: str, kind: str, **fields: Any) -> None:
        """End the job in state error."""

    def finish(self, job_id: str, **fields: Any) -> None:
        """End the job in state done (its variants are written)."""

    def photo_name(self, job_id: str) -> str:
        """The name the person gave the job's photo."""

    def clear_outputs(self, job_id: str, photo: str) -> None:
        """Remove what a cancelled job's process left in its folder."""


class JobRunner:
    """Runs the jobs of ``root/<id>/`` in processes of their own and tells ``book`` how they go.

    Parameters
    ----------
    root : Path
        The jobs' folder (``DATA/jobs``).
    max_jobs : int
        Job processes that may run at once.
    book : JobBook
        The job records.
    lock : threading.Lock
        The records' lock, shared: a job is started, or found cancelled, in one step.
    """

    def __init__(self, root: Path, max_jobs: int, book: JobBook, lock: threading.Lock) -> None:
        self.root = root
        self._book = book
        self._lock = lock
        self._processes: dict[str, BaseProcess] = {}
        self._closing = False
        self._pool = ThreadPoolExecutor(max_jobs, thread_name_prefix="chitrakar-job")

    @property
    def closing(self) -> bool:
        """True once :meth:`close` began (read it with the lock held)."""
        return self._closing

    def submit(
        self,
        job_id: str,
        params: PortraitParams,
        sizing: tuple[float, DrawingConfig] | None = None,
    ) -> None:
        """Queue the job; it runs when a worker is free (``sizing``: :func:`run_job`'s)."""
        self._pool.submit(self._run, job_id, params, sizing)

    def process(self, job_id: str) -> BaseProcess | None:
        """The job's process while it runs."""
        with self._lock:
            return self._processes.get(job_id)

    def end(self, job_id: str) -> bool:
        """End the job's process if it runs (its runner sees the end and records why); True if
        one was running."""
        process = self.process(job_id)
        if process is None:
            return False
        _terminate(process)
        return True

    def running(self) -> int:
        """How many job processes are running now."""
        with self._lock:
            return len(self._processes)

    def close(self) -> None:
        """End every job process and wait for their runners; queued jobs never start."""
        with self._lock:
            self._closing = True
            processes = list(self._processes.values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            _terminate(process)
        self._pool.shutdown(wait=True)

    def _run(
        self, job_id: str, params: PortraitParams, sizing: tuple[float, DrawingConfig] | None
    ) -> None:
        try:
            self._execute(job_id, params, sizing)
        except ChitrakarError as exc:
            # the server's own trouble in words (a full disk: OutputError), not a bug
            try:
                self._book.fail(job_id, in_studio_words(exc), type(exc).__name__, finished=now())
            except Exception:
                traceback.print_exc()
        except Exception as exc:
            # never leave a job "running" with nobody watching it (disk full, no processes)
            traceback.print_exc()
            try:
                why = f"internal error: {type(exc).__name__}: {exc}"
                self._book.fail(job_id, why, "internal", finished=now())
            except Exception:
                traceback.print_exc()

    def _execute(
        self, job_id: str, params: PortraitParams, sizing: tuple[float, DrawingConfig] | None
    ) -> None:
        ctx = multiprocessing.get_context("spawn")
        with self._lock:
            inputs = None if self._closing else self._book.inputs(job_id)
        if inputs is None:
            return  # a cancelled job was marked so when it was cancelled (or deleted)
        photo, count = inputs
        reader, writer = ctx.Pipe(duplex=False)
        process = ctx.Process(
            target=run_job,
            args=(str(self.root / job_id), photo, params, count, writer, os.getpid(), sizing),
            name=f"chitrakar-job-{job_id[:8]}",
            daemon=True,  # ended with the server if it exits without closing the store
        )
        started = time.monotonic()
        self._book.update(job_id, state="running", stage="starting", started=now())
        try:
            with self._lock:
                if not self._closing and not self._book.gone(job_id):
                    process.start()
                    self._processes[job_id] = process
        except BaseException:
            reader.close()
            raise
        finally:
            writer.close()  # the child has its own end; EOF on ours means it has exited
        if process.pid is None:  # the store closed (or the job was cancelled) meanwhile
            reader.close()
            process.close()
            with self._lock:
                cancelled = self._book.gone(job_id)
            if cancelled:
                self._book.fail(job_id, "cancelled before it started", "cancelled", finished=now())
            else:
                self._book.fail(job_id, SHUT_DOWN_BEFORE, "interrupted", finished=now())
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
                cancelled = self._book.gone(job_id)
            code = process.exitcode
            process.close()
        seconds = round(time.monotonic() - started, 2)
        if outcome is not None and outcome[0] == "done":
            self._book.finish(job_id, done=count, finished=now(), seconds=seconds)
        elif outcome is not None:
            message = _named(str(outcome[2]), photo, self._book.photo_name(job_id))
            self._book.fail(job_id, message, str(outcome[1]), finished=now(), seconds=seconds)
        elif cancelled:
            self._book.clear_outputs(job_id, photo)  # half-written variants and .tmp files
            self._book.fail(job_id, "cancelled", "cancelled", finished=now(), seconds=seconds)
        else:
            why, kind = _ended(code, closing)
            self._book.fail(job_id, why, kind, finished=now(), seconds=seconds)

    def _progress(self, job_id: str, message: tuple[Any, ...]) -> None:
        if message[0] == "stage":
            self._book.update(job_id, stage=str(message[1]))
        elif message[0] == "variant":
            done, total = int(message[1]), int(message[2])
            self._book.update(job_id, stage="finishing" if done >= total else "variants", done=done)


def _named(message: str, photo: str, name: str) -> str:
    """``message`` saying ``name``, the photo's name as the person gave it (a camera's frame,
    an upload), where it names ``photo``, the job's own copy of it (``photo.jpg``), or its path.

    >>> _named("no face found on /data/jobs/ab/photo.jpg", "photo.jpg", "camera-1.jpg")
    'no face found on camera-1.jpg'
    >>> _named("photo.jpg: not an image", "photo.jpg", "me.png")
    'me.png: not an image'
    """
    return re.sub(rf"(?<![\w.-])(?:[^\s:]*/)?{re.escape(photo)}(?![\w-])", lambda _: name, message)


def _terminate(process: BaseProcess) -> None:
    try:
        process.terminate()
    except ValueError:
        pass  # closed by its runner meanwhile: it ended on its own


def _ended(code: int | None, closing: bool) -> tuple[str, str]:
    """Why a job's process ended without a word, and the kind of error that is."""
    if closing:
        return "interrupted: the server shut down while this job was running", "interrupted"
    if code is not None and code < 0:
        # a signal from outside (the OOM killer, a kill) or a crash (SIGSEGV): not the input
        name = signal.Signals(-code).name if -code in signal.valid_signals() else str(-code)
        return f"the job's process was ended by signal {name} (exit code {code})", "killed"
    return f"the job's process stopped unexpectedly (exit code {code})", "internal"
