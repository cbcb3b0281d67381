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
* **Checked**: the programs a resume sends, and the lift program, pass
  :func:`chitrakar.machine.urscript.check_script` (the resume and lift-only shapes it accepts, under
  the same TCP, speed, height and reach rules) before they are sent; the resumed poses are
  checked on the IK branch of the original script's joint move.
* **Progress per move**: the move the arm was last seen at (or, before the stream has said,
  an estimate from the planned time of each move: length / commanded speed), and the time
  left.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import ChitrakarError, RobotError
from ..machine.config import DrawingConfig
from ..machine.urscript import check_script, touch_acceleration
from .send import SendReport, send_programs
from .ur import dashboard_query

STATE_FORMAT = "chitrakar-session"
_RANGE = re.compile(r"program (\d+) of (\d+), vertices (\d+)\.\.(\d+) of (\d+)")
_POSE = re.compile(r"p\[([^\]]+)\]")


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


@dataclass(frozen=True)
class ProgramRange:
    """Program ``index`` (0-based) draws the moves to vertices ``first..last``."""

    index: int
    first: int
    last: int


def program_ranges(programs: Sequence[str]) -> list[ProgramRange]:
    """The vertex range of each program, from the emitter's header comment."""
    out = []
    for k, text in enumerate(programs):
        match = _RANGE.search(text)
        if not match:
            raise SessionError(
                f"program {k + 1} has no 'vertices a..b of n' comment: not one of ours"
            )
        out.append(ProgramRange(k, int(match.group(3)), int(match.group(4))))
    return out


def vertex_lines(programs: Sequence[str]) -> dict[int, str]:
    """The move line that reaches each vertex: ``movep`` lines, and the touch-down that
    reaches each program's start vertex (vertex 0, and each seam)."""
    out: dict[int, str] = {}
    for rng, text in zip(program_ranges(programs), programs, strict=True):
        lines = text.splitlines()
        down = [ln for ln in lines if ln.rstrip().endswith("# touch down")]
        if down:
            out.setdefault(rng.first - 1, down[0])
        moves = [ln for ln in lines if ln.strip().startswith("movep(")]
        if len(moves) != rng.last - rng.first + 1:
            raise SessionError(f"program {rng.index + 1} does not have the moves it states")
        for i, line in enumerate(moves):
            out[rng.first + i] = line
    return out


def lift_here(config: DrawingConfig) -> str:
    """The statement that lifts the pen straight up by ``pen_up`` from wherever the arm
    stands, at the touch-down's speed and acceleration."""
    m = config.motion
    return (
        f"  movel(pose_add(get_actual_tcp_pose(), p[0, 0, {m.pen_up:.6f}, 0, 0, 0]), "
        f"a={touch_acceleration(m):.4f}, v={m.approach_speed:.4f})  # lift here"
    )


def _set_tcp(config: DrawingConfig) -> str:
    return "  set_tcp(p[{:.6f}, {:.6f}, {:.6f}, {:.6f}, {:.6f}, {:.6f}])".format(*config.tool.tcp)


def lift_program(config: DrawingConfig) -> str:
    """A one-move program (after the configured TCP): the pen lifted by ``pen_up`` where it
    stands."""
    return f"def chitrakar_lift():\n{_set_tcp(config)}\n{lift_here(config)}\nend\n"


