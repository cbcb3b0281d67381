"""Stage 9: sending URScript programs to a UR controller and watching each run to its end.

The controller is spoken to over its secondary client interface (the program goes there, and
its stream of robot state is read) and its dashboard server (program state, safety status,
``stop``): the wire protocol is :mod:`chitrakar.devices.ur`; this module is the policy.

Programs run strictly one after another, each sent only when the previous one has ended (a
program sent while another runs replaces it: on an arm, a pen-down program abandoned where it
stands). So a send holds the controller's lock (:func:`controller_lock`) from before its first
question to the controller until it returns: a second sender on this machine is refused at once,
told who drives the robot. Senders elsewhere are not seen by that lock; before each program the
dashboard (and the secondary stream) must say that nothing runs, so a program another sender has
started is never sent over: the send ends with an error and leaves that program alone (it is not
ours to stop). Before each program the robot's safety state must also be known (the dashboard's
``safetystatus`` or ``safetymode``, or else the stream's robot mode data) and normal.

A safety stop ends the run with a :class:`~chitrakar.errors.RobotError` and leaves the robot as
it is: nothing is ever resumed, unpaused or sent again automatically. An answer we cannot read
(a safety status or program state we do not know, a stream that has stopped) counts as unsafe.
Any other failure once a program was sent (a lost connection, a timeout) sends ``stop`` on a
fresh dashboard connection, retried for ``SendOptions.stop_timeout`` seconds, and the error
says whether the robot was stopped or may still be moving. Every wait is bounded, and a stop
asked for (``stop_event``) ends any of them within 50 ms, connecting included.
"""

from __future__ import annotations

import ipaddress
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from ..errors import ParameterError, RobotError
from .lock import Held, LockError, LockHeld, acquire
from .ur import (
    ACTIVE_STATES,
    DASHBOARD_PORT,
    SAFE_STATES,
    SECONDARY_PORT,
    Cancelled,
    Dashboard,
    Secondary,
    check_port,
    check_seconds,
    describe_safety,
    parse_program_state,
    resolve,
)

_SLICE = 0.05  # s; waits are cut into slices so stop_event and Ctrl-C are noticed promptly
_STOP_RETRY = 0.25  # s between attempts to reconnect and stop
MAY_BE_MOVING = (
    "THE ARM MAY STILL BE MOVING: stop it on the teach pendant (or with its emergency stop)"
)


@dataclass(frozen=True)
class SendOptions:
    """How a controller is reached and watched: its ports, and the bounds of every wait.

    Attributes
    ----------
    port, dashboard_port : int
        Secondary client interface and dashboard server ports.
    timeout : float
        Seconds allowed for every name lookup, connect, greeting, send and dashboard answer.
    poll_interval : float
        Seconds between polls of the program and safety state.
    start_timeout : float
        Seconds a sent program may take to start running.
    stop_timeout : float
        Seconds to keep trying to reconnect to the dashboard server and stop the robot, when
        a run ends early (stop requested, Ctrl-C, a lost connection...).
    """

    port: int = SECONDARY_PORT
    dashboard_port: int = DASHBOARD_PORT
    timeout: float = 5.0
    poll_interval: float = 0.2
    start_timeout: float = 10.0
    stop_timeout: float = 10.0

    def check(self) -> None:
        """Raise ParameterError for a wait that is not a positive number or a port outside
        1..65535."""
        check_seconds(
            timeout=self.timeout,
            poll_interval=self.poll_interval,
            start_timeout=self.start_timeout,
            stop_timeout=self.stop_timeout,
        )
        check_port(self.port, "port")
        check_port(self.dashboard_port, "dashboard_port")


