"""The UR controller's wire protocol: the two TCP interfaces :mod:`chitrakar.devices.send` uses.

As Universal Robots documents them:

* The **secondary client interface** (port 30002) takes a program as plain ASCII text ending in
  a newline. On connect the controller starts streaming binary packages (a 4-byte big-endian
  length that counts the 5-byte header, then a 1-byte type: usually a version message, type 20,
  then robot state, type 16, ten times a second). A client should read what the controller
  sends, or the script may be ignored, so :class:`Secondary` reads the first complete package
  (the greeting) before sending and keeps draining the stream until the program has ended. The
  stream is also a second opinion: its robot mode data says whether a program runs (so a
  program the dashboard misses, or one shorter than a poll, is still seen) and whether the arm
  is protectively or emergency stopped, and a runtime-exception message means the controller
  aborted the program. Its cartesian info is where the tool stands: the pose of the *active*
  TCP, then (CB3 3.1 and later, e-Series) that TCP's offset in the flange. The active TCP is
  the one a program set with ``set_tcp`` while it runs, but once it has ended (or was
  stopped) the controller may report the installation's default TCP instead, e.g. the
  flange itself; given the pen's TCP, :class:`Secondary` turns the pose reported into the
  pen tip's (:func:`pen_tip`) whenever the offset reported is another.
* The **dashboard server** (port 29999, :class:`Dashboard`), a line protocol: one greeting line
  on connect, then one answer line per command. ``programState`` (``PLAYING``, ``PAUSED`` or
  ``STOPPED`` and the program's name, ``<unnamed>`` for a script), ``safetystatus``
  (``safetymode`` on firmware without it) and ``stop``.

Every failure to connect, a timeout or an answer that is not the protocol's is a
:class:`~chitrakar.errors.RobotError` naming ``host:port``. Every wait is bounded by its timeout
(a name lookup too), and one given ``cancelled`` (connecting, a greeting, an answer) looks at it
every 50 ms and raises :class:`Cancelled` once it is true: a stop asked for while the
controller is slow to answer is not kept waiting for the timeout.
"""

from __future__ import annotations

import errno
import ipaddress
import math
import os
import select
import socket
import struct
import threading
import time
from collections.abc import Callable, Sequence
from types import TracebackType
from typing import Any

import numpy as np

from ..errors import ParameterError, RobotError
from ..machine.reach import pose_to_matrix

SECONDARY_PORT = 30002
DASHBOARD_PORT = 29999
#: Secondary-interface package types (the byte after the length).
ROBOT_STATE = 16
ROBOT_MESSAGE = 20
#: Robot-message subtype of a runtime exception (the controller aborted the program).
RUNTIME_EXCEPTION = 10
#: Robot-state sub-package with the program-running and stop flags.
ROBOT_MODE_DATA = 0
#: Robot-state sub-package with the tool pose (x, y, z, rx, ry, rz; the active TCP, base frame),
#: then the active TCP's offset in the flange (x, y, z, rx, ry, rz; CB3 3.1+ and e-Series).
CARTESIAN_INFO = 4
#: A TCP offset reported this close (m, rad) to the pen's, coordinate by coordinate, is the
#: pen's: the programs write their ``set_tcp`` to 6 decimals, and the checker allows 1e-6.
SAME_TCP = 1e-6
#: Safety states in which a program runs on; REDUCED only means tighter speed limits.
SAFE_STATES = frozenset({"NORMAL", "REDUCED"})
#: programState answers meaning a program is under way (a paused one has not ended).
ACTIVE_STATES = frozenset({"PLAYING", "PAUSED"})
#: Every programState answer we understand; anything else is an error.
PROGRAM_STATES = ACTIVE_STATES | {"STOPPED"}