def resume_programs(
    programs: Sequence[str], vertex: int, config: DrawingConfig
) -> tuple[list[str], int]:
    """The programs that continue the drawing from ``vertex``, and the index of the first
    original program they replace.

    The first is new: the pen lifted where it stands, moved above ``vertex``, lowered there,
    then the rest of that program's moves; the others are the original ones after it.
    """
    ranges = program_ranges(programs)
    total = ranges[-1].last
    if not 0 <= vertex < total:
        raise SessionError(f"cannot resume at vertex {vertex}: the drawing has 0..{total - 1}")
    if not all(re.search(r"# lift\s*$", text, re.MULTILINE) for text in programs):
        raise SessionError("a dry run (the pen never down) is not resumed: send it again")
    lines = vertex_lines(programs)
    j = next(r for r in ranges if r.first <= vertex + 1 <= r.last)
    m = config.motion
    text = programs[j.index].splitlines()
    pose = _POSE.search(lines[vertex])
    assert pose is not None
    xyz = [float(v) for v in pose.group(1).split(",")]
    lift = config.sheet.axes[2] * m.pen_up
    above = ", ".join(f"{v:.6f}" for v in (*(np.array(xyz[:3]) + lift), *xyz[3:]))
    at = ", ".join(f"{v:.6f}" for v in xyz)
    body = [
        f"def chitrakar_resume_{j.index + 1:03d}():",
        f"  # chitrakar: resume at vertex {vertex}, program {j.index + 1} of {len(programs)}, "
        f"vertices {vertex + 1}..{j.last} of {total}",
        _set_tcp(config),
        lift_here(config),
        f"  movel(p[{above}], a={m.acceleration:.4f}, v={m.travel_speed:.4f})  # above vertex "
        f"{vertex}",
        f"  movel(p[{at}], a={touch_acceleration(m):.4f}, v={m.approach_speed:.4f})  # touch down",
        *(lines[i] for i in range(vertex + 1, j.last + 1)),
        next(ln for ln in reversed(text) if ln.rstrip().endswith("# lift")),
        "end",
    ]
    return ["\n".join(body) + "\n", *programs[j.index + 1 :]], j.index


@dataclass(frozen=True)
class MoveProgress:
    """Where the drawing is: the move under way (estimated), of how many, and the time."""

    move: int
    moves: int
    elapsed: float
    left: float
    program: int
    programs: int


class SessionControl:
    """Pause, play and stop a running :func:`draw_session` (from another thread, a signal
    handler or its progress callback)."""

    def __init__(self) -> None:
        self.stop_event = threading.Event()
        self._requests: list[str] = []
        self.paused = False

    def pause(self) -> None:
        self._requests.append("pause")

    def play(self) -> None:
        self._requests.append("play")

    def toggle(self) -> None:
        self._requests.append("play" if self.paused else "pause")

    def stop(self) -> None:
        self.stop_event.set()

    def take(self) -> list[str]:
        out = []
        while self._requests:
            out.append(self._requests.pop(0))
        return out


def _move_times(programs: Sequence[str]) -> list[np.ndarray]:
    """Estimated seconds per movep of each program (length / commanded speed)."""
    out = []
    for text in programs:
        moves = re.findall(r"move[pl]\(p\[([^\]]+)\][^v]*v=([0-9.eE+-]+)", text)
        if len(moves) < 2:
            out.append(np.zeros(0))
            continue
        pts = np.array([[float(x) for x in m[0].split(",")[:3]] for m in moves])
        speeds = np.array([float(m[1]) for m in moves[1:]])
        out.append(np.linalg.norm(np.diff(pts, axis=0), axis=1) / np.maximum(speeds, 1e-3))
    return out


def _targets(text: str) -> np.ndarray:
    """The positions (m) the ``movep`` lines of a program go to, in order."""
    poses = [m.split(",")[:3] for m in re.findall(r"movep\(p\[([^\]]+)\]", text)]
    return np.array(poses, float).reshape(-1, 3)


@dataclass(frozen=True)
class Resumption:
    """What resuming a session sends: from ``vertex``, ``programs`` (the first new, replacing
    original program ``first``), and their planned ``seconds`` when the originals' were given."""

    vertex: int
    first: int
    programs: list[str]
    seconds: list[float] | None