def controller_lock(
    host: str,
    dashboard_port: int = DASHBOARD_PORT,
    *,
    timeout: float = 5.0,
    cancelled: Callable[[], bool] | None = None,
) -> Held:
    """Take the lock :func:`send_programs` holds on the controller at ``host`` for a whole send.

    One lock per dashboard server (a controller has one; programs can reach it over several
    ports), named by its address (:func:`host_address`): ``localhost`` and ``127.0.0.1`` are
    one robot, ``::0001`` and ``::1`` another, and a name is one robot with the address it
    resolves to (looked up as a connect looks it up, within ``timeout`` seconds, Cancelled
    once ``cancelled()``). Each pair was two locks, and two senders could drive one robot. The
    thread holding it may send under it (a session holding it across its sends); any other
    sender on this machine is refused until it is released
    (:class:`~chitrakar.devices.lock.Held`), or its process ends.

    Raises
    ------
    LockHeld
        Another process or thread drives that robot (the message says who, since when).
    LockError
        The lock folder is not a private one of this user's.
    RobotError
        ``host`` is a name that cannot be resolved (in time).
    """
    address = host_address(host)
    if not _is_address(address):
        address = host_address(resolve(host.strip(), timeout, cancelled))
    return acquire(f"ur-{address}-{dashboard_port}", f"the robot at {host}:{dashboard_port}")


def host_address(host: str) -> str:
    """The address ``host`` is written as, in its one normal form: an IP address as
    :mod:`ipaddress` writes it, ``localhost`` as the loopback address; any other name
    lower-cased as written (:func:`controller_lock` resolves it).

    >>> host_address("127.0.0.1"), host_address(" LocalHost"), host_address("::0001")
    ('127.0.0.1', '127.0.0.1', '::1')
    >>> host_address("UR5.lab")
    'ur5.lab'
    """
    name = host.strip().lower()
    if name in ("localhost", "localhost."):
        return "127.0.0.1"
    return str(ipaddress.ip_address(name)) if _is_address(name) else name


def _is_address(name: str) -> bool:
    try:
        ipaddress.ip_address(name)
    except ValueError:
        return False
    return True


@dataclass(frozen=True)
class SendReport:
    """What :func:`send_programs` did."""

    programs: int  # programs sent
    completed: int  # programs that ran to the end
    stopped: bool  # True if we stopped it (stop_event)
    seconds: float  # wall time


