"""Photos of people are not kept for ever: jobs deleted in bulk, by age or by day.

``chitrakar serve --keep-days D`` deletes the jobs older than ``D`` days when it starts and
every :data:`SWEEP_INTERVAL_S` after (:class:`Retention`); "Delete this day's photos" deletes
the jobs made today (``POST /api/jobs/delete-day``). Both go through
:meth:`~chitrakar.web.studio.Studio.delete`, job by job: a job being drawn, one the robot's
side holds (:class:`~chitrakar.web.store.JobStore`'s ``held``: waiting in its queue) and one still
being made are kept, and the report says which and why.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Iterable
from datetime import UTC, datetime, timedelta
from typing import Any

from .jobs import Conflict, NotFound
from .studio import Studio

#: How often a running server deletes the jobs that have grown too old (s).
SWEEP_INTERVAL_S = 3600.0
log = logging.getLogger("chitrakar.web")


def delete_jobs(studio: Studio, job_ids: Iterable[str]) -> dict[str, list[dict[str, Any]]]:
    """Delete each job (:meth:`~chitrakar.web.studio.Studio.delete`) that may be deleted now.

    Returns
    -------
    dict
        ``deleted``: each deleted job's :meth:`~chitrakar.web.store.JobStore.summary`;
        ``kept``: each one kept, with its ``reason`` (being drawn, held, still being made).
    """
    deleted: list[dict[str, Any]] = []
    kept: list[dict[str, Any]] = []
    for job_id in job_ids:
        try:
            summary = studio.store.summary(job_id)
            studio.delete(job_id)
        except NotFound:
            continue  # deleted meanwhile (a person, another sweep): not this one's to report
        except Conflict as exc:
            kept.append({**summary, "reason": str(exc)})
            continue
        deleted.append(summary)
    return {"deleted": deleted, "kept": kept}


def delete_older(studio: Studio, keep_days: float, now: datetime | None = None) -> dict[str, Any]:
    """Delete the jobs made more than ``keep_days`` days before ``now`` (default: now), as
    :func:`delete_jobs` does; returns its report."""
    cutoff = (now or datetime.now(UTC)) - timedelta(days=keep_days)
    return delete_jobs(studio, studio.store.created_before(cutoff))


def describe(report: dict[str, Any], what: str) -> str:
    """One line of what a deletion did: ``"deleted 2 jobs older than 30 days (Asha, ...)"``."""

    def names(jobs: list[dict[str, Any]]) -> str:
        shown = [str(j.get("name") or j.get("photo_name") or j["id"][:8]) for j in jobs[:5]]
        return ", ".join(shown) + (f" and {len(jobs) - 5} more" if len(jobs) > 5 else "")

    deleted, kept = report["deleted"], report["kept"]
    line = f"deleted {len(deleted)} job{'' if len(deleted) == 1 else 's'} {what}"
    if deleted:
        line += f" ({names(deleted)})"
    if kept:
        line += f"; kept {len(kept)} for now ({names(kept)}: {kept[0]['reason']})"
    return line


class Retention:
    """Deletes the jobs older than ``keep_days`` days, now (:meth:`sweep`) and every
    :data:`SWEEP_INTERVAL_S` in a thread of its own (:meth:`start` to :meth:`stop`).

    Parameters
    ----------
    studio : Studio
        The application's jobs and robot.
    keep_days : float
        How many days a job is kept (at least a day's fraction above 0).
    report : callable
        Told one line (:func:`describe`) after each sweep that deleted or kept anything.
    """

    def __init__(
        self, studio: Studio, keep_days: float, report: Callable[[str], object] = log.info
    ) -> None:
        if not keep_days > 0:
            raise ValueError(f"keep_days must be above 0, got {keep_days}")
        self.studio = studio
        self.keep_days = keep_days
        self.report = report
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def sweep(self, now: datetime | None = None) -> dict[str, Any]:
        """Delete the jobs older than :attr:`keep_days` now; returns :func:`delete_jobs`' report."""
        done = delete_older(self.studio, self.keep_days, now)
        if done["deleted"] or done["kept"]:
            days = f"{self.keep_days:g} day{'' if self.keep_days == 1 else 's'}"
            self.report(describe(done, f"older than {days}"))
        return done

    def start(self, interval: float | None = None) -> None:
        """Sweep every ``interval`` seconds (default :data:`SWEEP_INTERVAL_S`) from now on,
        until :meth:`stop`."""
        self._stop.clear()
        self._thread = threading.Thread(
            target=self._run,
            args=(SWEEP_INTERVAL_S if interval is None else interval,),
            name="chitrakar-retention",
            daemon=True,
        )
        self._thread.start()

    def _run(self, interval: float) -> None:
        while not self._stop.wait(interval):
            try:
                self.sweep()
            except Exception:  # a sweep that failed (a disk gone) must not end the next ones
                log.exception("deleting the jobs older than %g days failed", self.keep_days)

    def stop(self) -> None:
        """End the sweeps (one under way finishes first)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(30)
            self._thread = None