def plan_resume(
    programs: Sequence[str],
    script_text: str,
    config: DrawingConfig,
    state_file: Path,
    expected_seconds: Sequence[float] | None = None,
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
    seconds = None
    if expected_seconds is not None:
        expected = list(expected_seconds)
        done = (start_vertex - ranges[first].first + 1) / (
            ranges[first].last - ranges[first].first + 1
        )
        seconds = [expected[first] * (1 - done), *expected[first + 1 :]]
    return Resumption(start_vertex, first, to_send, seconds)


def draw_session(
    programs: Sequence[str],
    script_text: str,
    host: str,
    config: DrawingConfig,
    *,
    state_file: Path,
    resume: bool | Resumption = False,
    port: int | None = None,
    dashboard_port: int | None = None,
    poll_interval: float = 0.2,
    expected_seconds: Sequence[float] | None = None,
    control: SessionControl | None = None,
    on_progress: Callable[[MoveProgress], None] | None = None,
    timeout: float = 5.0,
) -> tuple[SendReport, SessionState]:
    """Draw ``programs`` (the programs of ``script_text``) as a session kept in ``state_file``.

    With ``resume``, continue the session in ``state_file`` from its last acknowledged vertex
    (``True``; or the :func:`plan_resume` a caller has made already, which is not made again).

    Raises
    ------
    SessionError
        ``resume`` without a state file for this script, or it is already done, or the
        programs that would resume it fail :func:`chitrakar.machine.urscript.check_script`.
    RobotError
        As :func:`chitrakar.devices.send.send_programs`; the state file is written first.
    """
    ranges = program_ranges(programs)
    total = ranges[-1].last
    digest = script_digest(script_text)
    port = port or config.robot.port
    dashboard_port = dashboard_port or config.robot.dashboard_port
    expected = list(expected_seconds) if expected_seconds is not None else None
    start_vertex, first = 0, 0
    to_send = list(programs)
    if resume:
        plan = (
            resume
            if isinstance(resume, Resumption)
            else plan_resume(programs, script_text, config, state_file, expected)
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
    move_times = _move_times(to_send)
    if expected is None:
        expected = [float(t.sum()) for t in move_times]
    state = SessionState(digest, len(programs), total, 0, start_vertex, "running")
    save_state(state_file, state)
    control = control or SessionControl()
    # the robot's reported tool position, matched to the vertices of the program under way
    targets = [_targets(text) for text in to_send]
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
            answer = dashboard_query(host, command, port=dashboard_port, timeout=timeout)
            control.paused = request == "pause" and not answer.lower().startswith("failed")
            state = replace(state, status="paused" if control.paused else "running")
            save_state(state_file, state)
        if on_progress is not None:
            assert expected is not None
            # send_programs' left = the rest of this program + the later ones, as planned
            in_program = max(0.0, expected[index] - (left - math.fsum(expected[index + 1 :])))
            times = move_times[index]
            done = int(np.searchsorted(np.cumsum(times), in_program)) if len(times) else 0
            move = tracked.get(index, min(first_vertex[index] + done, last_vertex[index]))
            on_progress(MoveProgress(move, total, elapsed, left, index, count))

    try:
        report = send_programs(
            to_send,
            host,
            port=port,
            dashboard_port=dashboard_port,
            poll_interval=poll_interval,
            expected_seconds=expected,
            on_progress=progress,
            stop_event=control.stop_event,
            timeout=timeout,
            on_pose=pose,
        )
    except KeyboardInterrupt:
        # send_programs has stopped the program: lift the pen, keep the vertex
        state = replace(state, status="stopped", message="interrupted (Ctrl-C)")
        save_state(state_file, state)
        _lift(host, config, port, dashboard_port, timeout, poll_interval)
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
            _lift(host, config, port, dashboard_port, timeout, poll_interval)
    else:
        state = replace(state, status="done", acknowledged=total)
        save_state(state_file, state)
    return report, state


def _check_resumed(to_send: Sequence[str], programs: Sequence[str], config: DrawingConfig) -> None:
    """The programs of a resume pass the checker, their poses on the IK branch of the
    original script's joint move (the arm drew on it, and a stop keeps it there)."""
    joints = re.search(r"^\s*movej\(\[([^\]]+)\]", programs[0], re.MULTILINE)
    q_branch = np.array([float(v) for v in joints.group(1).split(",")]) if joints else None
    problems = check_script("".join(to_send), config, q_branch=q_branch)
    if problems:
        raise SessionError(f"the resumed programs fail their check ({problems[0]}); not sent")


def _lift(
    host: str,
    config: DrawingConfig,
    port: int,
    dashboard_port: int,
    timeout: float,
    poll_interval: float,
) -> None:
    """After our stop: lift the pen straight up where it stands."""
    program = lift_program(config)
    problems = check_script(program, config)
    if problems:  # never expected: the session and the checker disagree
        raise RobotError(
            f"stopped, but the lift program fails its check ({problems[0]}): lift it by hand"
        )
    try:
        send_programs(
            [program],
            host,
            port=port,
            dashboard_port=dashboard_port,
            timeout=timeout,
            poll_interval=poll_interval,
        )
    except RobotError as exc:
        raise RobotError(f"stopped, but could not lift the pen ({exc}): lift it by hand") from exc
