"""The booth's day at the robot: the drawing queue, the jobs drawn, the sheet on the robot, and
the drawings left unfinished.

:class:`RobotBook` keeps what must survive a restart in ``DATA/queue.json`` (written atomically
at each change): the jobs queued for drawing, in order; the jobs drawn (a drawing that ended
"done"); and what is on the robot's sheet (nothing: a fresh sheet; or the drawing that put
ink on it, finished or not). A fresh drawing over a used sheet needs the operator's word that
a new one is in (``new_sheet``, or "Sheet ready" for the queue). The drawings left unfinished
are read from their session state files (``variant-NN/draw.session.json``, the truth of where a
drawing stopped) when the server starts and kept as each drawing ends. Everything here is in
:meth:`RobotBook.public`, pushed to every page with the robot's status.
"""

from __future__ import annotations

import json
import logging
import threading
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from .._fileio import atomic_write
from ..devices.session_state import PLOT_FORMAT, STATE_FORMAT, STATUSES, SessionState

BOOK_FORMAT = "chitrakar-robot-queue"
#: The session state file of a variant, in its folder.
STATE_NAME = "draw.session.json"
#: The Studio's plotter's session state file of a variant (a G-code session, in lines): never
#: the robot's.
PLOT_STATE_NAME = "plot.session.json"
#: Beside it, the set-up the plotter's drawing was planned for (its paper, size, device: see
#: :class:`chitrakar.web.plotter.PlotSetup`).
PLOT_SETUP_NAME = "plot.setup.json"
#: The devices a book keeps drawings and a sheet of, and their state files.
DEVICES = ("robot", "plotter")
STATE_NAMES = {"robot": STATE_NAME, "plotter": PLOT_STATE_NAME}
STATE_FORMATS = {"robot": STATE_FORMAT, "plotter": PLOT_FORMAT}
log = logging.getLogger("chitrakar.web")


@dataclass(frozen=True)
class Queued:
    """A job waiting for the robot: its chosen variant, the digest of the plan the page showed,
    the name it is shown by, and when it was queued (ISO time)."""

    job: str
    variant: int
    plan: str
    name: str
    queued: str


@dataclass(frozen=True)
class Unfinished:
    """A drawing whose session did not finish: where it stopped (``vertex``, the last one
    acknowledged, of ``vertices``; on the plotter, G-code lines), how (``status``,
    ``message``), the planned time left from there (None until planned), why it cannot be
    resumed (``problem``; None: it can, if something was drawn) and on which ``device``; on the
    plotter, the set-up it was planned for (``setup``: the query of its plan, whose digest is
    ``plan``), when it was kept."""

    job: str
    variant: int
    status: str
    vertex: int
    vertices: int
    message: str = ""
    updated: float = 0.0
    left_s: float | None = None
    problem: str | None = None
    device: str = "robot"
    setup: dict[str, Any] | None = None
    plan: str | None = None

    @property
    def resumable(self) -> bool:
        """It can be gone on with, from where the machine stands: a drawing stopped at 0 too,
        whose first program (or lines) the machine took before any report of it, and may
        have begun on its sheet (:func:`~chitrakar.devices.resume.plan_resume` finds where
        the arm is; ``chitrakar send --resume`` goes on from 0 so)."""
        return self.problem is None

    def public(self) -> dict[str, Any]:
        return {**asdict(self), "resumable": self.resumable}


def read_state(path: Path, format: str = STATE_FORMAT) -> SessionState | None:
    """The session state in ``path`` (None: none, or not a readable one of ours, of ``format``:
    a damaged file is left for the sender to refuse, naming it)."""
    try:
        if path.is_symlink() or not path.is_file():
            return None
        state = SessionState(**json.loads(path.read_text()))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, TypeError):
        return None
    whole = (state.programs, state.vertices, state.completed, state.acknowledged)
    if (
        state.format != format
        or state.status not in STATUSES
        or not all(type(v) is int and v >= 0 for v in whole)
        or state.acknowledged > state.vertices
    ):
        return None
    return state


def unfinished_of(
    job: str, variant: int, state: SessionState | None, device: str = "robot"
) -> Unfinished | None:
    """The unfinished drawing a session state records (None: none, or it finished)."""
    if state is None or state.status == "done" or state.acknowledged >= state.vertices:
        return None
    updated = state.updated if isinstance(state.updated, int | float) else 0.0
    message = state.message if isinstance(state.message, str) else ""
    return Unfinished(
        job,
        variant,
        state.status,
        state.acknowledged,
        state.vertices,
        message,
        float(updated),
        device=device,
    )


@dataclass
class _Book:
    queue: list[Queued] = field(default_factory=list)
    drawn: dict[str, dict[str, Any]] = field(default_factory=dict)  # job -> {variant, at}
    sheet: dict[str, Any] | None = None  # {job, variant, state: drawing|drawn|unfinished, n}
    plotter_sheet: dict[str, Any] | None = None  # the same, on the Studio's plotter
    # drawings begun on a sheet so far: the sheet's ``n`` (its number, so that a confirmation
    # names the sheet it saw: another one since, even of the same job, is another number)
    sheets: int = 0