def send_programs(
    programs: Sequence[str],
    host: str,
    options: SendOptions | None = None,
    *,
    expected_seconds: Sequence[float] | None = None,
    on_progress: Callable[[int, int, float, float], None] | None = None,
    stop_event: threading.Event | None = None,
    on_pose: Callable[[int, tuple[float, float, float]], None] | None = None,
    program_numbers: tuple[int, int] | None = None,
    on_send: Callable[[int], None] | None = None,
    pen_tcp: Sequence[float] | None = None,
) -> SendReport:
    """Run ``programs`` on the controller at ``host``, one after another, each to its end.

    The controller's lock (:func:`controller_lock`) is held throughout. For each program:
    connect to the secondary interface, read its greeting; check that the robot is in a normal
    safety state and that no program is under way (for the first, none left running; for the
    others, none of another sender's started since ours ended); send the text, wait until the
    program runs (dashboard ``PLAYING``/``PAUSED``, or running in the secondary stream), poll
    every ``poll_interval`` until it no longer runs, then the next. A program paused on the
    teach pendant is waited for: only the pendant resumes it.

    Parameters
    ----------
    programs : sequence of str
        URScript programs (``def name(): ... end``), ASCII. A final newline is added if missing
        (the controller runs a program only once it has seen it).
    host : str
        Controller address.
    options : SendOptions, optional
        Ports and waits (the defaults: the standard ports, 5 s answers, a poll every 0.2 s).
    expected_seconds : sequence of float, optional
        Planned duration of each program, for the estimate of the time left.
    on_progress : callable, optional
        ``on_progress(index, total, elapsed, left)`` after each poll: the 0-based index of the
        program under way, the number of programs, seconds since the call began, and estimated
        seconds left. The estimate assumes the planned speed (speed slider at 100 %); without
        ``expected_seconds`` it extrapolates the time per character of the programs completed
        so far, and is NaN until the first one completes.
    stop_event : threading.Event, optional
        Set it (from another thread, from ``on_progress`` or from a signal handler) to stop:
        the dashboard ``stop`` command is sent and a report with ``stopped=True`` is returned.
    on_pose : callable, optional
        ``on_pose(index, (x, y, z))`` after each poll at which the secondary stream has
        reported the tool position (its cartesian info, metres in the base frame): with
        ``pen_tcp``, the pen tip's even where the controller reports another TCP's
        (:class:`~chitrakar.devices.ur.Secondary`).
    program_numbers : (int, int), optional
        ``(programs before these, programs in the whole drawing)``: the messages number the
        programs as the drawing does (a resumed drawing's first program sent is not "1/N").
        Default ``(0, len(programs))``.
    on_send : callable, optional
        ``on_send(index)`` before the bytes of program ``index`` go to the controller, once
        the checks that they may go have passed (it runs what it took, whatever becomes of the
        sender: a session saves its state there). A stop it requests (``stop_event``: its
        state could not be saved) is taken before they go.
    pen_tcp : sequence of 6 float, optional
        The pen's TCP offset (``[tool] tcp``, what the programs ``set_tcp``), for ``on_pose``.

    Returns
    -------
    SendReport

    Raises
    ------
    RobotError
        Another sender on this machine drives the robot (refused at once, nothing sent: the
        message names its pid); the controller cannot be reached or does not answer within
        ``options.timeout`` (the message names ``host:port``); a program is already running,
        or another sender's program started between two of ours; the robot's safety state
        cannot be read; a program did not start within ``options.start_timeout``; the
        controller reported a runtime error; or the robot left the normal safety state
        (protective stop, emergency stop...). On a safety stop the robot is left as it is, to
        be cleared on the teach pendant, and another sender's program is left to its sender;
        on the other errors, once a program has been sent, ``stop`` is sent as a precaution (a
        late start must not move the arm unattended) and the message ends by saying whether
        the robot was stopped, or that the stop failed too and the arm may still be moving. An
        answer that cannot be read is an error too (the robot's state is unknown).
    KeyboardInterrupt
        Re-raised after ``stop`` was sent, so the caller can exit with status 130. If the stop
        itself fails, a RobotError saying so is raised instead: the arm may still be moving.
    ParameterError
        A program is empty or not ASCII, or an argument is out of range (ports: 1..65535).
    """
    if isinstance(programs, str):
        raise ParameterError("programs must be a sequence of program texts, not one string")
    data = [_encode_program(text, k) for k, text in enumerate(programs)]
    options = options or SendOptions()
    options.check()
    expected: list[float] | None = None
    if expected_seconds is not None:
        expected = [float(s) for s in expected_seconds]
        if len(expected) != len(data):
            raise ParameterError(
                f"expected_seconds has {len(expected)} values for {len(data)} programs"
            )
        if not all(math.isfinite(s) and s >= 0 for s in expected):
            raise ParameterError("expected_seconds must be finite and non-negative")
    if not data:
        return SendReport(programs=0, completed=0, stopped=False, seconds=0.0)
    run = _Run(
        data,
        host,
        options,
        expected,
        on_progress,
        stop_event,
        on_pose,
        program_numbers,
        on_send,
        pen_tcp,
    )
    try:
        held = hold_controller(
            host, options.dashboard_port, timeout=options.timeout, cancelled=run.stop_requested
        )
    except Cancelled:
        return run.report(stopped=True)  # stopped while its name was looked up: nothing sent
    with held:
        return _drive(run)


def already_under_way(host: str, answer: str) -> RobotError:
    """The refusal of a send whose robot runs a program before its first (``answer``: what
    said so)."""
    return RobotError(
        f"a program is already under way on the robot at {host} ({answer}); stop it on the "
        "teach pendant, then send again"
    )


