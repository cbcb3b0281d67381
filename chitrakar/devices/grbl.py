"""Driving a GRBL pen plotter over a serial port: streaming G-code, status, hold and resume.

Two layers, as GRBL documents its interface (``doc/markdown/interface.md`` of grbl 1.1):

* :class:`GrblPort`, the wire protocol. Lines of G-code, each answered by ``ok`` or
  ``error:N``; real-time one-byte commands that GRBL picks out of the stream at any time and
  never answers with ``ok``: ``?`` (a status report ``<Idle|MPos:...|...>``), ``!`` (feed
  hold: decelerate to a stop and wait), ``~`` (cycle start: resume) and ``0x18`` (soft reset,
  answered by the greeting ``Grbl 1.1h ['$' for help]``). ``ALARM:N`` and ``[MSG:...]`` lines
  may come at any time.
* :func:`stream_gcode`, the policy. GRBL's *character-counting* streaming: a line is sent as
  soon as the characters of all lines not yet answered, this one included, fit in GRBL's
  serial receive buffer (128 bytes), so the planner never starves and the buffer never
  overflows. An ``error:N`` answer, an alarm, a stall, a stop request or Ctrl-C stops the
  drawing the same way: feed hold, wait until the machine has stopped, soft reset (the
  position is kept, since it is not moving), then the pen-up command. Where GRBL will not
  take it (an alarm it was in already, a safety door open) the message says so and why.

Every wait is bounded, by progress rather than a total (see :func:`stream_gcode`); nothing is
resumed and no alarm is unlocked automatically, except one our own reset raised, to lift the
pen, and the message says so. The behaviour follows GRBL 1.1's source (gnea/grbl,
``grbl/protocol.c``, ``serial.c``, ``report.c``, ``motion_control.c``).
"""

from __future__ import annotations

import math
import re
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from ..errors import DeviceError, ParameterError
from ..machine.plotter import GRBL_LINE_CHARS
from ..machine.plotter import gcode_lines as gcode_lines  # what plot accepts: the dialect we write
from .control import Requests

#: GRBL's serial receive buffer (bytes, ``RX_BUFFER_SIZE`` in ``serial.h``); its own
#: streaming example (``doc/script/stream.py``) keeps one byte spare.
RX_BUFFER_SIZE = 128
#: GRBL's line buffer (``LINE_BUFFER_SIZE`` in ``protocol.h``): a line of more characters, its
#: newline included, overflows it (``error:11``).
LINE_BUFFER_SIZE = GRBL_LINE_CHARS + 1
#: The largest G-code file ``plot`` reads (32 MiB: over a million lines, hours of drawing;
#: the demo portrait's is 0.2 MB).
MAX_GCODE_BYTES = 32 * 2**20
#: GRBL's planner (``BLOCK_BUFFER_SIZE`` in ``planner.h``, 16 blocks on an ATmega328p): the
#: motions it may still hold when it answers the last line.
PLANNER_BLOCKS = 16
#: GRBL's default acceleration and rapid rate (``$120 = 10 mm/s^2``, ``$110 = 500 mm/min``
#: in ``defaults.h``): slower than any machine set up to draw, for the bound on the end.
SLOW_ACCELERATION = 10.0  # mm/s^2
SLOW_RAPID = 500.0  # mm/min
SOFT_RESET = b"\x18"
STATUS, HOLD, RESUME = b"?", b"!", b"~"
#: A few of GRBL 1.1's error codes, to say what went wrong in words.
ERRORS = {
    1: "G-code words consist of a letter and a value; letter was not found",
    2: "numeric value format is not valid or missing an expected value",
    3: "GRBL '$' system command was not recognised or supported",
    9: "G-code locked out during alarm or jog state",
    15: "jog target exceeds machine travel",
    20: "unsupported or invalid G-code command",
    22: "feed rate has not yet been set or is undefined",
    33: "motion command target is invalid",
}
#: GRBL 1.1's states and sub-states in words (``report_realtime_status`` in ``report.c``).
STATES = {
    ("Idle", None): "idle",
    ("Run", None): "running",
    ("Hold", 0): "a feed hold at rest: a hold button or a program pause",
    ("Hold", 1): "a feed hold, still decelerating",
    ("Door", 0): "the safety door was opened and is closed again; GRBL waits for a cycle start",
    ("Door", 1): "the safety door is open; the machine has stopped",
    ("Door", 2): "the safety door is open; the machine is stopping",
    ("Door", 3): "the safety door is closed; GRBL is resuming",
    ("Alarm", None): "in alarm",
    ("Check", None): "check mode ($C): lines are parsed, nothing moves",
    ("Home", None): "homing",
    ("Jog", None): "jogging",
    ("Sleep", None): "asleep ($SLP)",
}
#: GRBL 1.1's alarm codes (``doc/csv/alarm_codes_en_US.csv``).
ALARMS = {
    1: "hard limit triggered: the position is likely lost, home the machine",
    2: "soft limit: a motion target exceeds the machine's travel",
    3: "reset while in motion: the position is likely lost, home the machine",
    4: "probe fail: the probe was not in its expected initial state",
    5: "probe fail: no contact within the programmed travel",
    6: "homing fail: the homing cycle was reset",
    7: "homing fail: the safety door was opened during homing",
    8: "homing fail: the pull-off did not clear the limit switch",
    9: "homing fail: no limit switch found within the search distance",
    10: "homing fail: the second dual-axis limit switch did not trigger",
}
_STATUS = re.compile(r"^<([A-Za-z]+)(?::(\d+))?(?:\|(.*))?>$")
_GREETING = re.compile(r"^Grbl \S+")


