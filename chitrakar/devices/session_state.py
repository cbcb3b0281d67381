"""The state file of a drawing session, the robot's and the plotter's: what it holds
(:class:`SessionState`), where it is kept, how it is read and checked, how it is written while a
drawing goes (:class:`StateSaver`), and the refusal of a fresh drawing over an unfinished one
(:func:`check_new_drawing`). The robot's session (:mod:`chitrakar.devices.session`) and the
plotter's (:mod:`chitrakar.devices.plot_session`) both keep theirs in it.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from .._fileio import load_json, read_input
from ..errors import EXIT_DEVICE, ChitrakarError, DrawingInterrupted, OutputError

STATE_FORMAT = "chitrakar-session"
#: A plotter's session (:mod:`chitrakar.devices.plot_session`): the same state, in G-code lines.
PLOT_FORMAT = "chitrakar-plot-session"
#: What a session counts in, by its format (for the messages).
_COUNTS = {STATE_FORMAT: "vertex", PLOT_FORMAT: "line"}


class SessionError(ChitrakarError):
    """The state file is missing, malformed, or belongs to another script."""


class UnfinishedSession(SessionError):
    """A fresh send over a session that did not finish: the sheet is partly drawn already."""

    advice = "continue it with {resume}, or draw it all again on a fresh sheet with {new_sheet}"


class StateNotSaved(DrawingInterrupted):
    """The state file could not be written during a drawing (a full disk...): the drawing was
    stopped as a stop does (exit status 4), the last state written kept on disk.
    ``resumable``: a state a resume goes on from is on disk: this send wrote one, or it was
    a resume whose first write failed (nothing sent, the state it resumed from kept); else
    it was a fresh send that wrote none, and nothing was sent."""

    def __init__(self, message: str, *, resumable: bool = False) -> None:
        super().__init__(message)
        self.resumable = resumable


class FinishedStateNotSaved(ChitrakarError):
    """The drawing finished but its state file could be neither written nor removed."""

    exit_code = EXIT_DEVICE


@dataclass(frozen=True)
class SessionState:
    """What the state file holds. A plotter's session (``format`` :data:`PLOT_FORMAT`) is
    one program of ``vertices`` G-code lines, ``acknowledged`` of them surely run to their
    end; ``position`` is where the pen came to rest on the next line (mm, x and y, None if
    not known), ``sent`` how many lines the controller may have taken, and ``origin`` where
    the machine stood as the plot began (mm: the start of the file's first move, where no
    line before says it). A robot's ``sent`` is how many programs of the drawing the
    controller may have taken (where a resume looks for the arm)."""

    script_sha256: str
    programs: int
    vertices: int  # moves in the drawing (vertex 0 is the start, drawn to vertex 1..vertices)
    completed: int  # programs run to their end (counting from the first of this send)
    acknowledged: int  # last vertex acknowledged: every vertex up to it has been drawn
    status: str  # "running", "paused", "stopped", "done", "failed"
    message: str = ""
    updated: float = 0.0
    format: str = STATE_FORMAT
    position: list[float] | None = None  # a plotter's only
    sent: int = 0  # a plotter's lines; a robot's programs (0: not recorded)
    origin: list[float] | None = None  # a plotter's only


def state_path(script: Path) -> Path:
    """Where the session of ``script`` is kept: ``<script>.session.json`` beside it."""
    return script.with_name(script.name + ".session.json")


def script_digest(text: str) -> str:
    return hashlib.sha256(text.encode("ascii", errors="replace")).hexdigest()


def save_state(path: Path, state: SessionState) -> None:
    from .._fileio import atomic_write

    text = json.dumps(asdict(replace(state, updated=time.time())), indent=1)
    atomic_write(path, lambda f: f.write(text.encode()))


def load_state(path: Path, script_text: str, *, format: str = STATE_FORMAT) -> SessionState:
    """Read the state of the session of ``script_text`` (a robot's, or with ``format`` a
    plotter's).

    Raises
    ------
    SessionError
        No state file, not one of ours, or made for another script.
    """
    # a regular file of bounded size only (a pipe there would hang, a device flood memory)
    data = read_input(
        path, "state", error=SessionError, missing="no session to resume (send the script first)"
    )
    doc = load_json(data, str(path), error=SessionError, what="session state")
    try:
        state = SessionState(**doc)
    except TypeError as exc:
        raise SessionError(f"{path}: not a readable session state ({exc})") from None
    if state.format != format:
        raise SessionError(f"{path}: not a chitrakar {_KINDS[format]} session state")
    if state.script_sha256 != script_digest(script_text):
        raise SessionError(f"{path}: made for another version of the script; send it anew")
    _check_fields(path, state)
    return state


#: The states a session can be in (:attr:`SessionState.status`).
STATUSES = ("running", "paused", "stopped", "done", "failed")
#: Whose session a format is, for the messages.
_KINDS = {STATE_FORMAT: "robot", PLOT_FORMAT: "plotter"}


def _check_fields(path: Path, state: SessionState) -> None:
    """A state file's fields are of their types and ranges (a damaged or edited file is an
    error, not a resume from a vertex that is not one)."""

    def whole(value: object) -> bool:
        return isinstance(value, int) and not isinstance(value, bool) and value >= 0

    def point(value: object) -> bool:
        return value is None or (
            isinstance(value, list)
            and len(value) == 2
            and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                for v in value
            )
        )

    problem = None
    if not all(whole(v) for v in (state.programs, state.vertices, state.completed)):
        problem = "programs, vertices and completed must be whole numbers"
    elif not whole(state.acknowledged) or state.acknowledged > state.vertices:
        problem = f"acknowledged must be a vertex in 0..{state.vertices}"
    elif state.completed > state.programs:
        problem = f"completed must be in 0..{state.programs}"
    elif state.status not in STATUSES:
        problem = f"status must be one of {', '.join(STATUSES)}"
    elif (
        not isinstance(state.message, str)
        or isinstance(state.updated, bool)
        or not (isinstance(state.updated, (int, float)))
    ):
        problem = "message must be text and updated a time"
    elif not whole(state.sent) or not (point(state.position) and point(state.origin)):
        problem = "sent must be a whole number, position and origin two numbers or null"
    if problem is not None:
        raise SessionError(f"{path}: a damaged session state ({problem}); send the script anew")


def check_new_drawing(state_file: Path, script_text: str) -> None:
    """Refuse to start a drawing from its first vertex over an unfinished session.

    Raises
    ------
    UnfinishedSession
        ``state_file`` records a session that did not finish (stopped, failed, or cut off
        while running), or cannot be read: its sheet may be partly drawn. The message says
        where it stopped.
    """
    if not os.path.lexists(state_file):
        return
    try:
        data = read_input(state_file, "state", error=SessionError)
        previous = SessionState(
            **load_json(data, str(state_file), error=SessionError, what="session state")
        )
        _check_fields(state_file, previous)
    except (TypeError, SessionError):
        raise UnfinishedSession(
            f"{state_file}: an earlier session's state, damaged or not one of ours: that "
            "drawing may be unfinished",
            advice="if the sheet is fresh, draw it with {new_sheet}",
        ) from None
    if previous.status == "done" or previous.acknowledged >= previous.vertices:
        return
    how = _ENDED.get(previous.status, previous.status)
    why = f" ({previous.message})" if previous.message else ""
    count = _COUNTS.get(previous.format, "vertex")
    where = f"{how} at {count} {previous.acknowledged:,} of {previous.vertices:,}{why}"
    if previous.script_sha256 != script_digest(script_text):
        raise UnfinishedSession(
            f"{state_file}: a drawing of another version of this script is unfinished, {where}",
            advice="if the sheet is fresh, draw it with {new_sheet}",
        )
    raise UnfinishedSession(f"{state_file}: this drawing is unfinished, {where}")


#: How an unfinished session ended, by its status.
_ENDED = {"running": "cut off while running", "paused": "cut off while paused"}


class StateSaver:
    """Writes a session's state atomically (at most twice a second unless forced); a write
    that fails (a full disk...) calls ``stop`` (the drawing must not go on), and no write is
    tried after it but the last."""

    INTERVAL = 0.5  # s between writes of the acknowledged vertex as it advances

    def __init__(self, path: Path, stop: Callable[[], None]) -> None:
        self.path = path
        self.stop = stop
        self.begun = False  # nothing is written before the first program is about to go
        self.saved_at = -math.inf
        self.on_disk: SessionState | None = None  # the last state written
        self.failure: OutputError | None = None

    def begin(self, state: SessionState) -> None:
        self.begun = True
        self.save(state, force=True)

    def save(self, state: SessionState, *, force: bool = False) -> None:
        if not self.begun:
            return
        if self.failure is not None and not (force and state.status != "running"):
            return  # after a failure, only the last state is tried (the disk may have room)
        if not force and time.monotonic() - self.saved_at <= self.INTERVAL:
            return
        try:
            save_state(self.path, state)
        except OSError as exc:  # atomic_write's own OutputError covers the usual errors
            self._failed(OutputError(f"cannot write {self.path}: {exc.strerror or exc}"))
        except OutputError as exc:
            self._failed(exc)
        else:
            self.on_disk = state
        self.saved_at = time.monotonic()

    def _failed(self, exc: OutputError) -> None:
        if self.failure is None:
            self.failure = exc
            self.stop()  # a drawing whose progress is not kept must not go on

    def stopped_by_failure(self, state: SessionState, *, resuming: bool = False) -> StateNotSaved:
        if self.on_disk is None:  # the first write failed: it came before any program went
            # a resume's earlier state is still there, and a resume goes on from it
            return StateNotSaved(
                f"the drawing was not started: its session state could not be written "
                f"({self.failure}); nothing was sent to the robot, and the state file is as "
                "it was before",
                resumable=resuming,
            )
        return StateNotSaved(
            f"the drawing was stopped at vertex {state.acknowledged:,} of {state.vertices:,}: "
            f"its session state could not be written ({self.failure}); the robot was stopped "
            f"and the pen lifted; the state file keeps vertex {self.on_disk.acknowledged:,}, "
            "where a resume goes on",
            resumable=True,
        )

    def forget_finished(self, state: SessionState) -> None:
        """The drawing finished, but its state could not say so: remove the file (which
        needs no room), so that nothing resumes a finished drawing."""
        try:
            self.path.unlink(missing_ok=True)
        except OSError as exc:
            raise FinishedStateNotSaved(
                f"the drawing is finished, but {self.path} could be neither written "
                f"({self.failure}) nor removed ({exc.strerror or exc}): do not resume it"
            ) from None