def check_ready(
    host: str, options: SendOptions | None = None, *, stop_event: threading.Event | None = None
) -> None:
    """The checks :func:`send_programs` makes before its first program, on their own: the
    robot in a normal safety state, no program under way (a session that resumes looks at
    where the arm stands only once nothing moves it).

    Raises
    ------
    RobotError
        As :func:`send_programs` before anything is sent: not ready (a protective stop...),
        its safety state unreadable, a program already under way, or not reachable.
    Cancelled
        ``stop_event`` was set meanwhile.
    """
    options = options or SendOptions()
    options.check()
    run = _Run([], host, options, None, None, stop_event, None)
    try:
        run.dashboard = Dashboard(
            host, options.dashboard_port, options.timeout, cancelled=run.stop_requested
        )
        run.check_safety(0, None)
        run.check_idle(0, None)
    finally:
        run.close()


def hold_controller(
    host: str,
    dashboard_port: int = DASHBOARD_PORT,
    *,
    timeout: float = 5.0,
    cancelled: Callable[[], bool] | None = None,
) -> Held:
    """:func:`controller_lock`, or a :class:`~chitrakar.errors.RobotError` saying who holds it
    and that nothing was sent (what every sender says when the robot is in use)."""
    try:
        return controller_lock(host, dashboard_port, timeout=timeout, cancelled=cancelled)
    except LockHeld as exc:
        raise RobotError(
            f"{exc}; nothing was sent: wait until that drawing has ended, or stop it there"
        ) from None
    except LockError as exc:
        raise RobotError(f"cannot take the robot's lock ({exc}); nothing was sent") from None


def _drive(run: _Run) -> SendReport:
    """Execute ``run``, and stop the robot as its ending calls for."""
    try:
        run.execute()
    except Cancelled:
        if run.sent:
            run.stop_robot()
        return run.report(stopped=True)
    except KeyboardInterrupt:
        if run.sent:
            run.stop_robot()
        raise
    except RobotError as exc:
        if run.sent and not run.hands_off:
            raise run.stopped_after(exc) from exc
        raise
    except Exception as exc:
        # e.g. on_progress failed (a terminal gone after SIGHUP): the arm must not draw on
        if run.sent:
            try:
                run.stop_robot()
            except RobotError as stop_exc:
                raise RobotError(
                    f"the drawing was interrupted ({type(exc).__name__}: {exc}) and {stop_exc}"
                ) from exc
        raise
    except BaseException:
        if run.sent:
            run.stop_quietly()
        raise
    finally:
        run.close()
    return run.report(stopped=False)


def _encode_program(text: str, k: int) -> bytes:
    if not isinstance(text, str):
        raise ParameterError(f"program {k + 1} is a {type(text).__name__}, not program text")
    if not text.strip():
        raise ParameterError(f"program {k + 1} is empty")
    try:
        data = text.encode("ascii")
    except UnicodeEncodeError as exc:
        raise ParameterError(
            f"program {k + 1} has a non-ASCII character at position {exc.start}; "
            "the controller reads URScript as ASCII"
        ) from None
    return data if data.endswith(b"\n") else data + b"\n"


