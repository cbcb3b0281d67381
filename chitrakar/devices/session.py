"""A robot drawing as a session: a state file, pause / resume / stop, and resuming at a vertex.

One drawing is one job, sent with :func:`chitrakar.devices.send.send_programs` (the protocol) under
this module's policy:

* **State file** (``draw.script.session.json`` beside the script): the script's SHA-256, the
  programs and vertices in it, the programs completed and the **last vertex acknowledged**,
  how many programs the controller may have taken (``sent``, written before each goes), and
  how the session ended. A vertex is acknowledged when the controller has run its program to
  the end, or when the arm has surely passed it:
  :class:`~chitrakar.devices.resume.VertexTracker` follows the tool position the controller
  streams (its cartesian info) along the line, in order, never ahead of the arm, and after a
  stop reads where the arm came to rest. It is written
  atomically, ``running``, before the first program's bytes go to the controller (which runs
  what it took, whatever becomes of the sender: a SIGKILL or a lost connection before its
  first report leaves a session that did not finish, as any other; a send that fails before,
  the controller unreachable, not ready or busy, leaves the state of an earlier session as
  it was), then as it advances (at most twice a second, and after every program), so a
  crash, a power cut or Ctrl-C leaves the last acknowledged vertex on disk. A state that
  cannot be written (a full disk) stops the drawing as a stop does (the first one: before
  anything is sent).
* **One drawing per sheet**: a fresh send over an unfinished session (stopped, interrupted,
  failed) is refused unless asked for (``new_sheet``): it would draw the whole line again
  over the part already drawn.
* **Pause / resume**: the dashboard's ``pause`` and ``play`` (the pen rests where it is; for a
  long break, stop instead).
* **Stop**: the dashboard's ``stop``, then a one-move program that lifts the pen straight up
  from wherever it stopped (unless nothing had been sent yet); a lift that fails says where
  the drawing stopped and that the pen may still be on the paper. A safety stop is never
  followed by any motion of ours.
* **Resume** (``send --resume``): a program that lifts the pen where it stands, moves above the
  point to go on from, lowers the pen there, and continues along the same line; then the
  remaining programs. That point is where the arm stands, read once the controller runs no
  program (a controller whose sender was killed or cut off runs the program under way on, to
  its end or to a stop on the pendant) and placed on the line it may have drawn since the
  last acknowledged vertex (:func:`~chitrakar.devices.resume.place_arm`): part-way along a
  move, or the next program after one that ran to its end, or nothing left. Not on that line
  (the arm moved by hand) or not known: the last acknowledged vertex, as the note of the
  :class:`~chitrakar.devices.resume.Resumption` says (what was drawn after it is then drawn
  again). Every vertex is drawn once. A dry run is not resumed.
* **Written and checked in one place**: the programs come as
  :class:`~chitrakar.machine.urscript.Program` records (the drawing's, from the emitter or read
  back from its file); the resume and lift programs are written by the same emitter
  (:func:`~chitrakar.machine.urscript.resume_program`,
  :func:`~chitrakar.machine.urscript.lift_program`) and pass
  :func:`chitrakar.machine.urscript_check.check_script` (the resume and lift-only shapes it
  accepts, under the same TCP, speed, height and reach rules) before they are sent; the resumed
  poses are checked on the IK branch of the original script's joint move.
* **Progress per move**: the move after the last vertex acknowledged (or, before the stream
  has said, an estimate from the planned time of each move: length / commanded speed), and the
  time left.

The state file itself (what it holds, how it is read, checked and written) is
:mod:`chitrakar.devices.session_state`'s, shared with the plotter's session; where the arm is and
where a resume starts, :mod:`chitrakar.devices.resume`'s.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import RobotError
from ..machine.config import DrawingConfig
from ..machine.urscript import Program, lift_program
from ..machine.urscript_check import check_script
from .control import Requests
from .lock import LockError, acquire
from .resume import (
    AT_REST_SLACK,
    Resumption,
    VertexTracker,
    _find_the_arm,
    _pose_at_rest,
    plan_resume,
    program_ranges,
)
from .send import SendOptions, SendReport, hold_controller, send_programs
from .session_state import SessionState, StateSaver, check_new_drawing, script_digest
from .ur import dashboard_query


@dataclass(frozen=True)
class MoveProgress:
    """Where the drawing is: the move under way (estimated), of how many, and the time."""

    move: int
    moves: int
    elapsed: float
    left: float
    program: int
    programs: int


class SessionControl(Requests):
    """Pause, play and stop a running :func:`draw_session` (from another thread, a signal
    handler or its progress callback): the dashboard's ``pause`` and ``play``, and a stop
    :func:`~chitrakar.devices.send.send_programs` notices within 50 ms."""

    RESUME = "play"

    def __init__(self) -> None:
        super().__init__()
        self.stop_event = threading.Event()

    def play(self) -> None:
        self._requests.append(self.RESUME)

    def stop(self) -> None:
        self.stop_event.set()


def draw_session(
    programs: Sequence[Program],
    script_text: str,
    host: str,
    config: DrawingConfig,
    *,
    state_file: Path,
    options: SendOptions | None = None,
    resume: bool | Resumption = False,
    new_sheet: bool = False,
    control: SessionControl | None = None,
    on_progress: Callable[[MoveProgress], None] | None = None,
    on_begin: Callable[[], None] | None = None,
    on_resume: Callable[[Resumption], None] | None = None,
) -> tuple[SendReport, SessionState]:
    """Draw ``programs`` (the programs of ``script_text``) as a session kept in ``state_file``.

    ``options`` are the controller's ports and waits (by default the configured robot's
    ports). The time left is estimated from each program's planned seconds
    (:attr:`~chitrakar.machine.urscript.Program.seconds`). With ``resume``, continue the
    session in ``state_file`` from its last acknowledged vertex (``True``; or the
    :func:`~chitrakar.devices.resume.plan_resume` a caller has made already, which is not
    made again), or from where the arm stands on the path since that vertex: once the
    controller reports no program running (else refused, as any send), the arm's tool
    position at rest is read and placed (:func:`~chitrakar.devices.resume.place_arm`);
    ``on_resume(resumption)`` is then told what is sent, its ``note`` saying where the arm
    was found (or why the last acknowledged vertex is kept). Found at the drawing's end,
    nothing is sent and the state says ``done``. Without it, a session in ``state_file`` that
    did not finish is refused (:func:`~chitrakar.devices.session_state.check_new_drawing`)
    unless ``new_sheet`` says the drawing starts again on a fresh sheet. The state file is
    first written (atomically, and ``running``) before the first program's bytes go to the
    controller, and not at all if none goes (the controller unreachable, not ready, a program
    already running): a send that fails before leaves it as it was. ``on_begin()`` is called
    once it is written, before that program goes: from then on the sheet may be drawn on.

    Raises
    ------
    SessionError
        ``resume`` without a state file for this script, or it is already done, or the
        programs that would resume it fail :func:`chitrakar.machine.urscript_check.check_script`;
        :class:`~chitrakar.devices.session_state.UnfinishedSession`: a fresh start over an
        unfinished session.
    StateNotSaved
        The state file could not be written (a full disk...): the robot was stopped and the
        pen lifted where it stood, the last state written left on disk.
    RobotError
        As :func:`chitrakar.devices.send.send_programs` (the state file says ``failed`` if
        it was written, before the first program went), or the pen could not be lifted after
        a stop.
    """
    options = options or SendOptions(
        port=config.robot.port, dashboard_port=config.robot.dashboard_port
    )
    # one session per state file and one sender per robot, from the check of the state file
    # to the lift after a stop: no other sender may take the robot between our stop and our
    # lift (it would draw with our pen down), nor write this state file meanwhile
    try:
        session_lock = acquire(f"session-{state_file.resolve()}", f"the session in {state_file}")
    except LockError as exc:
        raise RobotError(f"{exc}; nothing was sent") from None
    # a name is looked up for the robot's lock within the timeout (a stop waits for it)
    with session_lock, hold_controller(host, options.dashboard_port, timeout=options.timeout):
        return _draw_session(
            programs,
            script_text,
            host,
            config,
            state_file,
            options,
            resume,
            new_sheet,
            control,
            on_progress,
            on_begin,
            on_resume,
        )


def _draw_session(
    programs: Sequence[Program],
    script_text: str,
    host: str,
    config: DrawingConfig,
    state_file: Path,
    options: SendOptions,
    resume: bool | Resumption,
    new_sheet: bool,
    control: SessionControl | None,
    on_progress: Callable[[MoveProgress], None] | None,
    on_begin: Callable[[], None] | None,
    on_resume: Callable[[Resumption], None] | None,
) -> tuple[SendReport, SessionState]:
    ranges = program_ranges(programs)
    total = ranges[-1].last
    digest = script_digest(script_text)
    expected = [program.seconds for program in programs]
    start_vertex, first = 0, 0
    to_send = list(programs)
    control = control or SessionControl()
    if resume:
        plan = (
            resume
            if isinstance(resume, Resumption)
            else plan_resume(programs, script_text, config, state_file)
        )
        # the controller ran on after the sender that drew last (killed, cut off): where the
        # arm stands says how far, once nothing moves it
        plan = _find_the_arm(programs, plan, config, host, options, control.stop_event)
        if on_resume is not None:
            on_resume(plan)
        if not plan.programs:  # it ran the drawing to its end: nothing is left to draw
            state = SessionState(
                digest, len(programs), total, len(programs), total, "done", plan.note
            )
            state = replace(state, sent=len(programs))
            saver = StateSaver(state_file, control.stop)
            saver.begin(state)
            if saver.failure is not None:
                saver.forget_finished(state)
            return SendReport(programs=0, completed=0, stopped=False, seconds=0.0), state
        start_vertex, first, to_send, expected = (
            plan.vertex,
            plan.first,
            plan.programs,
            plan.seconds,
        )
    elif not new_sheet:
        check_new_drawing(state_file, script_text)
    # the vertex each sent program starts and ends at, and its moves' planned times
    last_vertex = [ranges[first + k].last for k in range(len(to_send))]
    first_vertex = [start_vertex, *last_vertex[:-1]]
    move_times = [program.move_seconds() for program in to_send]
    state = SessionState(digest, len(programs), total, 0, start_vertex, "running")
    # the robot's reported tool position, followed along the line of the program under way
    trackers = [VertexTracker.of_program(p, v) for p, v in zip(to_send, first_vertex, strict=True)]
    tracked: dict[int, int] = {}  # program index -> the move the arm is on
    under_way = [-1]  # the index of the program of the latest progress (-1: none yet)
    offered = [False]  # a program may have gone to the controller (its state on disk first)
    saver = StateSaver(state_file, control.stop)

    def acknowledge(vertex: int, *, force: bool = False) -> None:
        nonlocal state
        if vertex > state.acknowledged:
            state = replace(state, acknowledged=vertex)
        saver.save(state, force=force)

    def pose(index: int, tcp: tuple[float, float, float]) -> None:
        vertex = trackers[index].see(tcp)
        tracked[index] = min(vertex + 1, last_vertex[index])  # the move under way
        acknowledge(vertex)

    def sending(index: int) -> None:
        nonlocal state
        # a program goes next, and the controller runs what it takes whatever becomes of us
        # (a SIGKILL, a lost connection, before any report): the state on disk first, the
        # programs it may have taken with it, so that a send again is refused and a resume
        # looks for the arm on the right programs
        state = replace(state, sent=first + index + 1)
        if not saver.begun:
            saver.begin(state)  # if it fails, the stop it asks for is taken before it goes
            if saver.failure is None and on_begin is not None:
                on_begin()
            offered[0] = saver.failure is None
        else:
            saver.save(state, force=True)  # likewise

    def progress(index: int, count: int, elapsed: float, left: float) -> None:
        nonlocal state
        under_way[0] = index
        if index > 0 and state.completed < index:
            state = replace(state, completed=index)
            acknowledge(last_vertex[index - 1], force=True)
        for request in control.take():
            command = "pause" if request == "pause" else "play"
            answer = dashboard_query(
                host, command, port=options.dashboard_port, timeout=options.timeout
            )
            control.paused = request == "pause" and not answer.lower().startswith("failed")
            state = replace(state, status="paused" if control.paused else "running")
            saver.save(state, force=True)
        if on_progress is not None:
            # send_programs' left = the rest of this program + the later ones, as planned
            in_program = max(0.0, expected[index] - (left - math.fsum(expected[index + 1 :])))
            times = move_times[index]
            done = int(np.searchsorted(np.cumsum(times), in_program)) if len(times) else 0
            move = tracked.get(index, min(first_vertex[index] + done, last_vertex[index]))
            # programs numbered in the whole drawing, as send_programs' messages number them
            on_progress(MoveProgress(move, total, elapsed, left, first + index, len(programs)))

    def at_rest(index: int) -> None:
        # after our stop: where the arm came to rest makes the vertex exact
        if 0 <= index < len(trackers) and index in tracked:
            tcp = _pose_at_rest(host, options, config.tool.tcp)
            if tcp is not None:
                acknowledge(trackers[index].see(tcp, AT_REST_SLACK))

    try:
        report = send_programs(
            [program.text for program in to_send],
            host,
            options,
            expected_seconds=expected,
            on_progress=progress,
            stop_event=control.stop_event,
            on_pose=pose,
            program_numbers=(first, len(programs)),
            on_send=sending,
            pen_tcp=config.tool.tcp,
        )
    except KeyboardInterrupt:
        if not saver.begun:
            raise  # nothing was sent: nothing of ours moved, the state is as it was
        if not offered[0]:  # the state written, the first program not sent: no lift
            state = replace(
                state, status="stopped", message="interrupted (Ctrl-C) before a program was sent"
            )
            saver.save(state, force=True)
            raise
        # send_programs has stopped the program: lift the pen, keep the vertex
        at_rest(under_way[0])
        state = replace(state, status="stopped", message="interrupted (Ctrl-C)")
        saver.save(state, force=True)
        _lift(host, config, options, state)
        raise
    except RobotError as exc:
        if saver.begun:
            state = replace(state, status="failed", message=str(exc))
            saver.save(state, force=True)
        raise
    acknowledged = last_vertex[report.completed - 1] if report.completed else start_vertex
    state = replace(
        state, completed=report.completed, acknowledged=max(acknowledged, state.acknowledged)
    )
    if report.stopped:
        if report.programs:  # else nothing was sent, nothing of ours moved: no lift
            if report.completed < report.programs:
                at_rest(report.programs - 1)
            message = "stopped" if saver.failure is None else "stopped: state not saved"
            state = replace(state, status="stopped", message=message)
            saver.save(state, force=True)
            _lift(host, config, options, state)
        elif saver.begun and saver.failure is None:
            # stopped as the first program was about to go, its state written (else the
            # state is as it was): the state says so
            message = "stopped before a program was sent"
            state = replace(state, status="stopped", message=message)
            saver.save(state, force=True)
        if saver.failure is not None:
            raise saver.stopped_by_failure(state, resuming=bool(resume))
    else:
        state = replace(state, status="done", acknowledged=total)
        saver.save(state, force=True)
        if saver.failure is not None:
            saver.forget_finished(state)
    return report, state


def _lift(host: str, config: DrawingConfig, options: SendOptions, state: SessionState) -> None:
    """After our stop: lift the pen straight up where it stands."""
    stopped = f"the drawing was stopped at vertex {state.acknowledged:,} of {state.vertices:,}"
    pen_down = "THE PEN MAY STILL BE ON THE PAPER: lift it by hand"
    program = lift_program(config).text
    problems = check_script(program, config)
    if problems:  # never expected: the session and the checker disagree
        raise RobotError(
            f"{stopped}, but the lift program fails its check ({problems[0]}): {pen_down}"
        )
    try:
        send_programs([program], host, options)
    except RobotError as exc:
        raise RobotError(f"{stopped}, but the pen could not be lifted ({exc}): {pen_down}") from exc