class RobotBook:
    """The queue, the jobs drawn and the sheet on the robot (persisted in ``path``), and the
    unfinished drawings (from their state files). Thread-safe; every change is written before
    it is returned from.

    Parameters
    ----------
    path : Path
        ``DATA/queue.json``; a missing one is an empty book, a damaged one is said in the log
        and read as empty (it is rewritten at the next change).
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._book = self._load()
        self._unfinished: dict[tuple[str, int, str], Unfinished] = {}

    def _load(self) -> _Book:
        try:
            doc = json.loads(self.path.read_text())
        except FileNotFoundError:
            return _Book()
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            log.warning("the drawing queue %s is not readable (%s): starting empty", self.path, exc)
            return _Book()
        try:
            if not isinstance(doc, dict) or doc.get("format") != BOOK_FORMAT:
                raise TypeError("not a chitrakar robot queue")
            queue = [Queued(**entry) for entry in doc.get("queue", [])]
            if not all(isinstance(q.job, str) and type(q.variant) is int for q in queue):
                raise TypeError("a queued job without its id or variant")
            drawn = {str(k): dict(v) for k, v in dict(doc.get("drawn", {})).items()}
            sheet = doc.get("sheet")
            if sheet is not None and not isinstance(sheet, dict):
                raise TypeError("'sheet' is not an object")
            plotter_sheet = doc.get("plotter_sheet")
            if plotter_sheet is not None and not isinstance(plotter_sheet, dict):
                raise TypeError("'plotter_sheet' is not an object")
            sheets = doc.get("sheets", 0)  # a book of before sheet numbers: none yet
            if type(sheets) is not int or sheets < 0:
                raise TypeError("'sheets' is not a count")
        except (TypeError, ValueError, AttributeError) as exc:
            log.warning("the drawing queue %s is damaged (%s): starting empty", self.path, exc)
            return _Book()
        return _Book(queue, drawn, sheet, plotter_sheet, sheets)

    def _save(self) -> None:
        with self._write_lock:  # the latest book, whoever changed it last
            with self._lock:
                doc = {
                    "format": BOOK_FORMAT,
                    "version": 1,
                    "queue": [asdict(q) for q in self._book.queue],
                    "drawn": self._book.drawn,
                    "sheet": self._book.sheet,
                    "plotter_sheet": self._book.plotter_sheet,
                    "sheets": self._book.sheets,
                }
                text = json.dumps(doc, indent=1)
            atomic_write(self.path, lambda f: f.write(text.encode()))

    # -- the queue -----------------------------------------------------------------------------

    def queue(self) -> list[Queued]:
        with self._lock:
            return list(self._book.queue)

    def position(self, job: str) -> int | None:
        """The job's place in the queue (1: next), None if it is not queued."""
        with self._lock:
            for k, entry in enumerate(self._book.queue):
                if entry.job == job:
                    return k + 1
        return None

    def head(self) -> Queued | None:
        with self._lock:
            return self._book.queue[0] if self._book.queue else None

    def add(self, entry: Queued) -> int:
        """Queue ``entry`` last (its job must not be queued already); returns its place."""
        with self._lock:
            assert all(q.job != entry.job for q in self._book.queue)
            self._book.queue.append(entry)
            place = len(self._book.queue)
        self._save()
        return place

    def remove(self, job: str) -> Queued | None:
        """Take the job out of the queue; returns its entry (None: it was not queued)."""
        with self._lock:
            found = next((q for q in self._book.queue if q.job == job), None)
            if found is None:
                return None
            self._book.queue.remove(found)
        self._save()
        return found

    def keep(self, wanted: dict[str, int | None]) -> list[Queued]:
        """Drop the queued jobs that are gone or whose chosen variant is another now
        (``wanted``: job -> its chosen variant, for the jobs that exist); returns those
        dropped."""
        with self._lock:
            dropped = [q for q in self._book.queue if wanted.get(q.job) != q.variant]
            self._book.queue = [q for q in self._book.queue if q not in dropped]
        if dropped:
            self._save()
        return dropped

    # -- drawn, the sheet, unfinished ----------------------------------------------------------

    def drawn(self, job: str) -> dict[str, Any] | None:
        """When the job was drawn to the end, and which variant (None: never)."""
        with self._lock:
            found = self._book.drawn.get(job)
            return None if found is None else dict(found)

    def mark_drawn(self, job: str, variant: int, at: str) -> None:
        with self._lock:
            self._book.drawn[job] = {"variant": variant, "at": at}
        self._save()

    def sheet(self, device: str = "robot") -> dict[str, Any] | None:
        """What is on the sheet of ``device`` (the robot, or the Studio's plotter): None (a
        fresh one), or the drawing that put ink on it (``job``, ``variant``, ``state``:
        drawing, drawn or unfinished)."""
        with self._lock:
            sheet = self._book.plotter_sheet if device == "plotter" else self._book.sheet
            return None if sheet is None else dict(sheet)

    def set_sheet(
        self, job: str | None, variant: int = 0, state: str = "drawing", device: str = "robot"
    ) -> None:
        """The sheet of ``device`` now holds that drawing (``job`` None: a fresh sheet is in);
        a drawing begun on it (``state`` drawing) gives it the next number, ``n``."""
        with self._lock:
            now = self._book.plotter_sheet if device == "plotter" else self._book.sheet
            if job is None:
                sheet = None
            elif state == "drawing":
                self._book.sheets += 1
                sheet = {"job": job, "variant": variant, "state": state, "n": self._book.sheets}
            else:  # the drawing on it ended: the same sheet
                n = now.get("n", 0) if now is not None else 0
                sheet = {"job": job, "variant": variant, "state": state, "n": n}
            if now == sheet:
                return
            if device == "plotter":
                self._book.plotter_sheet = sheet
            else:
                self._book.sheet = sheet
        self._save()

    def sheet_number(self, device: str = "robot") -> int:
        """The number of the sheet on ``device`` (its ``n``; 0: a fresh one)."""
        sheet = self.sheet(device)
        return 0 if sheet is None else int(sheet.get("n", 0))

    def unfinished(self, job: str, variant: int, device: str = "robot") -> Unfinished | None:
        with self._lock:
            return self._unfinished.get((job, variant, device))

    def all_unfinished(self, device: str | None = "robot") -> list[Unfinished]:
        """The unfinished drawings of ``device`` (None: of every device)."""
        with self._lock:
            return [u for u in self._unfinished.values() if device in (None, u.device)]

    def set_unfinished(
        self, job: str, variant: int, found: Unfinished | None, device: str = "robot"
    ) -> None:
        """Record the variant's unfinished drawing on ``device`` (None: it has none)."""
        with self._lock:
            if found is None:
                self._unfinished.pop((job, variant, device), None)
            else:
                self._unfinished[job, variant, device] = replace(found, device=device)

    def planned_left(
        self,
        job: str,
        variant: int,
        left_s: float | None,
        problem: str | None,
        device: str = "robot",
    ) -> None:
        """The time left of an unfinished drawing, and why it cannot be resumed, once planned."""
        with self._lock:
            found = self._unfinished.get((job, variant, device))
            if found is not None:
                self._unfinished[job, variant, device] = replace(
                    found, left_s=left_s, problem=problem
                )

    def forget(self, job: str) -> None:
        """The job was deleted: nothing of it is kept (it was neither queued nor drawn)."""
        with self._lock:
            for key in [k for k in self._unfinished if k[0] == job]:
                del self._unfinished[key]
            changed = self._book.drawn.pop(job, None) is not None
            if self._book.sheet is not None and self._book.sheet.get("job") == job:
                # its sheet is still on the robot: still used, by a job that no longer exists
                self._book.sheet = {**self._book.sheet, "job": None}
                changed = True
            plotted = self._book.plotter_sheet
            if plotted is not None and plotted.get("job") == job:
                self._book.plotter_sheet = {**plotted, "job": None}
                changed = True
        if changed:
            self._save()

    # -- for the pages -------------------------------------------------------------------------

    def public(self, drawing: tuple[str, int] | None, device: str = "robot") -> dict[str, Any]:
        """What every page is shown: the queue, the unfinished drawings, the sheet, the jobs
        drawn, and per job its state at ``device`` (``drawing``: the job under way, if any;
        the queue is the robot's)."""
        sheet = self.sheet(device)
        with self._lock:
            queue = list(self._book.queue) if device == "robot" else []
            unfinished = [u for u in self._unfinished.values() if u.device == device]
            drawn = {job: dict(v) for job, v in self._book.drawn.items()}
        jobs: dict[str, dict[str, Any]] = {}
        for job in drawn:
            jobs[job] = {"state": "drawn"}
        for u in unfinished:
            jobs[u.job] = {"state": "stopped", "vertex": u.vertex, "vertices": u.vertices}
        for k, entry in enumerate(queue):
            jobs[entry.job] = {"state": "waiting", "position": k + 1}
        if drawing is not None:
            jobs[drawing[0]] = {"state": "drawing"}
        head = queue[0] if queue and drawing is None else None
        return {
            "queue": [{**asdict(q), "position": k + 1} for k, q in enumerate(queue)],
            # the next one, waiting for the operator's "Sheet ready" (the robot is free)
            "next": None if head is None else asdict(head),
            "unfinished": [u.public() for u in unfinished],
            "sheet": sheet,
            "drawn": drawn,
            "jobs": jobs,
        }