class _Run:
    """The state of one :func:`send_programs` call."""

    def __init__(
        self,
        data: list[bytes],
        host: str,
        options: SendOptions,
        expected: list[float] | None,
        on_progress: Callable[[int, int, float, float], None] | None,
        stop_event: threading.Event | None,
        on_pose: Callable[[int, tuple[float, float, float]], None] | None,
        program_numbers: tuple[int, int] | None = None,
        on_send: Callable[[int], None] | None = None,
        pen_tcp: Sequence[float] | None = None,
    ) -> None:
        self.data = data
        self.on_send = on_send
        # messages number the programs in the whole drawing (a resumed one starts further on)
        self.offset, self.total = program_numbers or (0, len(data))
        self.host = host
        self.options = options
        self.expected = expected
        self.on_progress = on_progress
        self.on_pose = on_pose
        self.stop_event = stop_event
        self.started_at = time.monotonic()
        self.sent = 0
        self.sent_at = time.monotonic()  # when the latest program was sent
        self.completed = 0
        self.durations: list[float] = []
        self.last_pose: tuple[int, tuple[float, float, float]] | None = None
        self.pen_tcp = pen_tcp  # the pen's TCP: the tool positions are its tip's
        # a safety stop (cleared on the pendant, never by us) or another sender's program
        # (its sender's to stop): no stop of ours after the error
        self.hands_off = False
        self.dashboard: Dashboard | None = None
        # firmware without safetystatus answers "Could not understand"; then safetymode, then
        # (very old firmware) only the secondary stream's flags
        self.safety_command: str | None = "safetystatus"

    def report(self, *, stopped: bool) -> SendReport:
        return SendReport(
            programs=self.sent,
            completed=self.completed,
            stopped=stopped,
            seconds=time.monotonic() - self.started_at,
        )

    def execute(self) -> None:
        self.dashboard = Dashboard(
            self.host,
            self.options.dashboard_port,
            self.options.timeout,
            cancelled=self.stop_requested,
        )
        self.check_safety(0, None)
        self.check_idle(0, None)  # at once, before connecting to send
        for k, data in enumerate(self.data):
            self.check_stop()
            self.run_one(k, data)
            self.completed += 1

    def run_one(self, k: int, data: bytes) -> None:
        secondary = Secondary(
            self.host,
            self.options.port,
            self.options.timeout,
            cancelled=self.stop_requested,
            pen_tcp=self.pen_tcp,
        )
        try:
            # the last look before sending, with the stream of this connection at hand
            if self.safety_command is None:  # the stream's flags are the only safety state
                self.wait(
                    secondary,
                    self.options.timeout,
                    until=lambda: secondary.mode_seen or secondary.closed,
                )
            else:
                secondary.pump(0.0)
            self.check_safety(k, secondary)
            self.check_idle(k, secondary)
            if self.on_send is not None:
                self.on_send(k)  # the program goes next...
                self.check_stop()  # ...unless a stop was asked for meanwhile
            self.sent += 1  # counted before sendall: a half-sent program may still run
            secondary.send(data)
            sent_at = self.sent_at = time.monotonic()
            started = shown = False  # running at all / shown running by the dashboard
            # seconds this program has spent paused: the time left holds still meanwhile
            paused_for, polled_at, was_paused = 0.0, sent_at, False
            while True:
                self.check_safety(k, secondary)
                self.check_exception(k, secondary)
                answer, state = self.program_state()
                now = time.monotonic()
                if was_paused:  # paused since the last poll
                    paused_for += now - polled_at
                polled_at, was_paused = now, state == "PAUSED"
                shown = shown or state in ACTIVE_STATES
                if state in ACTIVE_STATES or secondary.running:
                    started = True
                elif started or secondary.seen_running:
                    if not shown and secondary.running is None:
                        # only the stream ever showed it running, and the stream is gone
                        raise RobotError(
                            f"the stream of {secondary.where} ended while program "
                            f"{self.number(k)} ran, and the dashboard server does not "
                            f"show it ({answer}): cannot tell whether program "
                            f"{self.number(k)} has ended, so nothing more is sent"
                        )
                    # ended; a runtime exception may trail the state change by a package
                    secondary.pump(min(self.options.poll_interval, 0.1))
                    self.check_exception(k, secondary)
                    break
                elif time.monotonic() - sent_at > self.options.start_timeout:
                    raise RobotError(self.not_started(k, answer, secondary))
                self.progress(k, polled_at - sent_at - paused_for)
                self.report_pose(k, secondary)
                self.wait(secondary, self.options.poll_interval)
            self.durations.append(time.monotonic() - sent_at)
        finally:
            secondary.close()

    def where(self, k: int) -> str:
        """Where the run is, for a message about program ``k``."""
        if not self.sent:
            return "nothing was sent"
        if self.sent == k:
            return f"program {self.number(k)} was not sent"
        return f"at program {self.number(k)}"

    def check_idle(self, k: int, secondary: Secondary | None) -> None:
        """No program runs: before the first, none left running; before another, the previous
        one (ours) has ended and no other sender's has started since."""
        answer, state = self.program_state()
        if state not in ACTIVE_STATES:
            if secondary is None or not secondary.running:
                return
            answer = f"robot mode data of {secondary.where}: a program is running"
        if not self.sent:
            raise already_under_way(self.host, answer)
        self.hands_off = True
        raise RobotError(
            f"a program this send did not start is running on the robot at {self.host} "
            f"({answer}) after program {self.number(k - 1)} ended: another sender is driving "
            f"the robot, so program {self.number(k)} was not sent and that program was not "
            f"stopped (it is not ours; {self.offset + self.completed} of {self.total} programs "
            "completed)"
        )

    def query(self, command: str) -> str:
        assert self.dashboard is not None
        return self.dashboard.query(command)

    def program_state(self) -> tuple[str, str]:
        answer = self.query("programState")
        return answer, parse_program_state(answer, self.host, self.options.dashboard_port)

    def check_safety(self, k: int, secondary: Secondary | None) -> None:
        if self.safety_command is not None:
            answer = self.query(self.safety_command)
            if answer.lower().startswith("could not understand"):
                self.safety_command = (
                    "safetymode" if self.safety_command == "safetystatus" else None
                )
                self.check_safety(k, secondary)
                return
            label, colon, status = answer.partition(":")
            status = status.strip().upper()
            if not (colon and label.strip().lower() in ("safetystatus", "safetymode") and status):
                # not an answer we know: the robot's safety state is unknown, so it is unsafe
                raise RobotError(
                    f"unrecognised answer {answer!r} to {self.safety_command!r} from the "
                    f"dashboard server at {self.host}:{self.options.dashboard_port}: the robot's "
                    f"safety state is unknown, so it counts as unsafe ({self.where(k)})"
                )
            if status not in SAFE_STATES:
                raise self.safety_error(k, describe_safety(status), answer)
        if secondary is not None and secondary.safety is not None:
            raise self.safety_error(k, secondary.safety, "robot mode data")
        if self.safety_command is None and secondary is not None:
            # neither dashboard command is understood: the stream's flags, if fresh, are all
            if not secondary.mode_seen:
                stream = f"sent no robot mode data within {self.options.timeout:g} s"
            elif secondary.closed:
                stream = "closed its stream"
            elif time.monotonic() - secondary.mode_at > self.options.timeout:
                stream = f"has sent no robot mode data for {self.options.timeout:g} s"
            else:
                return
            raise RobotError(
                f"the robot's safety state could not be read: the dashboard server at "
                f"{self.host}:{self.options.dashboard_port} understands neither safetystatus nor "
                f"safetymode, and the secondary interface at {secondary.where} {stream}; the "
                f"robot counts as unsafe ({self.where(k)})"
            )

    def safety_error(self, k: int, what: str, answer: str) -> RobotError:
        self.hands_off = True
        if not self.sent:
            return RobotError(
                f"the robot is not ready to draw: {what} ({answer}); clear it on the teach "
                "pendant, then send again"
            )
        return RobotError(
            f"{what} at program {self.number(k)} ({answer}): the robot will not resume by "
            f"itself; clear it on the teach pendant and send again "
            f"({self.offset + self.completed} of {self.total} programs completed)"
        )

    def check_exception(self, k: int, secondary: Secondary) -> None:
        if secondary.exception is not None:
            raise RobotError(
                f"the controller aborted program {self.number(k)} with a runtime error "
                f"at {secondary.exception}"
            )

    def not_started(self, k: int, answer: str, secondary: Secondary | None = None) -> str:
        try:
            mode = self.query("robotmode")
        except RobotError:
            mode = "robot mode unknown"
        if secondary is not None and secondary.closed:
            # not the arm's power: the connection the program went over is gone
            return (
                f"the connection to {secondary.where} was closed after program "
                f"{self.number(k)} was sent, and the program did not start within "
                f"{self.options.start_timeout:g} s ({answer}; {mode}): check the network and the "
                "controller's log on the teach pendant"
            )
        return (
            f"the controller did not start program {self.number(k)} within "
            f"{self.options.start_timeout:g} s ({answer}; {mode}): check that the arm is powered "
            "on with its brakes released and, on e-Series, in Remote Control, and read the log "
            "on the teach pendant"
        )

    def report_pose(self, k: int, secondary: Secondary) -> None:
        if secondary.tcp is not None:
            self.last_pose = (k, secondary.tcp)
            if self.on_pose is not None:
                self.on_pose(k, secondary.tcp)

    def number(self, k: int) -> str:
        """Program ``k`` of this send as the messages name it: ``3/9`` in the whole drawing."""
        return f"{self.offset + k + 1}/{self.total}"

    def progress(self, k: int, in_current: float) -> None:
        if self.on_progress is None:
            return
        elapsed = time.monotonic() - self.started_at
        self.on_progress(k, len(self.data), elapsed, self.estimate_left(k, in_current))

    def estimate_left(self, k: int, in_current: float) -> float:
        if self.expected is not None:
            return max(0.0, self.expected[k] - in_current) + math.fsum(self.expected[k + 1 :])
        if not self.durations:
            return math.nan
        done_chars = sum(len(d) for d in self.data[: len(self.durations)])
        per_char = math.fsum(self.durations) / done_chars
        rest_chars = sum(len(d) for d in self.data[k + 1 :])
        return max(0.0, per_char * len(self.data[k]) - in_current) + per_char * rest_chars

    def wait(
        self, secondary: Secondary, seconds: float, until: Callable[[], bool] | None = None
    ) -> None:
        """Take in the stream for ``seconds``, or until ``until()``; Cancelled on a stop."""
        deadline = time.monotonic() + seconds
        while until is None or not until():
            self.check_stop()
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return
            secondary.pump(min(remaining, _SLICE))

    def stop_requested(self) -> bool:
        return self.stop_event is not None and self.stop_event.is_set()

    def check_stop(self) -> None:
        if self.stop_requested():
            raise Cancelled

    def stop_robot(self) -> str:
        """Send ``stop`` on a fresh dashboard connection, retried for ``options.stop_timeout``.

        Returns how it ended (``"the robot was stopped"``, or no program was running any
        more); raises RobotError, saying that the arm may still be moving, if it could not.
        """
        # a fresh connection: Ctrl-C may have come between a query and its answer, or the
        # connection may be what failed
        self.close()
        deadline = time.monotonic() + self.options.stop_timeout
        attempts = 0
        while True:
            attempts += 1
            try:
                return self._stop_once(deadline)
            except RobotError as exc:
                failure = exc
            if time.monotonic() + _STOP_RETRY >= deadline:
                break
            time.sleep(_STOP_RETRY)
        raise RobotError(
            f"could not stop the robot ({failure}; {attempts} attempt(s) in "
            f"{self.options.stop_timeout:g} s): {MAY_BE_MOVING}"
        ) from failure

    def _stop_once(self, deadline: float) -> str:
        # the deadline bounds the attempt as a whole: its connect, greeting and two answers
        # would otherwise each get the time that was left when it began
        with Dashboard(
            self.host, self.options.dashboard_port, self.options.timeout, deadline=deadline
        ) as dashboard:
            answer = dashboard.query("stop")
            if answer.lower().startswith("stopped"):
                return "the robot was stopped"
            # "Failed to execute: stop" also comes when nothing runs any more
            state = dashboard.query("programState")
        if parse_program_state(state, self.host, self.options.dashboard_port) in ACTIVE_STATES:
            raise RobotError(f"the controller did not stop the program ({answer}; {state})")
        return "no program was running any more"

    def stopped_after(self, exc: RobotError) -> RobotError:
        """``exc`` with what the stop it calls for did, for a run that failed mid-drawing."""
        try:
            outcome = self.stop_robot()
        except RobotError as stop_exc:
            return RobotError(f"{exc}; then {stop_exc}")
        return RobotError(f"{exc}; {outcome} (stop sent)")

    def stop_quietly(self) -> None:
        try:
            self.stop_robot()
        except RobotError:
            pass  # only a precaution: the error being raised says what went wrong

    def close(self) -> None:
        if self.dashboard is not None:
            self.dashboard.close()
            self.dashboard = None
