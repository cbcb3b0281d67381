"""A stand-in for a UR controller on 127.0.0.1: a secondary interface and a dashboard server.

Real sockets on ephemeral ports, one thread per connection. A program is "received" when the
bytes on a secondary connection end with ``end\\n``; it then runs for ``run_polls`` dashboard
``programState`` queries (polls, not wall time, so the tests are deterministic) and stops.

Like a real controller it serves any number of clients at once, and a program that arrives on
any secondary connection while another one runs replaces it (``replaced``, the event
``program_replaced``: on an arm, a pen-down program abandoned where it stands).

What it saw, for tests to wait on (``_harness.wait_until``): ``programs``, ``commands``,
``connections``, ``accepted`` (secondary connections), ``polls`` (of the running program), and
the event ``program_arrived`` (set by each program).

:meth:`FakeUR.hold_progress` holds the sender between the program it sent and its first report
of it: the ``programState`` questions after the next program arrives are not answered (nor
counted: the arm does not move) until :meth:`FakeUR.release_progress`; ``progress_held`` is set
as the first one waits (or, given a program and a number of polls, once that program has been
polled that often: mid-program). With no sender asking, :meth:`FakeUR.run_to_end` runs the
program under way to its end, :meth:`FakeUR.run_polls_more` a few polls on, and
:meth:`FakeUR.jog` moves the arm by hand.

The tool pose it streams is that of the active TCP, which its cartesian info reports after
it: while a program runs, the one the program set (``set_tcp``); once none runs,
``FakeUR.idle_tcp`` if set (a controller that falls back to its installation's default TCP,
e.g. the flange, ``(0, 0, 0, 0, 0, 0)``), and ``FakeUR.report_tcp_offset = False`` leaves the
offset out (the cartesian info of a controller that reports none).
"""

from __future__ import annotations

import bisect
import itertools
import math
import re
import select
import socket
import struct
import threading
import time
from collections.abc import Callable, Iterable, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

GREETING = "Connected: Universal Robots Dashboard Server"


def package(kind: int, body: bytes) -> bytes:
    """One secondary-interface package: big-endian length (header included), type, body."""
    return struct.pack(">iB", 5 + len(body), kind) + body


def version_message() -> bytes:
    """The greeting of a CB3 controller: robot message (20) of subtype version (3)."""
    name = b"URControl"
    body = struct.pack(">QbB", 0, -2, 3) + struct.pack(">B", len(name)) + name
    body += struct.pack(">BBii", 3, 15, 7, 106) + b"12-12-2022, 10:17:51"
    return package(20, body)


#: The TCP offset of a program that sets none, and the tool's orientation (pen down).
DEFAULT_TCP = (0.0, 0.0, 0.15, 0.0, 0.0, 0.0)
PEN_DOWN = (0.0, 3.14159, 0.0)


def robot_state(
    *,
    running: bool,
    paused: bool = False,
    protective: bool = False,
    pose: Sequence[float] | None = None,
    tcp_offset: Sequence[float] | None = DEFAULT_TCP,
) -> bytes:
    """A robot state package (16) holding one robot mode data sub-package (0), and with
    ``pose`` (x, y, z, rx, ry, rz) a cartesian info one (4: the tool pose, then the TCP
    offset ``tcp_offset``, left out if None)."""
    flags = (True, True, True, False, protective, running, paused)
    sub = struct.pack(">Q7?BBddd", 0, *flags, 7, 0, 1.0, 1.0, 1.0)
    body = struct.pack(">IB", 5 + len(sub), 0) + sub
    if pose is not None:
        values = [*pose, *(tcp_offset or ())]
        cart = struct.pack(f">{len(values)}d", *values)
        body += struct.pack(">IB", 5 + len(cart), 4) + cart
    return package(16, body)


def _matrix(pose: Sequence[float]) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = Rotation.from_rotvec(pose[3:6]).as_matrix()
    out[:3, 3] = pose[:3]
    return out