class PlotterError(DeviceError):
    """The plotter could not be reached, refused a line, or stopped with an alarm (a device
    failure: exit status 3)."""


class PlotterNotReady(PlotterError):
    """A plot refused before anything was sent for the machine's state (it still runs lines
    it took, in alarm, a door open...): what to do is the machine's, not the session's."""

    #: The closing words of the message that tell a fresh plot to plot again (``", and plot
    #: again"``; empty: none): a resume says how to go on in their place.
    again: str = ""

    def __init__(self, *args: object, again: str = "", **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.again = again

    def without_again(self) -> str:
        """The message without :attr:`again` (for a resume's own "then continue with")."""
        text = str(self)
        return text[: -len(self.again)] if self.again and text.endswith(self.again) else text


@dataclass(frozen=True)
class Status:
    """One status report: ``state`` (Idle, Run, Hold, Alarm, ...), its sub-state (``Hold:0``
    is a completed hold, ``Hold:1`` still decelerating), the machine position (mm) and, if
    GRBL reports it (``$10`` with its buffer bit), ``buffer``: the planner blocks and
    receive-buffer bytes free (``Bf:15,128``)."""

    state: str
    substate: int | None
    position: tuple[float, ...]
    buffer: tuple[int, ...] = ()
    #: ``MPos`` (machine) or ``WPos`` (work: the G-code's coordinates), as ``$10`` chose
    machine: bool = True
    #: the work coordinate offset (``WCO:``), in the reports GRBL adds it to: WPos = MPos - WCO
    offset: tuple[float, ...] = ()

    @classmethod
    def parse(cls, line: str) -> Status | None:
        match = _STATUS.match(line.strip())
        if not match:
            return None
        position: tuple[float, ...] = ()
        buffer: tuple[int, ...] = ()
        offset: tuple[float, ...] = ()
        machine = True
        for field in (match.group(3) or "").split("|"):
            key, _, value = field.partition(":")
            try:
                if key in ("MPos", "WPos"):
                    position = tuple(float(v) for v in value.split(","))
                    machine = key == "MPos"
                elif key == "Bf":
                    buffer = tuple(int(v) for v in value.split(","))
                elif key == "WCO":
                    offset = tuple(float(v) for v in value.split(","))
            except ValueError:
                pass  # a garbled field: as if not reported
        sub = match.group(2)
        substate = int(sub) if sub is not None else None
        return cls(match.group(1), substate, position, buffer, machine, offset)


class GrblPort:
    """A serial connection to GRBL (or any object with pyserial's ``read``/``write``).

    Parameters
    ----------
    port : str or serial-like
        A device path (``/dev/ttyUSB0``, ``COM3``) opened with pyserial at ``baudrate``, or an
        already open object with ``read(n)``, ``write(data)``, ``close()`` and a read timeout.
    timeout : float
        Seconds allowed for every answer.
    """

    def __init__(self, port: Any, *, baudrate: int = 115_200, timeout: float = 5.0) -> None:
        if not timeout > 0:
            raise ParameterError(f"timeout must be a positive number of seconds, got {timeout}")
        self.timeout = timeout
        if isinstance(port, str):
            import serial  # pyserial

            try:
                # a write is bounded too: a device that stops reading fills the OS buffer
                self._serial: Any = serial.Serial(
                    port, baudrate=baudrate, timeout=0.05, write_timeout=timeout
                )
            except (serial.SerialException, OSError, ValueError) as exc:
                raise PlotterError(f"cannot open the serial port {port}: {exc}") from None
            self.where = port
        else:
            self._serial = port
            self.where = str(getattr(port, "port", None) or "the serial port")
        self._buf = bytearray()
        self.messages: list[str] = []  # ALARM / [MSG] / other lines seen, for the report

    def write(self, data: bytes) -> None:
        try:
            self._serial.write(data)
        except OSError as exc:
            raise PlotterError(f"lost the connection to {self.where}: {exc}") from None

    def readline(self, timeout: float | None = None) -> str | None:
        """The next non-empty line, or None if none came within ``timeout`` seconds."""
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        while True:
            if b"\n" in self._buf:
                line, _, rest = bytes(self._buf).partition(b"\n")
                self._buf = bytearray(rest)
                text = line.decode("ascii", errors="replace").strip()
                if text:
                    return text
                continue
            if time.monotonic() >= deadline:
                return None
            try:
                # one byte (waiting up to the port's read timeout), then whatever else is
                # there: pyserial's read(n) would wait for all n bytes
                chunk = self._serial.read(1)
                waiting = getattr(self._serial, "in_waiting", 0)
                if chunk and waiting:
                    chunk += self._serial.read(waiting)
            except OSError as exc:
                raise PlotterError(f"lost the connection to {self.where}: {exc}") from None
            if chunk:
                self._buf += chunk

    def wake(self) -> str:
        """Soft-reset GRBL and wait for its greeting (also what a freshly opened port needs:
        an Arduino resets on connect and greets)."""
        self.write(SOFT_RESET)
        deadline = time.monotonic() + self.timeout
        while (left := deadline - time.monotonic()) > 0:
            line = self.readline(left)
            if line is not None and _GREETING.match(line):
                return line
            if line is not None:
                self.messages.append(line)
        raise PlotterError(
            f"no GRBL greeting from {self.where} within {self.timeout:g} s: is a GRBL "
            "controller on this port, at this baud rate?"
        )

    def status(self) -> Status:
        """Ask ``?`` and return the status report (other lines are kept in ``messages``)."""
        report = self.ask_status()
        if report is None:
            raise PlotterError(f"no status report from {self.where} within {self.timeout:g} s")
        return report

    def ask_status(self, *, greeting_ends: bool = False) -> Status | None:
        """Ask ``?`` and return the status report, or None when none comes within the
        timeout (or, with ``greeting_ends``, when GRBL greets instead: it was reset); the
        other lines are kept in ``messages``."""
        self.write(STATUS)
        deadline = time.monotonic() + self.timeout
        while (left := deadline - time.monotonic()) > 0:
            line = self.readline(left)
            if line is None:
                break
            if greeting_ends and _GREETING.match(line):
                return None
            report = Status.parse(line)
            if report is not None:
                return report
            self.messages.append(line)
        return None

    def command(self, line: str) -> str:
        """Send one line and wait for its ``ok`` (or raise on ``error:N``)."""
        self.write(line.strip().encode("ascii") + b"\n")
        deadline = time.monotonic() + self.timeout
        while (left := deadline - time.monotonic()) > 0:
            answer = self.readline(left)
            if answer is None:
                break
            if answer == "ok":
                return answer
            if answer.startswith("error:"):
                raise PlotterError(f"GRBL refused {line.strip()!r}: {_describe(answer)}")
            self.messages.append(answer)
        raise PlotterError(f"no answer to {line.strip()!r} from {self.where}")

    def close(self) -> None:
        self._serial.close()


def _describe(answer: str) -> str:
    code = answer.partition(":")[2]
    meaning = ERRORS.get(int(code)) if code.isdigit() else None
    return f"{answer} ({meaning})" if meaning else answer


def check_gcode_size(size: int, name: str) -> None:
    """Refuse a G-code file of more than ``MAX_GCODE_BYTES`` (before reading it whole)."""
    if size > MAX_GCODE_BYTES:
        raise ParameterError(
            f"{name}: larger than the {MAX_GCODE_BYTES // 2**20} MiB plot reads "
            f"({size:,} bytes or more): not a drawing's G-code?"
        )


def gcode_text(data: bytes, name: str) -> str:
    """The text of a G-code file's bytes (``name`` for the message), refusing what is not
    text: a NUL byte or bytes that are not UTF-8 (comments may be UTF-8; lines must be ASCII,
    :func:`gcode_lines`). The message shows a short escaped excerpt, never the raw bytes."""
    check_gcode_size(len(data), name)
    try:
        if b"\0" in data:
            raise UnicodeDecodeError("utf-8", data, data.index(b"\0"), 0, "NUL")
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ParameterError(
            f"{name}: binary data, not a G-code text file (byte {exc.start:,}: "
            f"{data[exc.start : exc.start + 1]!r}; it starts {data[:12]!r})"
        ) from None


def pen_left_down(lines: Sequence[str], pen_up: Sequence[str]) -> str | None:
    """The line that leaves the pen down at the end of ``lines``, or None if they end with it
    up (or never set it).

    The pen is what ``pen_up`` sets: a Z axis (``G0 Z5``: up at or above 5) or a servo on
    the spindle's S word (``M3 S0``: up at S0). The last line of ``lines`` that sets it
    decides.

    >>> pen_left_down(["M3 S90", "G1 X1 F300", "M3 S0", "M2"], ["M3 S0", "G4 P0.3"]) is None
    True
    >>> pen_left_down(["G0 Z5", "G1 Z0 F300", "G1 X1"], ["G0 Z5"])
    'G1 Z0 F300'
    """
    k = pen_down_line(lines, pen_up)
    return None if k is None else lines[k]


def pen_down_line(lines: Sequence[str], pen_up: Sequence[str]) -> int | None:
    """The index of the line that leaves the pen down at the end of ``lines``, or None (see
    :func:`pen_left_down`)."""
    pen = [(k.upper(), float(v)) for line in pen_up for k, v in _WORD.findall(line)]
    key, up = next(((k, v) for k, v in pen if k in ("Z", "S")), (None, 0.0))
    if key is None:
        return None  # a pen-up that sets neither: nothing to compare with
    for index in range(len(lines) - 1, -1, -1):
        values = [float(v) for k, v in _WORD.findall(lines[index]) if k.upper() == key]
        if values:
            value = values[-1]
            return None if (value >= up if key == "Z" else value == up) else index
    return None


def lift_at_the_end(lines: Sequence[str], pen_up: Sequence[str]) -> list[str]:
    """``lines`` with ``pen_up`` before their closing program end (``M2``, ``M30``), if any."""
    end = len(lines)
    while end and re.fullmatch(r"[Mm]\s*0*(2|30)", lines[end - 1]):
        end -= 1
    return [*lines[:end], *pen_up, *lines[end:]]


class PlotControl(Requests):
    """Pause, resume and stop a running :func:`stream_gcode` from another thread or a signal
    handler."""

    def resume(self) -> None:
        self._requests.append(self.RESUME)

    def stop(self) -> None:
        self._requests.append("stop")


@dataclass(frozen=True)
class StreamReport:
    """What :func:`stream_gcode` did."""

    lines: int  # lines to send
    acknowledged: int  # lines answered ``ok``
    stopped: bool  # stopped by a request
    seconds: float
    peak_buffer: int  # most bytes ever waiting in GRBL's receive buffer
    note: str = ""  # after a stop, what it did: "the plotter was stopped and the pen lifted"


def stream_gcode(
    port: GrblPort,
    lines: Sequence[str],
    *,
    pen_up: Iterable[str] = ("M3 S0",),
    control: PlotControl | None = None,
    on_progress: Callable[[int, int, Status | None], None] | None = None,
    status_interval: float = 0.5,
    on_rest: Callable[[Status], None] | None = None,
    on_send: Callable[[int], None] | None = None,
    wake: bool = True,
) -> StreamReport:
    """Stream ``lines`` to GRBL with character counting, until the machine is idle again.

    Every wait is bounded (the port's ``timeout``, T): while lines are unanswered, GRBL must
    make progress (answer a line, or move: its reported position or planner changes) within
    T plus the dwells (``G4 P``) among them; after the last answer it must report ``Idle``,
    never standing still for T meanwhile, within T plus twice :func:`planned_seconds` of the
    motion it may still have queued. A stall is stopped as a stop request is, the message naming
    GRBL's state (``Door:1 (the safety door is open ...)``, ``Hold:0``, ...). Only the
    operator's own hold (``pause()``) waits for as long as it lasts.

    Parameters
    ----------
    port : GrblPort
        The connection; :meth:`GrblPort.wake` is called first (soft reset and greeting;
        refused before it while GRBL still runs lines it took: :func:`check_not_running`),
        and GRBL must then be ``Idle``: an alarm is never unlocked here (nothing is sent).
    lines : sequence of str
        G-code lines without comments (:func:`gcode_lines`), each at most
        ``LINE_BUFFER_SIZE - 1`` characters.
    pen_up : iterable of str
        What lifts the pen (the profile's ``line_end``), sent after any stop we make.
    control : PlotControl, optional
        ``pause()`` sends a feed hold ``!``, ``resume()`` a cycle start ``~``, ``stop()``
        stops as described in the module docstring.
    on_progress : callable, optional
        ``on_progress(acknowledged, total, status)`` after each answer and status report.
    status_interval : float
        Seconds between ``?`` status queries.
    on_rest : callable, optional
        ``on_rest(status)`` after any stop, with the report that says the machine is at rest
        (before the soft reset): where it stopped, on the line it was drawing.
    on_send : callable, optional
        ``on_send(count)`` before lines are written to the port, the first line included:
        ``count`` of ``lines`` will have been written once they are. A plot session saves its
        state there (a SIGKILL leaves GRBL to run what it was written); a stop it then
        requests (its state could not be saved) is taken before they go.
    wake : bool
        Soft-reset GRBL and wait for its greeting first (:meth:`GrblPort.wake`); False when the
        caller has just checked and done so (a plot session reads where the machine stands
        after it).

    Raises
    ------
    PlotterError
        GRBL not idle after its reset (in alarm: named, with how to clear it), an
        ``error:N`` answer (the line and its number are named), an ``ALARM``, no progress or
        no answer in time, or the connection lost; after a stop that says what the stop did
        (the pen lifted, or why it could not be).
    KeyboardInterrupt
        Re-raised after the same stop.
    """
    for k, text in enumerate(lines):
        if len(text) + 1 > LINE_BUFFER_SIZE:
            raise ParameterError(
                f"G-code line {k + 1} is longer than GRBL's {LINE_BUFFER_SIZE}-byte line buffer"
            )
    pen_up = [p for p in (s.strip() for s in pen_up) if p]
    dwells = [_dwell_seconds(text) for text in lines]
    # the motion GRBL may still have planned when it answers the last line, twice over
    end_allowed = port.timeout + 2 * planned_seconds(lines)
    started = time.monotonic()
    if wake:
        check_not_running(port)
        port.wake()
    ready = port.status()
    if ready.state != "Idle":
        raise _not_ready(port, ready)
    pending: deque[int] = deque()  # the lines sent and not yet answered
    sent = acked = peak = buffered = 0
    held = False
    status: Status | None = None  # the latest report
    fresh: Status | None = None  # the latest report since the latest answer
    next_status = last_heard = last_progress = last_ack = time.monotonic()
    total = len(lines)

    def stop(reason: str) -> PlotterError:
        note = _stop_safely(port, pen_up, on_rest)
        return PlotterError(f"{reason}; {note} ({acked:,} of {total:,} lines done)")

    try:
        while acked < total or fresh is None or fresh.state != "Idle":
            ahead = fitting(lines, sent, buffered)  # the lines the character counting writes now
            if on_send is not None and ahead > sent:
                on_send(ahead)  # before they go, and before the requests (its stop first)
            if control is not None:
                for request in control.take():
                    if request == "pause" and not held:
                        port.write(HOLD)
                        held = control.paused = True
                    elif request == "resume" and held:
                        port.write(RESUME)
                        held = control.paused = False
                    elif request == "stop":
                        note = _stop_safely(port, pen_up, on_rest)
                        seconds = time.monotonic() - started
                        return StreamReport(total, acked, True, seconds, peak, note)
            while sent < ahead:
                port.write(lines[sent].encode("ascii") + b"\n")
                pending.append(sent)
                buffered += len(lines[sent]) + 1
                sent += 1
                peak = max(peak, buffered)
            now = time.monotonic()
            if now >= next_status:
                port.write(STATUS)
                next_status = now + status_interval
            if now - last_heard > port.timeout:
                raise stop(f"no answer from {port.where} within {port.timeout:g} s")
            if held:  # the operator's hold lasts as long as they like
                last_progress = last_ack = now
            elif acked < total:
                allowed = port.timeout + sum(dwells[k] for k in pending)
                if now - last_progress > allowed:
                    raise stop(
                        f"GRBL made no progress for {allowed:g} s with {len(pending)} lines "
                        f"unanswered (from line {acked + 1} of {total:,}, "
                        f"{lines[acked]!r}): it reports {_state_of(status)}"
                    )
            elif now - last_progress > port.timeout:
                raise stop(
                    "the plotter did not become idle after the last line: it reports "
                    f"{_state_of(status)} and has not moved for {port.timeout:g} s"
                )
            elif now - last_ack > end_allowed:
                raise stop(
                    f"the plotter did not become idle within {end_allowed:.0f} s of the last "
                    "line (twice the planned motion it could still have queued, plus the "
                    f"timeout): it reports {_state_of(status)}"
                )
            line = port.readline(min(status_interval, port.timeout))
            if line is None:
                continue
            last_heard = time.monotonic()
            if line == "ok" or line.startswith("error:"):
                if not pending:
                    port.messages.append(line)
                    continue
                buffered -= len(lines[pending.popleft()]) + 1
                acked += 1
                fresh, last_ack = None, last_heard
                last_progress = last_heard
                if line.startswith("error:"):
                    k = acked - 1
                    note = _stop_safely(port, pen_up, on_rest)
                    raise PlotterError(
                        f"GRBL refused line {k + 1} of {total}, {lines[k]!r}: {_describe(line)}; "
                        f"{note} ({k} lines done)"
                    )
            elif (report := Status.parse(line)) is not None:
                if status is None or (report.position, report.buffer) != (
                    status.position,
                    status.buffer,
                ):
                    last_progress = last_heard  # moving, or its planner draining
                status = fresh = report
                if status.state == "Alarm":
                    raise stop(f"GRBL is in alarm ({_alarm_text(port)})")
            elif line.startswith("ALARM"):
                port.messages.append(line)
                raise stop(f"GRBL raised {_alarm_text(port)} after {acked} of {total} lines")
            else:
                port.messages.append(line)
            if on_progress is not None:
                on_progress(acked, total, status)
    except KeyboardInterrupt:
        _stop_safely(port, pen_up, on_rest)
        raise
    return StreamReport(total, acked, False, time.monotonic() - started, peak)


def fitting(lines: Sequence[str], sent: int, buffered: int = 0) -> int:
    """How many of ``lines`` have been written once the character counting has written, after
    the first ``sent``, every line that fits in GRBL's receive buffer with the ``buffered``
    bytes of the lines not yet answered (one byte kept spare, as GRBL's own ``stream.py``).

    >>> fitting(["G21", "G90", "G1 X1"], 0), fitting(["G21", "G90", "G1 X1"], 1, 124)
    (3, 1)
    """
    while sent < len(lines) and buffered + len(lines[sent]) + 1 <= RX_BUFFER_SIZE - 1:
        buffered += len(lines[sent]) + 1
        sent += 1
    return sent


def _state_of(status: Status | None) -> str:
    """A status report's state in words: ``Door:1 (the safety door is open, ...)``."""
    if status is None:
        return "no status"
    name = status.state + ("" if status.substate is None else f":{status.substate}")
    meaning = STATES.get((status.state, status.substate)) or STATES.get((status.state, None))
    return f"{name} ({meaning})" if meaning else name


def _alarm_text(port: GrblPort, *, meaning: bool = True) -> str:
    """The latest alarm GRBL reported (``ALARM:1 (hard limit ...)``, or only ``ALARM:1``
    without ``meaning``), else its lock message."""
    for message in reversed(port.messages):
        if message.startswith("ALARM:"):
            code = message.partition(":")[2].strip()
            words = ALARMS.get(int(code)) if code.isdigit() and meaning else None
            return f"{message} ({words})" if words else message
    locks = [m for m in port.messages if m.startswith("[MSG:")]
    return f"it says {locks[-1]}" if locks else "no alarm code reported"


def _not_ready(port: GrblPort, status: Status) -> PlotterNotReady:
    """The refusal of a drawing that GRBL, just reset, cannot take (nothing is sent), its
    closing advice to plot again kept apart (:attr:`PlotterNotReady.again`)."""
    if status.state == "Alarm":
        again = ", and plot again"
        text = (
            f"GRBL is in alarm after its reset ({_alarm_text(port)}); nothing was sent: "
            "plot does not unlock it. Check the machine, then home it ($H) or unlock it ($X) "
            f"from a serial terminal on {port.where}"
        )
    else:
        again = " and plot again"
        advice = "close the safety door, " if status.state == "Door" else ""
        text = (
            f"GRBL reports {_state_of(status)} after its reset, not Idle; nothing was sent: "
            f"{advice}wait until it is idle"
        )
    return PlotterNotReady(text + again, again=again)


def _wait_at_rest(port: GrblPort) -> Status:
    """Status reports until the machine is at rest (``Hold:0``, ``Door:0``/``Door:1``,
    ``Idle``, ``Alarm``, ``Sleep``) or the port's timeout has passed: the last one."""
    deadline = time.monotonic() + port.timeout
    while True:
        report = port.status()
        if is_at_rest(report) or time.monotonic() >= deadline:
            return report
        time.sleep(0.05)


def is_at_rest(report: Status) -> bool:
    """The machine stands still: ``Idle``, ``Alarm``, ``Sleep``, a completed hold
    (``Hold:0``), or a safety door with the machine stopped (``Door:0``, ``Door:1``)."""
    return (
        report.state in ("Idle", "Alarm", "Sleep")
        or (report.state == "Hold" and report.substate == 0)
        or (report.state == "Door" and report.substate in (0, 1))
    )


def status_before_reset(port: GrblPort) -> Status | None:
    """GRBL's status report asked before anything else is sent to it (no reset): what it is
    doing as the port is opened, or None when it greets instead (an Arduino resets as its
    port opens: nothing runs then) or says nothing within the port's timeout."""
    return port.ask_status(greeting_ends=True)


def still_running(report: Status) -> str | None:
    """Why GRBL, as ``report`` says, still runs lines it took (in words), or None: it moves
    (``Run``, ``Jog``, ``Home``, a hold or a safety door still decelerating: a soft reset then
    loses the position and raises ``ALARM:3``), or it holds at rest (``Hold:0``, ``Door:0``,
    ``Door:1``) with moves left in its planner, which a cycle start (``~``) would run. A
    planner GRBL does not report (no ``Bf:``, ``$10`` without its buffer bit) counts as
    holding moves; one that reports ``PLANNER_BLOCKS - 1`` blocks free or more (GRBL 1.1 on an
    ATmega328p: 15, its empty planner) holds none.

    >>> still_running(Status("Run", None, (1.0, 2.0, 0.0)))
    'it reports Run (running)'
    >>> still_running(Status("Hold", 0, (1.0, 2.0, 0.0), (15, 128))) is None
    True
    >>> held = Status("Hold", 0, (1.0, 2.0, 0.0), (12, 128))  # 3 of 15 blocks taken
    >>> still_running(held).endswith("with 3 moves left in its planner")
    True
    """
    if report.state in ("Idle", "Alarm", "Sleep", "Check"):
        return None
    if report.state not in ("Hold", "Door") or not is_at_rest(report):
        return f"it reports {_state_of(report)}"
    if not report.buffer:
        return f"it reports {_state_of(report)} and not how many moves its planner holds"
    left = PLANNER_BLOCKS - 1 - report.buffer[0]
    if left <= 0:
        return None
    moves = f"{left} move{'s' if left != 1 else ''}"
    return f"it reports {_state_of(report)} with {moves} left in its planner"


def check_not_running(port: GrblPort, *, resume: bool = False) -> None:
    """Refuse a plot (``resume``: a resume) while GRBL still runs lines it took
    (:func:`still_running`: a plot cut off, another sender), before anything is sent to it,
    the soft reset that begins every plot included.

    Raises
    ------
    PlotterError
        In one line: nothing was sent, GRBL not reset (it would stop mid-move).
    """
    report = status_before_reset(port)
    why = None if report is None else still_running(report)
    if why is not None:
        before = " before the plot was cut off" if resume else ""
        raise PlotterNotReady(
            f"GRBL on {port.where} is still running lines it took{before} ({why}); nothing "
            "was sent and it was not reset, which would stop it mid-move: wait until it is "
            f"idle, or stop it (a feed hold, then a reset), then {'resume' if resume else 'plot'}"
        )


def _stop_safely(
    port: GrblPort, pen_up: Sequence[str], on_rest: Callable[[Status], None] | None = None
) -> str:
    """Feed hold, wait until at rest, soft reset, then lift the pen; what was done, in words.

    Only an alarm our own reset raised (``ALARM:3``: the hold had not brought the machine to
    rest in time, GRBL's ``mc_reset``) is unlocked, to lift the pen, and the result says so;
    an alarm GRBL was in already (a hard limit) stays, and the pen is left to the operator.
    GRBL takes no line in a safety door state, so none is sent then.
    """
    try:
        port.write(HOLD)
        before = _wait_at_rest(port)
        if on_rest is not None:
            on_rest(before)
        seen = len(port.messages)
        port.wake()
        after = port.status()
    except PlotterError as exc:
        return f"the plotter could not be stopped cleanly ({exc}): the pen may still be down"
    raised = [m for m in port.messages[seen:] if m.startswith("ALARM:")]
    unlocked = ""
    if after.state == "Alarm":
        if before.state == "Alarm" or not raised:
            return (
                "the plotter was stopped, but GRBL stays in alarm "
                f"({_alarm_text(port, meaning=False)}), which locks out G-code, so the pen was "
                "not lifted: lift the pen by hand, then home ($H) or unlock ($X) the machine "
                "from a serial terminal"
            )
        try:
            port.command("$X")
        except PlotterError as exc:
            alarm = _alarm_text(port)
            return f"the plotter was stopped; our reset raised {alarm} and $X failed ({exc})"
        unlocked = (
            f"; the machine was still moving, so our soft reset raised "
            f"{_alarm_text(port, meaning=False)} (its position is likely lost): unlocked it "
            "($X) to lift the pen; home the machine before the next plot"
        )
    elif after.state != "Idle":
        return (
            f"the plotter was stopped (soft reset), but GRBL reports {_state_of(after)} and "
            "takes no line, so the pen-up was not sent: lift the pen by hand if it is down"
        )
    try:
        for line in pen_up:
            port.command(line)
    except PlotterError as exc:
        return f"the plotter was stopped, but the pen-up failed ({exc}): lift the pen by hand"
    return "the plotter was stopped and the pen lifted" + unlocked


_WORD = re.compile(r"([A-Za-z])\s*([-+]?(?:\d+\.?\d*|\.\d+))")


def _dwell_seconds(line: str) -> float:
    """The seconds a ``G4 Pn`` line dwells (GRBL 1.1 reads P in seconds), else 0."""
    words = [(k.upper(), float(v)) for k, v in _WORD.findall(line)]
    if ("G", 4.0) not in words:
        return 0.0
    return max((v for k, v in words if k == "P"), default=0.0)


@dataclass(frozen=True)
class LineState:
    """GRBL's modal state after one G-code line, as :func:`trace_gcode` follows it."""

    mode: int  # the motion mode: 0, 1 (straight), 2, 3 (arcs)
    absolute: bool  # G90 (else G91)
    inches: bool  # G20 (else G21)
    feed: float | None  # the F word in force, in the file's units per minute
    #: mm, in the G-code's (work) coordinates; None for an axis no line has set yet
    position: tuple[float | None, float | None, float | None]
    moved: bool  # the line commands a motion to ``position``


def trace_gcode(lines: Sequence[str]) -> list[LineState]:
    """The modal state after each of ``lines`` (our dialect: G0-G3, G20/G21, G90/G91, F;
    ``G4``, ``G10``, ``G28``, ``G30`` and ``G92`` move nothing along their words).

    >>> [s.position[:2] for s in trace_gcode(["G21", "G0 X1", "G1 Y2 F600", "G91", "G1 X1"])]
    [(None, None), (1.0, None), (1.0, 2.0), (1.0, 2.0), (2.0, 2.0)]
    """
    position: list[float | None] = [None, None, None]
    mode, absolute, inches, feed = 0, True, False, None
    out: list[LineState] = []
    for line in lines:
        words = [(k.upper(), float(v)) for k, v in _WORD.findall(line)]
        codes = {v for k, v in words if k == "G"}
        for code in codes:
            if code in (0, 1, 2, 3):
                mode = int(code)
            absolute = {90.0: True, 91.0: False}.get(code, absolute)
            inches = {20.0: True, 21.0: False}.get(code, inches)
        feed = next((v for k, v in words if k == "F"), feed)
        scale = 25.4 if inches else 1.0
        axes = {k: v * scale for k, v in words if k in "XYZ"}
        moved = bool(axes) and not codes & {4.0, 10.0, 28.0, 30.0, 92.0}
        if moved:
            for i, key in enumerate("XYZ"):
                if key in axes:
                    before = position[i]
                    position[i] = axes[key] if absolute else (before or 0.0) + axes[key]
        out.append(
            LineState(mode, absolute, inches, feed, (position[0], position[1], position[2]), moved)
        )
    return out


def planned_seconds(lines: Sequence[str], blocks: int = PLANNER_BLOCKS) -> float:
    """An upper bound on the seconds of the last ``blocks`` motions of ``lines`` (what GRBL's
    planner may still hold when it answers the last line): each driven from rest to rest at
    GRBL's default acceleration and rapid rate (``SLOW_ACCELERATION``, ``SLOW_RAPID``: slower
    than any machine set up to draw), along its line, or a whole circle for an arc.

    >>> round(planned_seconds(["G21", "G1 X10 F600"]), 3)  # 10 mm at 10 mm/s
    2.0
    """
    before: tuple[float | None, ...] = (None, None, None)
    times: list[float] = []
    for line, state in zip(lines, trace_gcode(lines), strict=True):
        origin, before = before, state.position
        if not state.moved:
            continue  # no motion, or not one along its words
        length = math.dist([v or 0.0 for v in state.position], [v or 0.0 for v in origin])
        scale = 25.4 if state.inches else 1.0
        if state.mode in (2, 3):  # at most a whole circle of its radius
            offsets = [float(v) * scale for k, v in _WORD.findall(line) if k.upper() in "IJKR"]
            length = max(length, 2 * math.pi * math.hypot(*offsets)) if offsets else length
        feed = SLOW_RAPID if state.feed is None else state.feed * scale
        speed = (SLOW_RAPID if state.mode == 0 else min(feed, 1e9)) / 60.0  # mm/s
        times.append(_rest_to_rest(length, max(speed, 1e-3), SLOW_ACCELERATION))
    return sum(times[-blocks:]) if blocks > 0 else 0.0


def _rest_to_rest(length: float, speed: float, acceleration: float) -> float:
    """Seconds to drive ``length`` from rest to rest at ``speed`` and ``acceleration``."""
    if length >= speed**2 / acceleration:
        return length / speed + speed / acceleration  # trapezoid
    return 2 * math.sqrt(length / acceleration)  # triangle
