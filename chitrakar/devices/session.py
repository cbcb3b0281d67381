"""A robot drawing as a session: a state file, pause / resume / stop, and resuming at a vertex.

One drawing is one job, sent with :func:`chitrakar.devices.send.send_programs` (the protocol) under
this module's policy:

* **State file** (``draw.script.session.json`` beside the script): the script's SHA-256, the
  programs and vertices in it, the programs completed and the **last vertex acknowledged**, and
  how the session ended. A vertex is acknowledged when the controller has run its program to
  the end, or when the tool position the controller streams (its cartesian info, ten times a
  second) has been seen at the next vertex (within twice the largest blend radius, or 1 mm).
  It is rewritten atomically as it advances (at most twice a second, and after every
  program), so a crash, a power cut or Ctrl-C leaves the last acknowledged vertex on disk.
* **Pause / resume**: the dashboard's ``pause`` and ``play`` (the pen rests where it is; for a
  long break, stop instead).
* **Stop**: the dashboard's ``stop``, then a one-move program that lifts the pen straight up
  from wherever it stopped (unless nothing had been sent yet). A safety stop is never
  followed by any motion of ours.
* **Resume** (``send --resume``): a program that lifts the pen where it stands, moves above the
  last acknowledged vertex, lowers the pen there, and continues along the same line; then the
  remaining programs. Every vertex is drawn once: those up to the acknowledged one before,
  the rest after (what was drawn between the acknowledged vertex and the stop, at most a
  segment or two when the position is streamed, is drawn again on the same line). A dry run
  is not resumed.
* **Written and checked in one place**: the programs come as
  :class:`~chitrakar.machine.urscript.Program` records (the drawing's, from the emitter or read
  back from its file); the resume and lift programs are written by the same emitter
  (:func:`~chitrakar.machine.urscript.resume_program`,
  :func:`~chitrakar.machine.urscript.lift_program`) and pass
  :func:`chitrakar.machine.urscript_check.check_script` (the resume and lift-only shapes it
  accepts, under the same TCP, speed, height and reach rules) before they are sent; the resumed
  poses are checked on the IK branch of the original script's joint move.
* **Progress per move**: the move the arm was last seen at (or, before the stream has said,
  an estimate from the planned time of each move: length / commanded speed), and the time
  left.
"""

from __future__ import annotations

import hashlib
import json
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import ChitrakarError, RobotError
from ..machine.config import DrawingConfig
from ..machine.urscript import Move, Program, Span, lift_program, resume_program
from ..machine.urscript_check import check_script
from .control import Requests
from .send import SendOptions, SendReport, send_programs
from .ur import dashboard_query

STATE_FORMAT = "chitrakar-session"


class SessionError(ChitrakarError):
    """The state file is missing, malformed, or belongs to another script."""


@dataclass(frozen=True)
class SessionState:
    """What the state file holds."""

    script_sha256: str
    programs: int
    vertices: int  # moves in the drawing (vertex 0 is the start, drawn to vertex 1..vertices)
    completed: int  # programs run to their end (counting from the first of this send)
    acknowledged: int  # last vertex acknowledged: every vertex up to it has been drawn
    status: str  # "running", "paused", "stopped", "done", "failed"
    message: str = ""
    updated: float = 0.0
    format: str = STATE_FORMAT


def state_path(script: Path) -> Path:
    """Where the session of ``script`` is kept: ``<script>.session.json`` beside it."""
    return script.with_name(script.name + ".session.json")


def script_digest(text: str) -> str:
    return hashlib.sha256(text.encode("ascii", errors="replace")).hexdigest()


def save_state(path: Path, state: SessionState) -> None:
    from .._fileio import atomic_write

    text = json.dumps(asdict(replace(state, updated=time.time())), indent=1)
    atomic_write(path, lambda f: f.write(text.encode()))