#: One ``getaddrinfo`` result: family, socket type, protocol, canonical name, address.
_AddressInfo = tuple[socket.AddressFamily, socket.SocketKind, int, str, Any]
_SLICE = 0.05  # s; a wait that can be cancelled looks at ``cancelled`` this often
_MAX_PACKAGE = 1 << 20  # real packages are a few kB; more means this is not a UR controller
_MAX_LINE = 1 << 16
_MIN_STEP_S = 0.001  # s; what a step past its connection's deadline still gets
# Robot mode data, from the start of its sub-package: size (4), type (1), timestamp (8), then
# one byte each: real robot connected, enabled, power on, emergency stopped, protective
# stopped, program running, program paused (the same offsets on CB2 1.8, CB3 and e-Series).
_EMERGENCY, _PROTECTIVE, _RUNNING, _PAUSED = 16, 17, 18, 19


def _inverse(matrix: np.ndarray) -> np.ndarray:
    # a rigid transform's inverse: the rotation transposed, the translation turned back
    out = np.eye(4)
    out[:3, :3] = matrix[:3, :3].T
    out[:3, 3] = -matrix[:3, :3].T @ matrix[:3, 3]
    return out


def pen_tip(
    pose: Sequence[float], active_tcp: Sequence[float], pen_tcp: Sequence[float]
) -> tuple[float, float, float]:
    """Where the pen tip is (m, base frame) when the controller reports the tool ``pose`` of
    the active TCP ``active_tcp`` and the pen's TCP is ``pen_tcp`` (UR poses and TCP offsets,
    ``[x, y, z, rx, ry, rz]``, rotation vectors): the flange is ``pose`` composed with the
    inverse of ``active_tcp``, the pen tip that flange composed with ``pen_tcp``."""
    flange = pose_to_matrix(np.asarray(pose, float)) @ _inverse(
        pose_to_matrix(np.asarray(active_tcp, float))
    )
    x, y, z = (flange @ pose_to_matrix(np.asarray(pen_tcp, float)))[:3, 3]
    return float(x), float(y), float(z)


class Cancelled(Exception):
    """A wait was cut short: its ``cancelled()`` became true (a stop was asked for)."""


def _slice(remaining: float, cancelled: Callable[[], bool] | None) -> float:
    """How long to wait now: all of ``remaining``, or a slice of it after looking at
    ``cancelled`` (raising Cancelled if it is true)."""
    if cancelled is None:
        return remaining
    if cancelled():
        raise Cancelled
    return min(remaining, _SLICE)


def check_port(port: object, name: str = "port") -> int:
    """``port`` if it is a TCP port number (1..65535), else a ParameterError naming ``name``.

    A larger number would silently wrap around (70000 connects to 4464); 0 is no port.
    """
    if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
        raise ParameterError(f"{name} must be a port number from 1 to 65535, got {port!r}")
    return port


def dashboard_query(
    host: str, command: str, *, port: int = DASHBOARD_PORT, timeout: float = 5.0
) -> str:
    """Send one ``command`` to the dashboard server and return its answer line, stripped.

    Examples
    --------
    With a controller at 192.168.0.10 (so not run as a test):

    >>> dashboard_query("192.168.0.10", "robotmode")  # doctest: +SKIP
    'Robotmode: RUNNING'

    The arguments are checked before anything is sent:

    >>> dashboard_query("192.168.0.10", "robotmode", port=70000)
    Traceback (most recent call last):
    ...
    chitrakar.errors.ParameterError: port must be a port number from 1 to 65535, got 70000
    """
    check_seconds(timeout=timeout)
    check_port(port, "port")
    with Dashboard(host, port, timeout) as dashboard:
        return dashboard.query(command)


def check_seconds(**durations: float) -> None:
    # a zero timeout would make the sockets non-blocking, an infinite one could hang forever
    for name, value in durations.items():
        if not (math.isfinite(value) and value > 0):
            raise ParameterError(f"{name} must be a positive number of seconds, got {value}")


