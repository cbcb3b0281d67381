"""A plotter drawing as a session: a state file, and ``plot --resume`` at the point it stopped.

The robot's session (:mod:`chitrakar.devices.session`) for a GRBL plotter, with the same state
file (:class:`~chitrakar.devices.session_state.SessionState`, format
:data:`~chitrakar.devices.session_state.PLOT_FORMAT`, ``FILE.session.json`` beside the G-code),
written by the same :class:`~chitrakar.devices.session_state.StateSaver` (atomically, at most
twice a second, a failed write stopping the drawing), the same refusal of a fresh plot over an
unfinished session (:func:`~chitrakar.devices.session_state.check_new_drawing`, unless
``new_sheet``) and the same locks (one per state file, one per serial port under any of its
names: :func:`port_identity`).

**What counts as drawn.** GRBL's ``ok`` says a line was *parsed* into its planner (up to 16
motions ahead of the pen), not drawn, and its line numbers (``Ln:`` in the status report) exist
only in a build with ``USE_LINE_NUMBERS``. So the lines drawn are read from where the machine
is: each status report's position (``WPos``, or ``MPos`` less the ``WCO`` offset: the G-code's
coordinates) is placed on the file's path (each line's end point, in x and y) by the robot's
:class:`~chitrakar.devices.resume.VertexTracker`: the *earliest* point from the last place,
within :data:`SLACK_MM`, never ahead of the machine (GRBL runs its lines in order). The
``acknowledged`` lines of the state are those before the line the machine is on: all run to
their end. After any stop (Ctrl-C, a stop request, an error answer, an alarm, a stall) the
report that says the machine is at rest, read before the soft reset, places it exactly (on
the nearest segment of the first pass of the path within reach, not the earliest segment
nor the nearest of all: :meth:`LineTracker.see_at_rest`):
``position`` is where the pen stopped on the next line, and nothing beyond it will run (the
reset flushed GRBL's buffers), so ``sent`` is set to ``acknowledged``. When the port was lost
(or the process killed) no rest was read and GRBL may still have run what it had taken:
``sent`` (the lines written to it, saved before they go, :data:`SENT_AHEAD` answers ahead: a
state saved at most twice a second would lag the lines a SIGKILL leaves GRBL to run) bounds
where it may be. Every plot (a resume, a fresh one, on a new sheet or not) first asks GRBL,
before anything else goes to it, whether it still runs lines it took
(:func:`~chitrakar.devices.grbl.check_not_running`: moving, or held with moves left): then it
is refused, GRBL not reset (a reset would stop it mid-move and lose its position). Idle, its
position is where the pen came to rest, placed as after a stop on the lines
``acknowledged .. sent``, the file's first move from ``origin``, where the machine stood as
the plot began (else it goes on from the last place seen). The state
is first written before the first line goes to the port (:func:`plot_session`), so a plot
killed before GRBL's first ``ok`` leaves a session that did not finish, as any other.

**Resume** (:func:`resume_gcode`): the pen lifted (the profile's pen-up), a move in G21/G90
above the point where the pen stopped (mid-line, on a straight absolute line; else the line's
start), the file's own pen-down (the last line before that set it, and the dwells after it),
its modal state again (units, distance mode, motion mode and feed), a ``G4 P0`` (GRBL
answers it once every motion before has ended), then the file from that line. Nothing drawn
is drawn again and nothing is left out, within the rest report's rounding and GRBL's steps.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import DrawingInterrupted
from .grbl import (
    GrblPort,
    LineState,
    PlotControl,
    PlotterError,
    PlotterNotReady,
    Status,
    StreamReport,
    check_not_running,
    fitting,
    is_at_rest,
    pen_down_line,
    stream_gcode,
    trace_gcode,
)
from .lock import LockError, acquire
from .session_state import (
    PLOT_FORMAT,
    SessionError,
    SessionState,
    StateSaver,
    check_new_drawing,
    load_state,
    script_digest,
)

#: mm: how far off its line a reported position may be and still be placed on it (GRBL's
#: steps, 1/$100 mm each, and the report's rounding to 0.001 mm).
SLACK_MM = 0.05

#: mm: how far off its line the reported position of a machine at rest is (within a step of
#: it, 1/$100 mm: 0.0125 at 80 steps/mm, and the report's rounding), where a pass of the path
#: is told from another that comes back near it (:meth:`LineTracker.see_at_rest`)
AT_REST_MM = 0.015


def port_identity(where: str) -> str:
    """The serial device ``where`` names, for the lock one plotter is one of: a device path
    with its links followed (``/dev/serial/by-id/...`` and the ``/dev/ttyUSB0`` it points to
    are one port; they were two locks), a URL (``socket://``, ``rfc2217://``) as written.

    >>> port_identity("socket://127.0.0.1:7000")
    'socket://127.0.0.1:7000'
    """
    import os

    return os.path.realpath(where) if "://" not in where else where


class PlotterInUse(PlotterNotReady):
    """The port or the state file is held by another sender: nothing was sent, and what to
    do is to wait for it (a new sheet is not told to resume)."""


class PlotStateNotSaved(DrawingInterrupted):
    """The state file could not be written during a plot: it was stopped (exit status 4)."""


@dataclass(frozen=True)
class PlotResumption:
    """What resuming a plot sends: from file line ``line`` (the first not surely run to its
    end), at ``position`` on it (mm, or None: its start), ``lines``: ``preamble`` lines of
    ours, then the file's from ``line`` on."""

    line: int
    position: tuple[float, float] | None
    lines: list[str]
    preamble: int


def _number(value: float) -> str:
    return f"{value:.4f}".rstrip("0").rstrip(".")


def _xy(state: LineState | None) -> tuple[float, float] | None:
    if state is None or state.position[0] is None or state.position[1] is None:
        return None
    return (state.position[0], state.position[1])


def resume_gcode(
    lines: Sequence[str],
    line: int,
    position: tuple[float, float] | None,
    pen_up: Sequence[str],
) -> PlotResumption:
    """The G-code that goes on drawing ``lines`` from ``line`` (lines before it are drawn), at
    ``position`` on it if it is a straight absolute line (see the module docstring).

    >>> lines = ["G21", "G90", "G0 X0 Y0", "M3 S90", "G4 P0.3", "G1 X10 Y0 F600", "M3 S0"]
    >>> sent = resume_gcode(lines, 5, (4.0, 0.0), ["M3 S0", "G4 P0.3"]).lines
    >>> sent[:5]  # the pen up, above the point on line 5 where it stopped
    ['M3 S0', 'G4 P0.3', 'G21', 'G90', 'G0 X4 Y0']
    >>> sent[5:]  # the file's pen-down, its modes again, the motion ended, then line 5 on
    ['M3 S90', 'G4 P0.3', 'G0', 'G4 P0', 'G1 X10 Y0 F600', 'M3 S0']
    """
    states = trace_gcode(lines)
    before = states[line - 1] if line > 0 else None
    out = [p for p in (s.strip() for s in pen_up) if p]
    here = _xy(before)
    under_way = states[line] if line < len(lines) else None
    straight = under_way is not None and under_way.moved and under_way.mode in (0, 1)
    if position is not None and straight and under_way is not None and under_way.absolute:
        here = position
    else:
        position = None
    if before is not None and here is not None:
        out += ["G21", "G90", f"G0 X{_number(here[0])} Y{_number(here[1])}"]
        down = pen_down_line(lines[:line], pen_up)
        if down is not None:  # the pen was down on that line: the file's own pen-down
            out.append(lines[down])
            after = down + 1
            while after < line and _is_dwell(lines[after]):
                out.append(lines[after])
                after += 1
        out += ["G20"] if before.inches else []
        out += [] if before.absolute else ["G91"]
        feed = "" if before.feed is None else f" F{_number(before.feed)}"
        out += [f"G{before.mode}{feed}", "G4 P0"]
    return PlotResumption(line, position, out + list(lines[line:]), len(out))


def _is_dwell(text: str) -> bool:
    return trace_gcode([text])[0].moved is False and text.upper().replace(" ", "").startswith("G4")


class LineTracker:
    """The file line GRBL is drawing, from its reported positions (see the module docstring):
    lines ``first .. last - 1`` of ``states``, from ``start`` (x, y in mm: where the machine
    is as line ``first`` begins)."""

    def __init__(
        self,
        states: Sequence[LineState],
        first: int,
        start: tuple[float, float],
        last: int | None = None,
    ) -> None:
        from .resume import VertexTracker

        last = len(states) if last is None else last
        points = [start]
        for state in states[first:last]:
            points.append(_xy(state) or points[-1])
        xyz = np.column_stack([np.asarray(points, float), np.zeros(len(points))])
        self._tracker = VertexTracker(xyz, np.zeros(len(points)), first=first)
        self.last = last

    @classmethod
    def placed(
        cls,
        states: Sequence[LineState],
        line: int,
        position: tuple[float, float] | None,
        machine: tuple[float, float],
        last: int | None = None,
    ) -> LineTracker:
        """A tracker at ``position`` on ``line`` (its start if None; ``machine``, where the
        plot began, is the start of a line no line before gives one: the file's first move)."""
        start = _xy(states[line - 1]) if line > 0 else None
        tracker = cls(states, line, start or machine, last)
        if position is not None:
            tracker.see(position, 1e-6)
        return tracker

    @property
    def line(self) -> int:
        """The line under way: every line before it has run to its end."""
        return min(self._tracker.vertex, self.last)

    @property
    def position(self) -> tuple[float, float] | None:
        """Where on :attr:`line` the machine is (None: at its start)."""
        t = self._tracker
        if t.fraction <= 0.0 or t.segment + 1 >= len(t.points):
            return None
        a, b = t.points[t.segment, :2], t.points[t.segment + 1, :2]
        x, y = a + t.fraction * (b - a)
        return (float(x), float(y))

    def see(self, xy: Sequence[float], slack: float = SLACK_MM) -> int:
        self._tracker.see((xy[0], xy[1], 0.0), slack)
        return self.line

    def see_at_rest(self, xy: Sequence[float], slack: float = SLACK_MM) -> int:
        """Place the position of a machine at rest: on the *nearest* segment of the first pass
        of the path within :data:`AT_REST_MM` of it (the robot's rule,
        :meth:`~chitrakar.devices.resume.VertexTracker.place` with ``first_pass``), else
        within ``slack``. A report while moving may lag, so it is placed on the earliest
        segment within reach (behind the pen, never ahead); at rest the report is where the
        pen stands: where the path turns back close by itself the earliest segment within
        reach is the outgoing leg, behind the pen (the resume drew up to 0.3 mm twice there),
        and the nearest of all may be a later pass that crosses or comes back near that point
        (the report's rounding puts it nearer: the lines between were skipped). A pass that
        comes back within :data:`AT_REST_MM` cannot be told from the first: the first is never
        ahead of the pen."""
        at = (xy[0], xy[1], 0.0)
        if not self._tracker.place(at, AT_REST_MM, nearest=True, first_pass=True):
            self._tracker.place(at, slack, nearest=True, first_pass=True)
        return self.line


def work_position(status: Status, offset: Sequence[float]) -> tuple[float, float] | None:
    """A status report's position in the G-code's coordinates (x, y in mm), or None."""
    if len(status.position) < 2:
        return None
    x, y = status.position[:2]
    if status.machine and len(offset) >= 2:
        x, y = x - offset[0], y - offset[1]
    return (x, y)


#: answers: how far ahead of the lines written the state file's ``sent`` is set, so that it
#: is written once every few answers and still bounds what GRBL may have taken
SENT_AHEAD = 8


def sent_after(lines: Sequence[str], acknowledged: int) -> int:
    """How many of ``lines`` the character-counting streaming has written once
    ``acknowledged`` are answered (:func:`~chitrakar.devices.grbl.stream_gcode`)."""
    return fitting(lines, acknowledged)


@dataclass
class _Where:
    """A session's offset (WCO) as last reported."""

    offset: tuple[float, ...] = ()

    def of(self, status: Status) -> tuple[float, float] | None:
        if status.offset:
            self.offset = status.offset
        return work_position(status, self.offset)


def plot_session(
    port: GrblPort,
    lines: Sequence[str],
    text: str,
    *,
    state_file: Path,
    pen_up: Sequence[str],
    resume: bool = False,
    new_sheet: bool = False,
    control: PlotControl | None = None,
    on_progress: Callable[[int, int, Status | None], None] | None = None,
    on_resume: Callable[[PlotResumption], None] | None = None,
    on_begin: Callable[[], None] | None = None,
    status_interval: float = 0.5,
) -> tuple[StreamReport, SessionState]:
    """Plot ``lines`` (the lines of the G-code file ``text``) as a session in ``state_file``.

    With ``resume``, go on from the state's place (see the module docstring; ``on_resume`` is
    told what is sent); else a session that did not finish is refused unless ``new_sheet``.
    ``on_progress(done, total, status)`` counts the file's lines run to their end. The state
    file is written (atomically, and ``running``) before the first line goes to the port, and
    not at all if none does (GRBL not idle, the port failing first); ``on_begin()`` is called
    once it is, before that line goes: from then on the sheet may be drawn on.

    Raises
    ------
    SessionError
        ``resume`` without a state of this file, or it is finished;
        :class:`~chitrakar.devices.session_state.UnfinishedSession`: a fresh plot over an
        unfinished one.
    PlotStateNotSaved
        The state could not be written: the plot was stopped, the last state kept.
    PlotterError
        As :func:`~chitrakar.devices.grbl.stream_gcode` (the state says where it stopped), or
        the port or the state file is in use by another sender (:class:`PlotterInUse`).
    """
    try:
        session_lock = acquire(f"session-{state_file.resolve()}", f"the session in {state_file}")
        port_lock = acquire(f"plotter-{port_identity(port.where)}", f"the plotter on {port.where}")
    except LockError as exc:
        raise PlotterInUse(f"{exc}; nothing was sent") from None
    with session_lock, port_lock:
        return _plot_session(
            port,
            lines,
            text,
            state_file,
            pen_up,
            resume,
            new_sheet,
            control or PlotControl(),
            on_progress,
            on_resume,
            on_begin,
            status_interval,
        )


def _plot_session(
    port: GrblPort,
    lines: Sequence[str],
    text: str,
    state_file: Path,
    pen_up: Sequence[str],
    resume: bool,
    new_sheet: bool,
    control: PlotControl,
    on_progress: Callable[[int, int, Status | None], None] | None,
    on_resume: Callable[[PlotResumption], None] | None,
    on_begin: Callable[[], None] | None,
    status_interval: float,
) -> tuple[StreamReport, SessionState]:
    total = len(lines)
    states = trace_gcode(lines)
    where = _Where()
    previous = None
    if resume:
        previous = load_state(state_file, text, format=PLOT_FORMAT)
        if previous.status == "done" or previous.acknowledged >= total:
            raise SessionError(f"{state_file}: this drawing is already finished")
        if previous.vertices != total:
            raise SessionError(
                f"{state_file}: records {previous.vertices} lines, the file has "
                f"{total}; plot it anew"
            )
    elif not new_sheet:
        check_new_drawing(state_file, text)
    # GRBL may still run what a plot cut off left it (a lost port, a kill): a reset now would
    # stop it mid-move and lose its position; asked first, the plot is refused instead
    check_not_running(port, resume=previous is not None)
    # where the machine stands (its reset keeps the position of a machine at rest)
    port.wake()
    ready = port.status()
    machine = where.of(ready) or (0.0, 0.0)
    line, position = 0, None  # type: tuple[int, tuple[float, float] | None]
    if previous is not None:
        line = previous.acknowledged
        position = _tuple(previous.position)
        if previous.sent > line and ready.state == "Idle":
            # no rest was read (a lost port, a kill): GRBL may have run on; where it stands,
            # at rest, placed on the lines it may have taken (from where that plot began, if
            # no line before says where the line starts) is where it stopped: placed as after
            # a stop (the nearest segment of the first pass within reach)
            began = _tuple(previous.origin) or machine
            live = LineTracker.placed(states, line, position, began, previous.sent)
            live.see_at_rest(machine)
            line, position = live.line, live.position
    plan = resume_gcode(lines, line, position, pen_up) if previous is not None else None
    if plan is not None and on_resume is not None:
        on_resume(plan)
    to_send = plan.lines if plan is not None else list(lines)
    preamble = plan.preamble if plan is not None else 0
    tracker = LineTracker.placed(states, line, position, machine)
    digest = script_digest(text)
    state = SessionState(
        digest,
        1,
        total,
        0,
        line,
        "running",
        position=_listed(position),
        sent=line,
        format=PLOT_FORMAT,
        origin=_listed(machine),
    )
    saver = StateSaver(state_file, control.stop)
    acked_now = [0]

    def file_line(sent_index: int) -> int:
        return line + max(0, sent_index - preamble)

    def record(*, force: bool = False, **fields: object) -> None:
        nonlocal state
        state = replace(state, **fields)  # type: ignore[arg-type]
        saver.save(state, force=force)

    def seen(status: Status, slack: float, *, at_rest: bool = False) -> None:
        if acked_now[0] < preamble:
            return  # our own move to the place: not on the path
        xy = where.of(status)
        if xy is None:
            return
        if at_rest:
            tracker.see_at_rest(xy, slack)
        else:
            tracker.see(xy, slack)
        if tracker.line > state.acknowledged or tracker.position != _tuple(state.position):
            record(acknowledged=tracker.line, position=_listed(tracker.position))

    def sending(count: int) -> None:
        # the lines about to be written must be within the ``sent`` on disk before they go (a
        # SIGKILL writes nothing more, and GRBL runs what it was written): written now, a few
        # answers ahead, not at every answer
        ahead = file_line(max(count, sent_after(to_send, acked_now[0] + SENT_AHEAD)))
        if not saver.begun:  # the first line goes next: the sheet is no longer blank
            record(sent=ahead)
            saver.begin(state)
            if saver.failure is None and on_begin is not None:
                on_begin()
        elif file_line(count) > state.sent:
            record(force=True, sent=ahead)

    def progress(acked: int, count: int, status: Status | None) -> None:
        acked_now[0] = acked
        if status is not None:
            seen(status, SLACK_MM)
        if on_progress is not None:
            on_progress(state.acknowledged, total, status)

    def at_rest(status: Status) -> None:
        if is_at_rest(status) and saver.begun:
            seen(status, SLACK_MM, at_rest=True)
            record(sent=state.acknowledged)  # the reset that follows flushes GRBL's buffers

    try:
        report = stream_gcode(
            port,
            to_send,
            pen_up=pen_up,
            control=control,
            on_progress=progress,
            status_interval=status_interval,
            on_rest=at_rest,
            on_send=sending,
            wake=False,  # woken above, where the machine stands was read
        )
    except KeyboardInterrupt:
        if saver.begun:
            record(force=True, status="stopped", message="interrupted (Ctrl-C)")
        raise
    except PlotterError as exc:
        if saver.begun:
            record(force=True, status="failed", message=str(exc))
        raise
    if report.stopped:
        if saver.begun:
            message = "stopped" if saver.failure is None else "stopped: state not saved"
            record(force=True, status="stopped", message=message)
        if saver.failure is not None:
            kept = (
                f"the state file keeps line {saver.on_disk.acknowledged:,}, where a resume goes on"
                if saver.on_disk is not None
                else "the state file is as it was before"
            )
            raise PlotStateNotSaved(
                f"the plot was stopped at line {state.acknowledged:,} of {total:,}: its "
                f"session state could not be written ({saver.failure}); {report.note}; {kept}"
            )
    else:
        if not saver.begun:
            saver.begin(state)
        record(force=True, status="done", acknowledged=total, position=None, sent=total)
        if saver.failure is not None:
            saver.forget_finished(state)
    return report, state


def _listed(position: tuple[float, float] | None) -> list[float] | None:
    return None if position is None else [round(position[0], 4), round(position[1], 4)]


def _tuple(position: list[float] | None) -> tuple[float, float] | None:
    return None if position is None else (position[0], position[1])