def load_state(path: Path, script_text: str) -> SessionState:
    """Read the state of the session of ``script_text``.

    Raises
    ------
    SessionError
        No state file, not one of ours, or made for another script.
    """
    try:
        doc = json.loads(path.read_text())
        state = SessionState(**doc)
    except FileNotFoundError:
        raise SessionError(f"{path}: no session to resume (send the script first)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, TypeError) as exc:
        raise SessionError(f"{path}: not a readable session state ({exc})") from None
    if state.format != STATE_FORMAT:
        raise SessionError(f"{path}: not a chitrakar session state")
    if state.script_sha256 != script_digest(script_text):
        raise SessionError(f"{path}: made for another version of the script; send it anew")
    _check_fields(path, state)
    return state


#: The states a session can be in (:attr:`SessionState.status`).
STATUSES = ("running", "paused", "stopped", "done", "failed")


def _check_fields(path: Path, state: SessionState) -> None:
    """A state file's fields are of their types and ranges (a damaged or edited file is an
    error, not a resume from a vertex that is not one)."""

    def whole(value: object) -> bool:
        return isinstance(value, int) and not isinstance(value, bool) and value >= 0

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
    if problem is not None:
        raise SessionError(f"{path}: a damaged session state ({problem}); send the script anew")


def program_ranges(programs: Sequence[Program]) -> list[Span]:
    """The vertex range of each program, as its header states."""
    out = []
    for k, program in enumerate(programs):
        if program.span is None:
            raise SessionError(
                f"program {k + 1} has no 'vertices a..b of n' comment: not one of ours"
            )
        out.append(program.span)
    return out


def vertex_moves(programs: Sequence[Program]) -> dict[int, Move]:
    """The move that reaches each vertex: the ``movep`` moves, and the touch-down that
    reaches each program's start vertex (vertex 0, and each seam)."""
    out: dict[int, Move] = {}
    for k, (span, program) in enumerate(zip(program_ranges(programs), programs, strict=True)):
        down = program.touch_down()
        if down is not None:
            out.setdefault(span.first - 1, down)
        moves = [m for m in program.motions if m.kind == "movep"]
        if len(moves) != span.last - span.first + 1:
            raise SessionError(f"program {k + 1} does not have the moves it states")
        for i, move in enumerate(moves):
            out[span.first + i] = move
    return out


def resume_programs(
    programs: Sequence[Program], vertex: int, config: DrawingConfig
) -> tuple[list[Program], int]:
    """The programs that continue the drawing from ``vertex``, and the index of the first
    original program they replace.

    The first is new: the pen lifted where it stands, moved above ``vertex``, lowered there,
    then the rest of that program's moves; the others are the original ones after it.
    """
    ranges = program_ranges(programs)
    total = ranges[-1].last
    if not 0 <= vertex < total:
        raise SessionError(f"cannot resume at vertex {vertex}: the drawing has 0..{total - 1}")
    if not all(program.lift() is not None for program in programs):
        raise SessionError("a dry run (the pen never down) is not resumed: send it again")
    moves = vertex_moves(programs)
    if vertex not in moves:
        raise SessionError(f"cannot resume at vertex {vertex}: no move of the script reaches it")
    j = next(k for k, r in enumerate(ranges) if r.first <= vertex + 1 <= r.last)
    span = Span(j + 1, len(programs), vertex + 1, ranges[j].last, total)
    rest = [moves[i] for i in range(vertex + 1, span.last + 1)]
    lift = programs[j].lift()
    assert lift is not None  # every program has one (checked above)
    first = resume_program(moves[vertex], rest, lift, span, config)
    return [first, *programs[j + 1 :]], j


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


def _targets(program: Program) -> np.ndarray:
    """The positions (m) the ``movep`` moves of a program go to, in order."""
    poses = [m.target[:3] for m in program.motions if m.kind == "movep"]
    return np.array(poses, float).reshape(-1, 3)


@dataclass(frozen=True)
class Resumption:
    """What resuming a session sends: from ``vertex``, ``programs`` (the first new, replacing
    original program ``first``), and their planned ``seconds``."""

    vertex: int
    first: int
    programs: list[Program]
    seconds: list[float]


def plan_resume(
    programs: Sequence[Program], script_text: str, config: DrawingConfig, state_file: Path
) -> Resumption:
    """The programs that resume the session in ``state_file`` from its last acknowledged
    vertex, checked (what :func:`draw_session` sends with ``resume``).

    Raises
    ------
    SessionError
        No state file for this script, the drawing is finished, the file does not match the
        script, or the resuming programs fail their check.
    """
    ranges = program_ranges(programs)
    total = ranges[-1].last
    previous = load_state(state_file, script_text)
    if previous.status == "done" or previous.acknowledged >= total:
        raise SessionError(f"{state_file}: this drawing is already finished")
    if previous.programs != len(programs) or previous.vertices != total:
        raise SessionError(
            f"{state_file}: records {previous.programs} programs and {previous.vertices} "
            f"vertices, the script has {len(programs)} and {total}; send it anew"
        )
    start_vertex = previous.acknowledged
    to_send, first = resume_programs(programs, start_vertex, config)
    _check_resumed(to_send, programs, config)
    expected = [program.seconds for program in programs]
    done = (start_vertex - ranges[first].first + 1) / (ranges[first].last - ranges[first].first + 1)
    seconds = [expected[first] * (1 - done), *expected[first + 1 :]]
    return Resumption(start_vertex, first, to_send, seconds)


def draw_session(
    programs: Sequence[Program],
    script_text: str,
    host: str,
    config: DrawingConfig,
    *,
    state_file: Path,
    options: SendOptions | None = None,
    resume: bool | Resumption = False,
    control: SessionControl | None = None,
    on_progress: Callable[[MoveProgress], None] | None = None,
) -> tuple[SendReport, SessionState]:
    """Draw ``programs`` (the programs of ``script_text``) as a session kept in ``state_file``.

    ``options`` are the controller's ports and waits (by default the configured robot's
    ports). The time left is estimated from each program's planned seconds
    (:attr:`~chitrakar.machine.urscript.Program.seconds`). With ``resume``, continue the
    session in ``state_file`` from its last acknowledged vertex (``True``; or the
    :func:`plan_resume` a caller has made already, which is not made again).

    Raises
    ------
    SessionError
        ``resume`` without a state file for this script, or it is already done, or the
        programs that would resume it fail :func:`chitrakar.machine.urscript_check.check_script`.
    RobotError
        As :func:`chitrakar.devices.send.send_programs`; the state file is written first.
    """
    ranges = program_ranges(programs)
    total = ranges[-1].last
    digest = script_digest(script_text)
    options = options or SendOptions(
        port=config.robot.port, dashboard_port=config.robot.dashboard_port
    )
    expected = [program.seconds for program in programs]
    start_vertex, first = 0, 0
    to_send = list(programs)
    if resume:
        plan = (
            resume
            if isinstance(resume, Resumption)
            else plan_resume(programs, script_text, config, state_file)
        )
        start_vertex, first, to_send, expected = (
            plan.vertex,
            plan.first,
            plan.programs,
            plan.seconds,
        )
    # the vertex each sent program starts and ends at, and its moves' planned times
    last_vertex = [ranges[first + k].last for k in range(len(to_send))]
    first_vertex = [start_vertex, *last_vertex[:-1]]
    move_times = [program.move_seconds() for program in to_send]
    state = SessionState(digest, len(programs), total, 0, start_vertex, "running")
    save_state(state_file, state)
    control = control or SessionControl()
    # the robot's reported tool position, matched to the vertices of the program under way
    targets = [_targets(program) for program in to_send]
    cursor = [0] * len(to_send)
    tracked: dict[int, int] = {}  # program index -> the vertex the arm was last seen at
    tolerance = max(2 * config.motion.blend, 1e-3)
    saved_at = time.monotonic()

    def acknowledge(vertex: int, *, force: bool = False) -> None:
        nonlocal state, saved_at
        if vertex > state.acknowledged:
            state = replace(state, acknowledged=vertex)
        if force or time.monotonic() - saved_at > 0.5:
            save_state(state_file, state)
            saved_at = time.monotonic()

    def pose(index: int, tcp: tuple[float, float, float]) -> None:
        xyz = targets[index]
        if not len(xyz):
            return
        c = cursor[index]
        window = xyz[c : c + 256]
        distance = np.linalg.norm(window - np.asarray(tcp), axis=1)
        j = int(np.argmin(distance))
        if distance[j] <= tolerance:
            cursor[index] = c + j
            vertex = first_vertex[index] + 1 + c + j  # the movep target it is at
            tracked[index] = vertex
            # the arm is near ``vertex``: the one before it has certainly been drawn
            acknowledge(vertex - 1)

    def progress(index: int, count: int, elapsed: float, left: float) -> None:
        nonlocal state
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
            save_state(state_file, state)
        if on_progress is not None:
            # send_programs' left = the rest of this program + the later ones, as planned
            in_program = max(0.0, expected[index] - (left - math.fsum(expected[index + 1 :])))
            times = move_times[index]
            done = int(np.searchsorted(np.cumsum(times), in_program)) if len(times) else 0
            move = tracked.get(index, min(first_vertex[index] + done, last_vertex[index]))
            on_progress(MoveProgress(move, total, elapsed, left, index, count))

    try:
        report = send_programs(
            [program.text for program in to_send],
            host,
            options,
            expected_seconds=expected,
            on_progress=progress,
            stop_event=control.stop_event,
            on_pose=pose,
        )
    except KeyboardInterrupt:
        # send_programs has stopped the program: lift the pen, keep the vertex
        state = replace(state, status="stopped", message="interrupted (Ctrl-C)")
        save_state(state_file, state)
        _lift(host, config, options)
        raise
    except RobotError as exc:
        state = replace(state, status="failed", message=str(exc))
        save_state(state_file, state)
        raise
    acknowledged = last_vertex[report.completed - 1] if report.completed else start_vertex
    state = replace(
        state, completed=report.completed, acknowledged=max(acknowledged, state.acknowledged)
    )
    if report.stopped:
        state = replace(state, status="stopped", message="stopped")
        save_state(state_file, state)
        if report.programs:  # nothing sent, nothing of ours moved: no lift either
            _lift(host, config, options)
    else:
        state = replace(state, status="done", acknowledged=total)
        save_state(state_file, state)
    return report, state


def _check_resumed(
    to_send: Sequence[Program], programs: Sequence[Program], config: DrawingConfig
) -> None:
    """The programs of a resume pass the checker, their poses on the IK branch of the
    original script's joint move (the arm drew on it, and a stop keeps it there)."""
    joints = next((m for m in programs[0].motions if m.kind == "movej"), None)
    q_branch = np.array(joints.target) if joints is not None else None
    problems = check_script("".join(p.text for p in to_send), config, q_branch=q_branch)
    if problems:
        raise SessionError(f"the resumed programs fail their check ({problems[0]}); not sent")


def _lift(host: str, config: DrawingConfig, options: SendOptions) -> None:
    """After our stop: lift the pen straight up where it stands."""
    program = lift_program(config).text
    problems = check_script(program, config)
    if problems:  # never expected: the session and the checker disagree
        raise RobotError(
            f"stopped, but the lift program fails its check ({problems[0]}): lift it by hand"
        )
    try:
        send_programs([program], host, options)
    except RobotError as exc:
        raise RobotError(f"stopped, but could not lift the pen ({exc}): lift it by hand") from exc