def resolve(host: str, timeout: float, cancelled: Callable[[], bool] | None = None) -> str:
    """The IP address ``host`` names (the first the resolver gives), looked up as a connect
    looks it up: at once for an address, else waited for at most ``timeout`` seconds
    (Cancelled once ``cancelled()``); a RobotError if it cannot be resolved."""
    found = _addresses(host, 0, timeout, time.monotonic() + timeout, cancelled)
    if not found:
        raise RobotError(f"cannot resolve the robot's address {host!r}: no address")
    return str(found[0][4][0])


def _addresses(
    host: str, port: int, timeout: float, deadline: float, cancelled: Callable[[], bool] | None
) -> Sequence[_AddressInfo]:
    """``getaddrinfo`` of ``host``: at once for an IP address; a name is looked up in a thread,
    waited for until ``deadline`` (the system resolver's own retries can take many seconds);
    a RobotError saying why it cannot be resolved."""
    try:
        ipaddress.ip_address(host)
    except ValueError:
        pass  # a name
    else:
        try:
            return socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
        except socket.gaierror as exc:
            raise RobotError(
                f"cannot resolve the robot's address {host!r}: {exc.strerror}"
            ) from exc
    found: list[_AddressInfo] = []
    failed: list[BaseException] = []
    done = threading.Event()

    def look_up() -> None:
        try:
            found.extend(socket.getaddrinfo(host, port, type=socket.SOCK_STREAM))
        except (OSError, UnicodeError, ValueError) as exc:
            failed.append(exc)
        finally:
            done.set()

    threading.Thread(target=look_up, name="chitrakar-resolve", daemon=True).start()
    while not done.is_set():
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise RobotError(
                f"cannot resolve the robot's address {host!r} within {timeout:g} s: check the "
                "name and the network, or give its IP address"
            )
        done.wait(_slice(remaining, cancelled))
    if failed:
        why = getattr(failed[0], "strerror", None) or failed[0]
        raise RobotError(f"cannot resolve the robot's address {host!r}: {why}") from failed[0]
    return found


def _connect_one(
    sock: socket.socket,
    address: Any,
    deadline: float,
    cancelled: Callable[[], bool] | None,
) -> None:
    """Connect ``sock`` to ``address`` by ``deadline`` (TimeoutError), else an OSError."""
    sock.setblocking(False)
    code = sock.connect_ex(address)
    if code not in (0, errno.EINPROGRESS, errno.EAGAIN, errno.EWOULDBLOCK, errno.EINTR):
        raise OSError(code, os.strerror(code))
    poller = select.poll()
    poller.register(sock, select.POLLOUT)
    while code != 0:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise TimeoutError(errno.ETIMEDOUT, "timed out")
        if poller.poll(math.ceil(_slice(remaining, cancelled) * 1000)):
            code = sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
            if code:
                raise OSError(code, os.strerror(code))  # the subclass of its errno
            return


def _connect(
    host: str,
    port: int,
    timeout: float,
    what: str,
    cancelled: Callable[[], bool] | None = None,
) -> socket.socket:
    where = f"{host}:{port}"
    deadline = time.monotonic() + timeout
    addresses = _addresses(host, port, timeout, deadline, cancelled)
    failure: OSError = TimeoutError(errno.ETIMEDOUT, "timed out")
    for family, kind, proto, _, address in addresses:
        sock = socket.socket(family, kind, proto)
        try:
            _connect_one(sock, address, deadline, cancelled)
        except OSError as exc:
            sock.close()
            failure = exc
            if isinstance(exc, TimeoutError):
                break  # the time is up for the other addresses too
            continue
        except BaseException:
            sock.close()
            raise
        sock.settimeout(timeout)
        return sock
    if isinstance(failure, ConnectionRefusedError):
        raise RobotError(
            f"{where} refused the connection to the {what}: is the controller on, and is this "
            "its address and port?"
        ) from failure
    if isinstance(failure, TimeoutError):
        raise RobotError(
            f"no answer from {where} ({what}) within {timeout:g} s: check the address and the "
            "network"
        ) from failure
    raise RobotError(f"cannot reach {where} ({what}): {failure.strerror or failure}") from failure


