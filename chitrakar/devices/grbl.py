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
  overflows. An ``error:N`` answer, a stop request or Ctrl-C stops the drawing the same way:
  feed hold, wait until the machine has stopped, soft reset (the position is kept, since it
  is not moving), then the pen-up command. The pen is never left down by a stop we make.

Every wait is bounded by a timeout; nothing is resumed automatically.
"""

from __future__ import annotations

import re
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from ..errors import DeviceError, ParameterError
from ..machine.plotter import gcode_lines as gcode_lines  # what plot accepts: the dialect we write
from .control import Requests

#: GRBL's serial receive buffer (bytes); its own streaming example keeps one byte spare.
RX_BUFFER_SIZE = 128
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
_STATUS = re.compile(r"^<([A-Za-z]+)(?::(\d+))?(?:\|(.*))?>$")
_GREETING = re.compile(r"^Grbl \S+")


class PlotterError(DeviceError):
    """The plotter could not be reached, refused a line, or stopped with an alarm (a device
    failure: exit status 3)."""


@dataclass(frozen=True)
class Status:
    """One status report: ``state`` (Idle, Run, Hold, Alarm, ...), its sub-state (``Hold:0``
    is a completed hold, ``Hold:1`` still decelerating) and the machine position (mm)."""

    state: str
    substate: int | None
    position: tuple[float, ...]

    @classmethod
    def parse(cls, line: str) -> Status | None:
        match = _STATUS.match(line.strip())
        if not match:
            return None
        position: tuple[float, ...] = ()
        for field in (match.group(3) or "").split("|"):
            key, _, value = field.partition(":")
            if key in ("MPos", "WPos"):
                try:
                    position = tuple(float(v) for v in value.split(","))
                except ValueError:
                    position = ()
        sub = match.group(2)
        return cls(match.group(1), int(sub) if sub is not None else None, position)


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
                self._serial: Any = serial.Serial(port, baudrate=baudrate, timeout=0.05)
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
        self.write(STATUS)
        deadline = time.monotonic() + self.timeout
        while (left := deadline - time.monotonic()) > 0:
            line = self.readline(left)
            if line is None:
                break
            report = Status.parse(line)
            if report is not None:
                return report
            self.messages.append(line)
        raise PlotterError(f"no status report from {self.where} within {self.timeout:g} s")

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
    stopped: bool  # stopped by a request (the pen lifted)
    seconds: float
    peak_buffer: int  # most bytes ever waiting in GRBL's receive buffer


def stream_gcode(
    port: GrblPort,
    lines: Sequence[str],
    *,
    pen_up: Iterable[str] = ("M3 S0",),
    control: PlotControl | None = None,
    on_progress: Callable[[int, int, Status | None], None] | None = None,
    status_interval: float = 0.5,
    finish_timeout: float = 3600.0,
) -> StreamReport:
    """Stream ``lines`` to GRBL with character counting, until the machine is idle again.

    Parameters
    ----------
    port : GrblPort
        The connection; :meth:`GrblPort.wake` is called first (soft reset and greeting).
    lines : sequence of str
        G-code lines without comments (:func:`gcode_lines`), each shorter than the buffer.
    pen_up : iterable of str
        What lifts the pen (the profile's ``line_end``), sent after any stop we make.
    control : PlotControl, optional
        ``pause()`` sends a feed hold ``!``, ``resume()`` a cycle start ``~``, ``stop()``
        stops as described in the module docstring.
    on_progress : callable, optional
        ``on_progress(acknowledged, total, status)`` after each answer and status report.
    status_interval : float
        Seconds between ``?`` status queries.
    finish_timeout : float
        Seconds allowed, after the last ``ok``, for the motion to end (state ``Idle``).

    Raises
    ------
    PlotterError
        An ``error:N`` answer (the line and its number are named; the drawing is stopped and
        the pen lifted first), an ``ALARM``, no answer within the port's timeout, or the
        connection lost.
    KeyboardInterrupt
        Re-raised after the same stop.
    """
    for k, text in enumerate(lines):
        if len(text) + 1 >= RX_BUFFER_SIZE:
            raise ParameterError(f"G-code line {k + 1} is longer than GRBL's receive buffer")
    pen_up = [p for p in (s.strip() for s in pen_up) if p]
    started = time.monotonic()
    port.wake()
    pending: deque[int] = deque()  # lengths of the lines sent and not yet answered
    sent = acked = peak = 0
    held = False
    status: Status | None = None  # the latest report
    fresh: Status | None = None  # the latest report since the latest answer
    next_status = last_heard = last_ack = time.monotonic()
    total = len(lines)
    try:
        while acked < total or fresh is None or fresh.state != "Idle":
            if control is not None:
                for request in control.take():
                    if request == "pause" and not held:
                        port.write(HOLD)
                        held = control.paused = True
                    elif request == "resume" and held:
                        port.write(RESUME)
                        held = control.paused = False
                    elif request == "stop":
                        _stop_safely(port, pen_up)
                        return StreamReport(total, acked, True, time.monotonic() - started, peak)
            while sent < total and sum(pending) + len(lines[sent]) + 1 <= RX_BUFFER_SIZE - 1:
                port.write(lines[sent].encode("ascii") + b"\n")
                pending.append(len(lines[sent]) + 1)
                sent += 1
                peak = max(peak, sum(pending))
            now = time.monotonic()
            if now >= next_status:
                port.write(STATUS)
                next_status = now + status_interval
            if now - last_heard > port.timeout:
                raise PlotterError(f"no answer from {port.where} within {port.timeout:g} s")
            if acked == total and now - last_ack > finish_timeout:
                raise PlotterError(
                    f"the plotter did not become idle within {finish_timeout:g} s of the last line"
                )
            line = port.readline(min(status_interval, port.timeout))
            if line is None:
                continue
            last_heard = time.monotonic()
            if line == "ok" or line.startswith("error:"):
                if not pending:
                    port.messages.append(line)
                    continue
                pending.popleft()
                acked += 1
                fresh, last_ack = None, last_heard
                if line.startswith("error:"):
                    k = acked - 1
                    _stop_safely(port, pen_up)
                    raise PlotterError(
                        f"GRBL refused line {k + 1} of {total}, {lines[k]!r}: {_describe(line)}; "
                        f"stopped and lifted the pen ({k} lines done)"
                    )
            elif (report := Status.parse(line)) is not None:
                status = fresh = report
                if status.state == "Alarm":
                    _stop_safely(port, pen_up)
                    raise PlotterError(f"GRBL is in alarm ({'; '.join(port.messages[-2:])})")
            elif line.startswith("ALARM"):
                port.messages.append(line)
                _stop_safely(port, pen_up)
                raise PlotterError(f"GRBL raised {line} after {acked} of {total} lines")
            else:
                port.messages.append(line)
            if on_progress is not None:
                on_progress(acked, total, status)
    except KeyboardInterrupt:
        _stop_safely(port, pen_up)
        raise
    return StreamReport(total, acked, False, time.monotonic() - started, peak)


def _stop_safely(port: GrblPort, pen_up: Sequence[str]) -> None:
    """Feed hold, wait until stopped (``Hold:0``) or idle, soft reset, unlock if the reset
    raised an alarm, then lift the pen."""
    port.write(HOLD)
    deadline = time.monotonic() + port.timeout
    while time.monotonic() < deadline:
        report = port.status()
        if (report.state == "Hold" and report.substate == 0) or report.state in ("Idle", "Alarm"):
            break
        time.sleep(0.05)
    port.wake()
    if port.status().state == "Alarm":
        port.command("$X")  # our own reset raised it: the position was held, unlock to lift
    for line in pen_up:
        port.command(line)