def tool_pose(
    tip: Point, orientation: Sequence[float], pen_tcp: Sequence[float], active: Sequence[float]
) -> tuple[float, ...]:
    """The pose a controller reports for the active TCP ``active`` of an arm whose pen tip
    (TCP ``pen_tcp``) is at ``tip`` with ``orientation``: the flange (the tip's pose times the
    pen TCP's inverse) times ``active``; the tip's pose itself when ``active`` is the pen's."""
    if tuple(active) == tuple(pen_tcp):
        return (*tip, *orientation)
    flange = _matrix((*tip, *orientation)) @ np.linalg.inv(_matrix(pen_tcp))
    reported = flange @ _matrix(active)
    rotvec = Rotation.from_matrix(reported[:3, :3]).as_rotvec()
    return (*(float(v) for v in reported[:3, 3]), *(float(v) for v in rotvec))


_MOVE = re.compile(
    rb"(?P<kind>movej|movel|movep)\((?:p\[(?P<pose>[^\]]+)\]"
    rb"|pose_add\(get_actual_tcp_pose\(\), p\[(?P<offset>[^\]]+)\]\)|\[[^\]]*\])"
    rb"[^\n]*?v=(?P<v>[0-9.]+)(?:, r=(?P<r>[0-9.]+))?"
)
_SET_TCP = re.compile(rb"set_tcp\(p\[(?P<tcp>[^\]]+)\]\)")
#: m/s: how fast the fake's tool goes on a joint move (its path is taken as a straight line)
JOINT_MOVE_SPEED = 0.25

Point = tuple[float, float, float]


class ArmPath:
    """Where an arm running one program is, by time, as a UR arm moves: from where it stands
    along each move at its commanded speed (acceleration left out), a ``movep`` corner cut
    by its blend radius (a chord between the points that far before and after it; within
    the radius of the line, as a UR blend), a ``movel(pose_add(get_actual_tcp_pose(), ...))``
    relative to where it is, and a ``movej`` straight to the pose the next move starts from.

    ``duration`` is the program's seconds; :meth:`at` the tool position at a time,
    :meth:`moves_done` how many ``movep`` targets it has reached by then.
    """

    def __init__(self, program: bytes, start: Point | None) -> None:
        set_tcp = _SET_TCP.search(program)
        #: the TCP the program sets (its poses are that TCP's), and its poses' orientation
        self.tcp = (
            DEFAULT_TCP if set_tcp is None else tuple(float(v) for v in set_tcp["tcp"].split(b","))
        )
        self.orientation = PEN_DOWN
        moves = list(_MOVE.finditer(program))
        points: list[Point] = [] if start is None else [start]
        speeds: list[float] = []  # of the segment ending at each point after the first
        radii: list[float] = [0.0] * len(points)
        drawing: list[bool] = [False] * len(points)  # reached by a movep
        joint = False
        for m in moves:
            if m["kind"] == b"movej":
                joint = True  # to the pose the next move starts from
                continue
            if m["offset"] is not None:
                if not points:
                    continue  # relative to a pose the fake does not know
                dx, dy, dz = (float(v) for v in m["offset"].split(b",")[:3])
                x, y, z = points[-1]
                target: Point = (x + dx, y + dy, z + dz)
            else:
                values = [float(v) for v in m["pose"].split(b",")]
                target = (values[0], values[1], values[2])
                if len(values) >= 6:
                    self.orientation = (values[3], values[4], values[5])
            if joint and points:
                # the joint move ends where this move starts: at the previous pose (the checker's
                # rule: the movej puts the pen on the approach pose, which is this move's target)
                points.append(target)
                speeds.append(JOINT_MOVE_SPEED)
                radii.append(0.0)
                drawing.append(False)
                joint = False
                continue
            joint = False
            if not points:
                points.append(target)
                radii.append(0.0)
                drawing.append(False)
                continue
            points.append(target)
            speeds.append(max(float(m["v"]), 1e-3))
            radii.append(float(m["r"]) if m["r"] is not None else 0.0)
            drawing.append(m["kind"] == b"movep")
        self.points = points
        self.drawing = drawing
        lengths = [math.dist(a, b) for a, b in itertools.pairwise(points)]
        self.arc = [0.0, *itertools.accumulate(lengths)]
        self.times = [
            0.0,
            *itertools.accumulate(d / v for d, v in zip(lengths, speeds, strict=True)),
        ]
        # a blend never reaches past half of either segment (the checker allows
        # BLEND_FRACTION, 0.49)
        self.radii = [
            0.0 if i in (0, len(points) - 1) else min(r, lengths[i - 1] / 2, lengths[i] / 2)
            for i, r in enumerate(radii)
        ]
        self.duration = self.times[-1] if points else 0.0

    def _on_line(self, s: float) -> Point:
        i = min(max(bisect.bisect_right(self.arc, s) - 1, 0), len(self.points) - 2)
        length = self.arc[i + 1] - self.arc[i]
        f = 0.0 if length <= 0 else min(max((s - self.arc[i]) / length, 0.0), 1.0)
        a, b = self.points[i], self.points[i + 1]
        return (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2]))

    def at(self, t: float) -> Point | None:
        """The tool position ``t`` seconds into the program (its end after ``duration``)."""
        if not self.points:
            return None
        if len(self.points) == 1:
            return self.points[0]
        t = min(max(t, 0.0), self.duration)
        i = min(max(bisect.bisect_right(self.times, t) - 1, 0), len(self.points) - 2)
        span = self.times[i + 1] - self.times[i]
        s = self.arc[i] + (0.0 if span <= 0 else (t - self.times[i]) / span) * (
            self.arc[i + 1] - self.arc[i]
        )
        for k in (i, i + 1):  # the corner the arm may be cutting
            r = self.radii[k]
            if r > 0 and abs(s - self.arc[k]) < r:
                a, b = self._on_line(self.arc[k] - r), self._on_line(self.arc[k] + r)
                f = (s - self.arc[k] + r) / (2 * r)
                return (
                    a[0] + f * (b[0] - a[0]),
                    a[1] + f * (b[1] - a[1]),
                    a[2] + f * (b[2] - a[2]),
                )
        return self._on_line(s)

    def moves_done(self, t: float) -> int:
        """The ``movep`` moves whose target the arm has reached ``t`` seconds in."""
        return sum(1 for k, d in enumerate(self.drawing) if d and self.times[k] <= t)