def _recv_until(
    sock: socket.socket,
    buf: bytearray,
    complete: Callable[[], bool],
    timeout: float,
    chunk_size: int,
    *,
    timed_out: Callable[[], RobotError],
    closed: Callable[[], RobotError],
    lost: Callable[[OSError], RobotError],
    cancelled: Callable[[], bool] | None = None,
) -> None:
    """Receive into ``buf`` until ``complete()`` (which may raise on bad data), within
    ``timeout`` seconds in all (Cancelled once ``cancelled()``); the three callables make the
    error for each way it fails."""
    deadline = time.monotonic() + timeout
    while not complete():
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise timed_out()
        sock.settimeout(_slice(remaining, cancelled))
        try:
            chunk = sock.recv(chunk_size)
        except TimeoutError:
            continue
        except OSError as exc:
            raise lost(exc) from exc
        if not chunk:
            raise closed()
        buf += chunk


class _Connection:
    """A connection to one of the controller's servers, and the bytes it sent not yet used.

    Each step (the connect, a send, a line awaited) may take ``timeout`` seconds; with a
    ``deadline`` (a :func:`time.monotonic` time) no step goes on past it, so all of them
    together end by then.
    """

    def __init__(
        self,
        host: str,
        port: int,
        timeout: float,
        what: str,
        cancelled: Callable[[], bool] | None,
        deadline: float | None = None,
    ) -> None:
        self.where = f"{host}:{port}"
        self._timeout = timeout
        self._deadline = deadline
        self._cancelled = cancelled
        self._buf = bytearray()
        self._sock = _connect(host, port, self._step_timeout(), what, cancelled)

    def _step_timeout(self) -> float:
        """Seconds the next step may take: ``timeout``, or less to end by the deadline."""
        if self._deadline is None:
            return self._timeout
        # a floor, not 0: a socket timeout of 0 is non-blocking, not "no time"
        return max(_MIN_STEP_S, min(self._timeout, self._deadline - time.monotonic()))

    def close(self) -> None:
        self._sock.close()


class Dashboard(_Connection):
    """A connection to the dashboard server: greeting read, then one answer line per command.

    With ``cancelled``, connecting and waiting for a line raise :class:`Cancelled` once it is
    true (the connection is then of no further use: an answer may be on its way). With
    ``deadline``, the connect, the greeting and every answer together end by then.
    """

    def __init__(
        self,
        host: str,
        port: int,
        timeout: float,
        *,
        cancelled: Callable[[], bool] | None = None,
        deadline: float | None = None,
    ) -> None:
        super().__init__(host, port, timeout, "dashboard server", cancelled, deadline)
        try:
            self.greeting = self._readline()
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> Dashboard:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def query(self, command: str) -> str:
        if "\n" in command:
            raise ParameterError(f"a dashboard command is one line, got {command!r}")
        timeout = self._step_timeout()
        self._sock.settimeout(timeout)
        try:
            self._sock.sendall(command.encode("ascii") + b"\n")
        except TimeoutError as exc:
            raise RobotError(
                f"could not send {command!r} to the dashboard server at {self.where} within "
                f"{timeout:.3g} s"
            ) from exc
        except OSError as exc:
            raise RobotError(
                f"lost the connection to the dashboard server at {self.where}: "
                f"{exc.strerror or exc}"
            ) from exc
        return self._readline(command)

    def _readline(self, command: str | None = None) -> str:
        asked = "greeting" if command is None else f"answer to {command!r}"
        timeout = self._step_timeout()

        def complete() -> bool:
            if b"\n" in self._buf:
                return True
            if len(self._buf) > _MAX_LINE:
                raise RobotError(
                    f"{self.where} sent a line of more than {_MAX_LINE} bytes: is this the "
                    "dashboard server port?"
                )
            return False

        _recv_until(
            self._sock,
            self._buf,
            complete,
            timeout,
            4096,
            timed_out=lambda: RobotError(
                f"no {asked} from the dashboard server at {self.where} within {timeout:.3g} s"
            ),
            closed=lambda: RobotError(
                f"the dashboard server at {self.where} closed the connection instead of "
                f"sending its {asked}"
            ),
            lost=lambda exc: RobotError(
                f"lost the connection to the dashboard server at {self.where}: "
                f"{exc.strerror or exc}"
            ),
            cancelled=self._cancelled,
        )
        line, _, rest = bytes(self._buf).partition(b"\n")
        self._buf = bytearray(rest)
        return line.decode("ascii", errors="replace").strip()