def _unread(conn: socket.socket) -> bool:
    """Bytes (or the end) wait on ``conn``, not yet read."""
    try:
        return bool(select.select([conn], [], [], 0)[0])
    except (OSError, ValueError):
        return False


def runtime_exception(line: int, column: int, text: str) -> bytes:
    """A robot message (20) of subtype runtime exception (10)."""
    body = struct.pack(">QbBii", 0, -2, 10, line, column) + text.encode()
    return package(20, body)


EXCEPTION = runtime_exception(2, 3, "compile_error_name_not_found:movez:")


class FakeUR:
    """A scripted controller. Ports: ``secondary_port``, ``dashboard_port``.

    Parameters
    ----------
    run_polls : int
        programState answers PLAYING this many times per program, then STOPPED.
    greeting_delay : float
        Seconds before the secondary greeting is sent; bytes the client sends meanwhile set
        ``early_bytes``.
    starts : bool
        False: received programs never start.
    protective_stop : (program, poll), optional
        At that programState poll (1-based) of that program (0-based) the robot goes into a
        protective stop: safety PROTECTIVE_STOP, program PAUSED.
    safety_commands : which of "safetystatus", "safetymode" are understood.
    safety : the initial safety status.
    dashboard_shows_scripts : False: programState says STOPPED even while a program runs.
    stream_state : send robot state packages (every 10 ms and on each change).
    runtime_exception : (program, when), optional
        That program (0-based) is aborted with a runtime exception, when it arrives
        ("arrival": it never starts) or as it ends ("end": the message follows the state change).
    initial_state : "PLAYING" simulates a program already running from the pendant.
    safety_reply, state_reply : str, optional
        Answer these instead of the real safety status / program state (e.g. ``"OK"``);
        attributes, so a test may set them while a program runs.
    dashboard_lost : (program, poll), optional
        At that programState poll the dashboard server closes the connection unanswered;
        with ``dashboard_returns=False`` it then closes every new connection at once (the
        controller unreachable), else it serves new connections as before.
    dashboard_stall : float
        With the dashboard down (above), a new connection is not closed: its greeting comes
        this many seconds late, and then nothing it is asked is answered (a controller that
        hangs); ``stalled_at`` holds when each such connection was accepted.
    program_polls : {program index: polls}, optional
        A run length other than ``run_polls`` for those programs (0-based arrival order).
    stream_poses : with ``stream_state``, also stream the tool position as an arm moves
        (:class:`ArmPath`): along each program's moves, travel included, between their
        targets, over the program's polls; it stands where a stop left it. ``position`` is
        where it is, :meth:`moves_done` the ``movep`` moves of a program it has completed
        (and with ``record_passed`` set, ``passed_at`` what it had completed at each position
        streamed).
    greeting_gate : threading.Event, optional
        Each secondary connection sends its greeting only once this is set (a client that
        must wait for it cannot send its program before).
    secondary_lost : (program, poll), optional
        At that programState poll the secondary connection of the running program is closed
        (its stream ends); the program runs on.

    ``on_secondary_connect``, an attribute: a callable given the 0-based number of each
    secondary connection as it is accepted, before its greeting (e.g. to have another client
    start a program just then).

    :meth:`hold_progress` and :meth:`release_progress`: hold the questions that would report
    the next program's run (see the module).
    """

    def __init__(
        self,
        *,
        run_polls: int = 3,
        greeting_delay: float = 0.0,
        starts: bool = True,
        protective_stop: tuple[int, int] | None = None,
        safety_commands: Iterable[str] = ("safetystatus", "safetymode"),
        safety: str = "NORMAL",
        dashboard_shows_scripts: bool = True,
        stream_state: bool = False,
        runtime_exception: tuple[int, str] | None = None,
        initial_state: str = "STOPPED",
        safety_reply: str | None = None,
        state_reply: str | None = None,
        dashboard_lost: tuple[int, int] | None = None,
        dashboard_returns: bool = True,
        dashboard_stall: float = 0.0,
        program_polls: dict[int, int] | None = None,
        stream_poses: bool = False,
        greeting_gate: threading.Event | None = None,
        secondary_lost: tuple[int, int] | None = None,
    ) -> None:
        self.greeting_gate = greeting_gate
        self.secondary_lost = secondary_lost
        self._hold_from: int | None = None  # programState held once this many programs came
        self._hold_polls = 0  # ...and the last of them was polled this often
        self._released = threading.Event()
        self._release_answers = True  # a held question is answered once released
        self.progress_held = threading.Event()  # a programState question waits, unanswered
        self._secondaries: set[socket.socket] = set()  # the open secondary connections...
        self._reading: set[socket.socket] = set()  # ...and those whose bytes are being read
        self.on_secondary_connect: Callable[[int], None] | None = None
        self.accepted = 0  # secondary connections accepted
        self.replaced: list[int] = []  # programs (arrival order) that replaced a running one
        self.program_replaced = threading.Event()
        self.safety_reply = safety_reply
        self.state_reply = state_reply
        self.dashboard_lost = dashboard_lost
        self.dashboard_returns = dashboard_returns
        self.dashboard_stall = dashboard_stall
        self.stalled_at: list[float] = []  # time.monotonic() of each stalled connection
        self.dashboard_down = False  # closes new dashboard connections unanswered
        self._drop = False  # the connection that asked is closed instead of answered
        self.stream_poses = stream_poses
        self.idle_tcp: tuple[float, ...] | None = None  # the active TCP once no program runs
        self.report_tcp_offset = True  # the cartesian info ends with the active TCP's offset
        self._arms: list[ArmPath] = []  # each program's path, in arrival order
        self._arm_times: list[float] = []  # the seconds into it the arm has come
        self.position: Point | None = None  # where the tool is (None before any program)
        self._moving: int | None = None  # the program the arm follows (the last started)
        self.record_passed = False  # an attribute: True fills passed_at
        # each position streamed -> (program, its movep moves completed there)
        self.passed_at: dict[Point, tuple[int, int]] = {}
        self.run_polls = run_polls
        self.program_polls = dict(program_polls or {})
        self.greeting_delay = greeting_delay
        self.starts = starts
        self.protective_stop = protective_stop
        self.safety_commands = frozenset(safety_commands)
        self.safety = safety
        self.dashboard_shows_scripts = dashboard_shows_scripts
        self.stream_state = stream_state
        self.runtime_exception = runtime_exception
        self._current: socket.socket | None = None  # the connection of the latest program
        self.state = initial_state
        self.polls = 0
        self.programs: list[bytes] = []  # each complete program, in arrival order
        self.state_at_arrival: list[str] = []  # the program state when each one arrived
        self.connections: list[bytes] = []  # every byte of each closed secondary connection
        self.commands: list[str] = []
        self.early_bytes = False
        self.program_arrived = threading.Event()
        self.lock = threading.Lock()
        self._changed = threading.Condition(self.lock)
        self._closing = threading.Event()
        self._threads: list[threading.Thread] = []
        self._secondary = self._listen(self._serve_secondary)
        self._dashboard = self._listen(self._serve_dashboard)
        self.secondary_port = self._secondary.getsockname()[1]
        self.dashboard_port = self._dashboard.getsockname()[1]

    # -- plumbing -----------------------------------------------------------------------------

    def _listen(self, serve: object) -> socket.socket:
        server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        server.bind(("127.0.0.1", 0))
        server.listen(8)
        server.settimeout(0.02)
        self._spawn(self._accept, server, serve)
        return server

    def _spawn(self, target: object, *args: object) -> None:
        thread = threading.Thread(target=target, args=args, daemon=True)  # type: ignore[arg-type]
        self._threads.append(thread)
        thread.start()

    def _accept(self, server: socket.socket, serve: object) -> None:
        while not self._closing.is_set():
            try:
                conn, _ = server.accept()
            except (TimeoutError, OSError):
                continue
            self._spawn(serve, conn)

    def close(self) -> None:
        self._closing.set()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self._secondary.close()
        self._dashboard.close()

    def hold_progress(self, *, program: int | None = None, polls: int = 0) -> None:
        """From the next program on (or program ``program``, 0-based arrival order), once
        ``polls`` questions of it were answered, hold every ``programState`` question
        unanswered (the sender waits for its report; the arm stays where it is) until
        :meth:`release_progress`. A question comes after the program's bytes were sent: they
        are read first, so the hold never misses the program."""
        with self.lock:
            self._hold_from = (len(self.programs) if program is None else program) + 1
            self._hold_polls = polls
            self._released.clear()
            self.progress_held.clear()

    def release_progress(self, *, answer: bool = True) -> None:
        """End the hold: the questions held are answered (``answer``), or their connections
        closed unanswered (the controller cut off: the sender's answer never comes), and no
        more are held."""
        with self.lock:
            self._hold_from = None
            self._release_answers = answer
            self._released.set()

    def _held(self, command: str) -> bool:
        """Hold ``command`` while :meth:`hold_progress` says so; whether it is to be dropped
        unanswered."""
        if command != "programState":
            return False
        with self._changed:
            if self._hold_from is None:
                return False
            # the program the sender sent before asking is in its connection's queue: read it
            self._changed.wait_for(
                lambda: not self._reading and not any(map(_unread, self._secondaries)), 2.0
            )
            if self._hold_from is None or len(self.programs) < self._hold_from:
                return False
            if len(self.programs) == self._hold_from and self.polls < self._hold_polls:
                return False  # not yet: the arm goes on
            self.progress_held.set()
        while not self._released.wait(0.01):
            if self._closing.is_set():
                return True
        return not self._release_answers

    def wait_connections(self, n: int, timeout: float = 2.0) -> list[bytes]:
        """The bytes of the first ``n`` closed secondary connections (waits for them)."""
        with self._changed:
            self._changed.wait_for(lambda: len(self.connections) >= n, timeout)
            return list(self.connections)

    # -- secondary interface ------------------------------------------------------------------

    def _serve_secondary(self, conn: socket.socket) -> None:
        received = bytearray()
        with self._changed:
            number = self.accepted
            self.accepted += 1
            self._secondaries.add(conn)
            self._changed.notify_all()
        try:
            if self.on_secondary_connect is not None:
                self.on_secondary_connect(number)
            while self.greeting_gate is not None and not self.greeting_gate.wait(0.01):
                if self._closing.is_set():
                    return
            if self.greeting_delay:
                readable, _, _ = select.select([conn], [], [], self.greeting_delay)
                if readable:
                    self.early_bytes = True
            conn.sendall(version_message())
            while not self._closing.is_set():
                if self.stream_state:
                    with self.lock:
                        running = self.state in ("PLAYING", "PAUSED")
                        protective = self.safety == "PROTECTIVE_STOP"
                        pose, offset = self._pose()
                    conn.sendall(
                        robot_state(
                            running=running, protective=protective, pose=pose, tcp_offset=offset
                        )
                    )
                readable, _, _ = select.select([conn], [], [], 0.01)
                if not readable:
                    continue
                with self._changed:
                    self._reading.add(conn)
                try:
                    chunk = conn.recv(65536)
                    if not chunk:
                        break
                    received += chunk
                    if received.endswith(b"\nend\n"):
                        self._program_arrived(conn, bytes(received))
                finally:
                    with self._changed:
                        self._reading.discard(conn)
                        self._changed.notify_all()  # read: a question held until it was goes on
        except OSError:
            pass
        finally:
            with self._changed:
                self._secondaries.discard(conn)
            conn.close()
            with self._changed:
                self.connections.append(bytes(received))
                self._changed.notify_all()

    def _program_arrived(self, conn: socket.socket, received: bytes) -> None:
        with self.lock:
            index = len(self.programs)
            if self.state in ("PLAYING", "PAUSED"):
                # a real controller stops the running program and runs this one instead
                self.replaced.append(index)
                self.program_replaced.set()
            self.state_at_arrival.append(self.state)
            self.programs.append(received)
            self.program_arrived.set()
            self._current = conn
            self._advance()  # the arm leaves the last program where it is
            self._arms.append(ArmPath(received, self.position))
            self._arm_times.append(0.0)
            if self.runtime_exception == (index, "arrival"):
                conn.sendall(EXCEPTION)
                return
            if self.starts:
                self.state, self.polls, self._moving = "PLAYING", 0, index
                if self.stream_state:
                    conn.sendall(robot_state(running=True))

    # -- dashboard server ---------------------------------------------------------------------

    def _serve_dashboard(self, conn: socket.socket) -> None:
        buf = b""
        if self.dashboard_down and self.dashboard_stall:
            self.stalled_at.append(time.monotonic())
            try:
                if not self._closing.wait(self.dashboard_stall):
                    conn.sendall(GREETING.encode() + b"\n")
                    self._closing.wait()  # what it is asked goes unanswered
            except OSError:
                pass
            finally:
                conn.close()
            return
        if self.dashboard_down:
            conn.close()
            return
        try:
            conn.sendall(GREETING.encode() + b"\n")
            while not self._closing.is_set():
                readable, _, _ = select.select([conn], [], [], 0.01)
                if not readable:
                    continue
                chunk = conn.recv(4096)
                if not chunk:
                    break
                buf += chunk
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    if self._held(line.decode().strip()):
                        return  # closed below, unanswered
                    reply = self.answer(line.decode().strip())
                    if self._drop:
                        self._drop = False
                        return  # closed below, unanswered
                    conn.sendall(reply.encode() + b"\n")
        except OSError:
            pass
        finally:
            conn.close()

    def answer(self, command: str) -> str:
        with self.lock:
            self.commands.append(command)
            if command == "programState":
                return self._program_state()
            if command in ("safetystatus", "safetymode") and command in self.safety_commands:
                if self.safety_reply is not None:
                    return self.safety_reply
                return f"{command.capitalize()}: {self.safety}"
            if command == "robotmode":
                return "Robotmode: RUNNING"
            if command == "pause":
                if self.state == "PLAYING":
                    self.state = "PAUSED"
                    return "Pausing program"
                return "Failed to execute: pause"
            if command == "play":
                if self.state == "PAUSED" and self.safety == "NORMAL":
                    self.state = "PLAYING"
                    return "Starting program"
                return "Failed to execute: play"
            if command == "stop":
                if self.state in ("PLAYING", "PAUSED"):
                    self.state = "STOPPED"
                    return "Stopped"
                return "Failed to execute: stop"
            return f"Could not understand: '{command}'"

    def _advance(self) -> None:
        # with the lock held: the running program's time follows its polls (spread evenly
        # over them), which stop counting at a stop, a pause or its end: the arm stays there
        index = self._moving
        if index is None:
            return
        polls = self.program_polls.get(index, self.run_polls)
        arm = self._arms[index]
        self._arm_times[index] = arm.duration * min(self.polls, polls) / max(polls, 1)
        self.position = arm.at(self._arm_times[index]) or self.position

    def _pose(self) -> tuple[tuple[float, ...] | None, tuple[float, ...] | None]:
        # called with the lock held: the tool pose of the active TCP, and that TCP's offset
        if not self.stream_poses:
            return None, None
        self._advance()
        if self.position is not None and self._moving is not None and self.record_passed:
            arm, t = self._arms[self._moving], self._arm_times[self._moving]
            self.passed_at[self.position] = (self._moving, arm.moves_done(t))
        if self.position is None:
            return None, None
        pen, orientation = DEFAULT_TCP, PEN_DOWN
        if self._arms:  # the last program the arm moved for: its TCP, its orientation
            arm = self._arms[self._moving if self._moving is not None else -1]
            pen, orientation = arm.tcp, arm.orientation
        active = pen
        if self.idle_tcp is not None and self.state not in ("PLAYING", "PAUSED"):
            active = self.idle_tcp
        pose = tool_pose(self.position, orientation, pen, active)
        return pose, (active if self.report_tcp_offset else None)

    def run_to_end(self) -> None:
        """The program under way runs to its end, as a controller's does with no sender
        asking (its arm goes along the rest of its moves), unless stopped first."""
        while self.answer("programState").startswith("PLAYING"):
            pass

    def run_polls_more(self, polls: int) -> None:
        """The program under way goes on for ``polls`` more of its polls (its arm with it)."""
        for _ in range(polls):
            self.answer("programState")

    def jog(self, position: Point) -> None:
        """The arm moved by hand (jogged on the pendant) to ``position``, no program running."""
        with self.lock:
            self._advance()
            self._moving, self.position = None, position

    def moves_done(self, index: int) -> int:
        """The ``movep`` moves of program ``index`` (arrival order) the arm has completed."""
        with self.lock:
            self._advance()
            return self._arms[index].moves_done(self._arm_times[index])

    def _program_state(self) -> str:
        # called with the lock held; each poll of a running program is one tick of it
        if self.state == "PLAYING" and self.programs:
            self.polls += 1
            index = len(self.programs) - 1
            if self.dashboard_lost == (index, self.polls):
                self._drop, self.dashboard_down = True, not self.dashboard_returns
                return ""
            if self.secondary_lost == (index, self.polls) and self._current is not None:
                self._current.shutdown(socket.SHUT_RDWR)  # its serving thread then closes it
            if self.protective_stop == (index, self.polls):
                self.safety, self.state = "PROTECTIVE_STOP", "PAUSED"
            elif self.polls > self.program_polls.get(index, self.run_polls):
                self.state = "STOPPED"
                if self.runtime_exception == (index, "end") and self._current is not None:
                    self._current.sendall(EXCEPTION)
        if self.state_reply is not None:
            return self.state_reply
        shown = self.state if self.dashboard_shows_scripts or not self.programs else "STOPPED"
        return f"{shown} <unnamed>"