class Secondary(_Connection):
    """One connection to the secondary interface: the greeting, one program, then the stream.

    ``running`` is the program flag of the latest robot mode data (None before any arrives),
    ``seen_running`` whether any since the program was sent said running, ``safety`` names a
    protective or emergency stop the stream reports (as of ``mode_at``, the monotonic time of
    the latest robot mode data), ``exception`` a runtime exception. With ``cancelled``,
    connecting and waiting for the greeting raise :class:`Cancelled` once it is true.

    ``pose`` is the tool pose of the latest cartesian info (the active TCP's) and
    ``tcp_offset`` the active TCP it reports (None from a controller that reports none);
    ``tcp`` is the tool position: given ``pen_tcp`` (the pen's TCP offset, as the programs
    set it) and a ``tcp_offset`` that is another, the pen tip's (:func:`pen_tip`), else the
    position reported as it is.
    """

    def __init__(
        self,
        host: str,
        port: int,
        timeout: float,
        *,
        cancelled: Callable[[], bool] | None = None,
        pen_tcp: Sequence[float] | None = None,
    ) -> None:
        super().__init__(host, port, timeout, "secondary interface", cancelled)
        self._open = True
        self._parsing = True
        self.running: bool | None = None
        self.seen_running = False
        self.mode_seen = False  # any robot mode data at all (the stream's safety flags)
        self.mode_at = -math.inf
        self.safety: str | None = None
        self.exception: str | None = None
        self.tcp: tuple[float, float, float] | None = None  # the latest tool position
        self.pose: tuple[float, ...] | None = None
        self.tcp_offset: tuple[float, ...] | None = None
        self._pen_tcp = None if pen_tcp is None else tuple(float(v) for v in pen_tcp)
        try:
            self._read_greeting()
        except BaseException:
            self.close()
            raise

    def _read_greeting(self) -> None:
        def complete() -> bool:
            if len(self._buf) < 5:
                return False
            (size,) = struct.unpack_from(">i", self._buf)
            if not 5 <= size <= _MAX_PACKAGE:
                raise RobotError(
                    f"{self.where} does not speak the UR secondary-interface protocol (its "
                    f"first package claims {size} bytes): check the port"
                )
            return len(self._buf) >= size

        _recv_until(
            self._sock,
            self._buf,
            complete,
            self._timeout,
            65536,
            timed_out=lambda: RobotError(
                f"the secondary interface at {self.where} sent no greeting within "
                f"{self._timeout:g} s; the program was not sent"
            ),
            closed=lambda: RobotError(
                f"{self.where} closed the connection before its greeting; the program was not sent"
            ),
            lost=lambda exc: RobotError(
                f"lost the connection to {self.where} before its greeting: {exc.strerror or exc}"
            ),
            cancelled=self._cancelled,
        )
        self._parse()

    def send(self, data: bytes) -> None:
        # take in what has already arrived, so the flags below describe this program only
        self.pump(0.0)
        self.running, self.seen_running, self.exception = None, False, None
        self._sock.settimeout(self._timeout)
        try:
            self._sock.sendall(data)
        except TimeoutError as exc:
            raise RobotError(
                f"could not send the program to {self.where} within {self._timeout:g} s"
            ) from exc
        except OSError as exc:
            raise RobotError(
                f"lost the connection to {self.where} while sending the program: "
                f"{exc.strerror or exc}"
            ) from exc

    @property
    def closed(self) -> bool:
        """True once the controller has closed (or dropped) this connection."""
        return not self._open

    def pump(self, wait: float) -> None:
        """Wait up to ``wait`` seconds for data from the controller; take in all that came."""
        deadline = time.monotonic() + wait
        while True:
            remaining = max(0.0, deadline - time.monotonic())
            if not self._open:
                time.sleep(remaining)
                return
            try:
                readable, _, _ = select.select([self._sock], [], [], remaining)
                chunk = self._sock.recv(65536) if readable else None
            except OSError:
                chunk = b""
            if chunk is None:
                return
            if not chunk:
                # the controller closed the stream; the dashboard still tells us the state
                self._open, self.running = False, None
                continue
            if self._parsing:
                self._buf += chunk
                self._parse()
            if time.monotonic() >= deadline:
                return

    def _parse(self) -> None:
        while self._parsing and len(self._buf) >= 5:
            size, kind = struct.unpack_from(">iB", self._buf)
            if not 5 <= size <= _MAX_PACKAGE:
                # lost the framing (should not happen): stop trusting the stream's opinion
                self._parsing, self.running = False, None
                self._buf.clear()
                return
            if len(self._buf) < size:
                return
            body = bytes(self._buf[5:size])
            del self._buf[:size]
            if kind == ROBOT_STATE:
                self._robot_state(body)
            elif kind == ROBOT_MESSAGE:
                self._robot_message(body)

    def _robot_state(self, body: bytes) -> None:
        offset = 0
        while offset + 5 <= len(body):
            size, kind = struct.unpack_from(">IB", body, offset)
            if size < 5 or offset + size > len(body):
                return
            if kind == CARTESIAN_INFO and size >= 5 + 24:
                self._cartesian(body, offset, min((size - 5) // 8, 12))
            if kind == ROBOT_MODE_DATA and size > _PAUSED:
                sub = body[offset : offset + size]
                self.mode_seen, self.mode_at = True, time.monotonic()
                self.running = bool(sub[_RUNNING] or sub[_PAUSED])
                self.seen_running = self.seen_running or self.running
                self.safety = (
                    "emergency stop"
                    if sub[_EMERGENCY]
                    else "protective stop"
                    if sub[_PROTECTIVE]
                    else None
                )
            offset += size

    def _cartesian(self, body: bytes, offset: int, count: int) -> None:
        values = struct.unpack_from(f">{count}d", body, offset + 5)
        self.pose = values[:6] if count >= 6 else None
        self.tcp_offset = values[6:12] if count == 12 else None
        pen, active = self._pen_tcp, self.tcp_offset
        if (
            self.pose is not None
            and pen is not None
            and active is not None
            and max(abs(a - b) for a, b in zip(active, pen, strict=True)) > SAME_TCP
        ):
            self.tcp = pen_tip(self.pose, active, pen)
        else:
            self.tcp = (values[0], values[1], values[2])

    def _robot_message(self, body: bytes) -> None:
        # timestamp (8), source (1), message type (1); a runtime exception then has the line
        # and column (4 + 4) and the text
        if len(body) >= 18 and body[9] == RUNTIME_EXCEPTION:
            line, column = struct.unpack_from(">ii", body, 10)
            text = body[18:].decode("utf-8", errors="replace").strip()
            self.exception = f"line {line}, column {column}: {text}"


def parse_program_state(answer: str, host: str, port: int) -> str:
    """The state word of a ``programState`` answer; an answer we do not know is an error."""
    state = answer.split(" ", 1)[0].upper()
    if state not in PROGRAM_STATES:
        raise RobotError(
            f"unrecognised answer {answer!r} to 'programState' from the dashboard server at "
            f"{host}:{port}: cannot tell whether a program runs"
        )
    return state


def describe_safety(status: str) -> str:
    if status == "PROTECTIVE_STOP":
        return "protective stop"
    if "EMERGENCY" in status:
        return "emergency stop"
    if "SAFEGUARD" in status:
        return "safeguard stop"
    return f"safety status {status}"
