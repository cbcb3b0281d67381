"""The Studio's GRBL pen plotter: a chosen variant's G-code streamed over serial, as ``plot`` does.

``[plotter] port`` of the drawing configuration (:class:`chitrakar.machine.config.PlotterPort`:
a device such as ``/dev/ttyUSB0`` or a pyserial URL such as ``socket://host:port``) names the
plotter; ``[plotter] device`` the preset it is, whose plan is the only one drawn on it (its
G-code dialect, limits and work area). :class:`PlotterSender` has the robot sender's small
interface (:class:`chitrakar.web.robot.RobotSender`: ``start``, ``stop``, ``pause``,
``play``, ``status``, ``drawing``, ``close``) and publishes to the same
:class:`~chitrakar.web.feed.StatusFeed`, so every page shows the plotter's progress as it
shows the robot's. The drawing runs :func:`chitrakar.devices.grbl.stream_gcode` in a thread
with the same G-code as ``chitrakar plan -f gcode``
(:meth:`~chitrakar.web.robot.PlannedDrawing.file_text`) and the same controls as
``chitrakar plot``: pause is a feed hold (``!``), play a cycle start (``~``), stop a feed hold,
a soft reset once the machine is at rest and the profile's pen-up command. There is no resume:
``stream_gcode`` keeps no record of the lines the machine has drawn (``plot --resume`` is
issue 30's); a stopped drawing is sent again from the start, on a fresh sheet.
"""

from __future__ import annotations

import re
import threading
import time
import traceback
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from ..errors import ChitrakarError
from ..machine.config import DrawingConfig
from .feed import StatusFeed
from .jobs import Conflict

if TYPE_CHECKING:
    from ..devices.grbl import GrblPort, PlotControl, Status
    from .robot import PlannedDrawing

#: Seconds between the status reports (``?``) asked while drawing (``plot``'s own).
STATUS_INTERVAL_S = 0.5
#: Seconds between two progress statuses pushed to the pages (each answer is a progress).
PUBLISH_INTERVAL_S = 0.2
NO_PLOTTER = (
    "no plotter is configured: set [plotter] port in the configuration file given to "
    "chitrakar serve --config"
)
NO_RESUME = (
    "the plotter cannot resume a stopped drawing (GRBL's streaming keeps no record of the "
    "lines drawn; issue 30 adds it): put a fresh sheet in and send it again from the start"
)
# a G-code line that moves the pen to a point: the move to the start, each drawn segment, the
# move home
_XY_MOVE = re.compile(r"^G[01]\b.*X.*Y", re.IGNORECASE)


def line_plan(
    lines: list[str], segment_times: list[float], total_s: float
) -> tuple[list[float], list[int]]:
    """The planned seconds of each G-code line, and the vertex of the line the pen has reached
    once it is done: each drawn segment (the lines that move to a point after the first, in
    order) has its planned time and its vertex; the rest of ``total_s`` (pen lifts, travel) is
    spread over the lines that do not draw.

    >>> line_plan(["G21", "G0 X1 Y1", "M3 S90", "G1 X2 Y1 F60", "G1 X1 Y1 F60"], [1.0, 1.0], 5.0)
    ([1.0, 1.0, 1.0, 1.0, 1.0], [0, 0, 0, 1, 2])
    """
    seconds = [0.0] * len(lines)
    vertex = [0] * len(lines)
    moves = [k for k, line in enumerate(lines) if _XY_MOVE.match(line)]
    drawn = dict(zip(moves[1:], segment_times, strict=False))
    reached = 0
    for k in range(len(lines)):
        if k in drawn:
            seconds[k] = drawn[k]
            reached += 1
        vertex[k] = reached
    others = [k for k in range(len(lines)) if k not in drawn]
    spare = max(0.0, total_s - sum(seconds))
    for k in others:
        seconds[k] = spare / len(others)
    return seconds, vertex


class PlotterSender:
    """Draws one drawing at a time on the configured GRBL plotter, in a background thread.

    Parameters
    ----------
    config : DrawingConfig
        ``[plotter]``: port, baud rate, device preset and answer timeout; no port means no
        plotter (every send is refused).
    feed : StatusFeed
        Where the status is pushed to every page (the robot's: one truth for every tab).
    status_interval : float
        Seconds between status reports asked of GRBL while drawing.

    Notes
    -----
    The feed carries one device's status: the plotter's while :attr:`holds_feed` (from its
    first drawing until the robot draws; from the start when no robot is configured), the
    robot's otherwise (:meth:`chitrakar.web.studio.Studio.status`).
    """

    def __init__(
        self,
        config: DrawingConfig,
        feed: StatusFeed,
        *,
        status_interval: float = STATUS_INTERVAL_S,
    ) -> None:
        from ..machine.config import device_presets

        self.config = config
        self.port = config.plotter.port
        self.baud = config.plotter.baud
        self.timeout = config.plotter.timeout
        self.device = config.plotter.device
        self.device_label = str(device_presets()[self.device].get("label", self.device))
        self.status_interval = status_interval
        self.feed = feed
        #: whether the pushed status is this plotter's (see the class's notes)
        self.holds_feed = False
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._control: PlotControl | None = None
        self._status: dict[str, Any] = {"state": "idle"}
        self._published = 0.0

    @property
    def configured(self) -> bool:
        return bool(self.port)

    def status(self) -> dict[str, Any]:
        """What the plotter is doing: ``state`` idle, sending, stopping, done, stopped or
        error; ``line`` of ``lines`` acknowledged, ``elapsed_s``, ``left_s``."""
        with self._lock:
            status = dict(self._status)
        return {
            "configured": self.configured,
            "kind": "plotter",
            "device": self.device,
            "device_label": self.device_label,
            "port": self.port or None,
            "resumable": False,  # NO_RESUME
            **status,
        }

    def take_feed(self) -> None:
        """Make the pushed status this plotter's (it is about to draw)."""
        self.holds_feed = True
        self._publish()

    def _publish(self) -> None:
        if self.holds_feed:
            self.feed.publish(self.status())

    def _set(self, **fields: Any) -> None:
        with self._lock:
            self._status.update(fields)
        self._published = time.monotonic()
        self._publish()

    def check(self, planned: PlannedDrawing, *, resume: bool = False) -> None:
        """Refuse what this plotter must not draw (before the Studio's other checks).

        Raises
        ------
        Conflict
            No plotter is configured, ``planned`` is another device's plan, a resume, or the
            plotter is drawing.
        """
        if not self.configured:
            raise Conflict(NO_PLOTTER)
        device = planned.config.device
        if device.name != self.device:
            raise Conflict(
                f"this drawing is planned for the {device.label}; the Studio's plotter is the "
                f"{self.device_label} at {self.port}"
            )
        if resume:
            raise Conflict(NO_RESUME)
        if self._active():
            raise Conflict("the plotter is already drawing: wait for it, or stop it first")

    def start(
        self, job_id: str, variant: int, planned: PlannedDrawing, *, resume: bool = False
    ) -> dict[str, Any]:
        """Start drawing ``planned`` (its G-code, as ``chitrakar plan -f gcode`` writes it);
        returns the status.

        Raises
        ------
        Conflict
            As :meth:`check` says.
        """
        from ..devices.grbl import PlotControl, gcode_lines
        from ..machine import plotter

        self.check(planned, resume=resume)
        lines = gcode_lines(planned.file_text("gcode"))
        pen_up = plotter.pen_up_lines(planned.config.device.gcode_profile)
        planned_s = float(planned.job.total_time)
        times = [float(t) for t in planned.job.plan.times]
        seconds, vertex = line_plan(lines, times, planned_s)
        with self._lock:
            if self._thread is not None and self._thread.is_alive():
                raise Conflict("the plotter is already drawing: wait for it, or stop it first")
            control = self._control = PlotControl()
            self._status = {
                "state": "sending",
                "paused": False,
                "resumed": False,
                "job": job_id,
                "variant": variant,
                "line": 0,
                "lines": len(lines),
                # as the robot's status counts them (the audience's display draws up to it)
                "move": 0,
                "moves": len(times),
                "program": 0,
                "programs": 1,
                "grbl_state": None,
                "elapsed_s": 0.0,
                "left_s": planned_s,
                "planned_s": planned_s,
                "size_mm": list(planned.size_mm),
                "completed": 0,
                "pen_up": None,
                "error": None,
            }
            self._thread = threading.Thread(
                target=self._run,
                args=(lines, pen_up, seconds, vertex, control),
                name="chitrakar-plot",
                daemon=True,
            )
            self._thread.start()
        self.take_feed()
        return self.status()

    def _open(self) -> GrblPort:
        """The serial connection: a device or any pyserial URL (``socket://``, ``rfc2217://``)."""
        from ..devices.grbl import GrblPort, PlotterError

        try:
            import serial  # pyserial

            link = serial.serial_for_url(
                self.port, baudrate=self.baud, timeout=0.05, write_timeout=self.timeout
            )
        except (ImportError, OSError, ValueError) as exc:  # SerialException is an OSError
            raise PlotterError(
                f"cannot open the plotter's serial port {self.port}: {exc}"
            ) from None
        return GrblPort(link, timeout=self.timeout)

    def _run(
        self,
        lines: list[str],
        pen_up: list[str],
        seconds: list[float],
        vertex: list[int],
        control: PlotControl,
    ) -> None:
        from ..devices.grbl import stream_gcode

        started = time.monotonic()
        done_before = [0.0]  # planned seconds of the lines acknowledged, cumulated
        for s in seconds:
            done_before.append(done_before[-1] + s)
        total = done_before[-1]

        def progress(acked: int, count: int, report: Status | None) -> None:
            paused = control.paused
            now = time.monotonic()
            with self._lock:
                changed = paused != self._status.get("paused")
            if not changed and acked < count and now - self._published < PUBLISH_INTERVAL_S:
                return  # an answer a line: the pages get a few a second
            self._set(
                line=acked,
                lines=count,
                move=vertex[acked - 1] if 0 < acked <= len(vertex) else 0,
                program=1,
                paused=paused,
                grbl_state=None if report is None else report.state,
                elapsed_s=now - started,
                left_s=max(0.0, total - done_before[min(acked, len(seconds))]),
            )

        port: GrblPort | None = None
        try:
            port = self._open()
            report = stream_gcode(
                port,
                lines,
                pen_up=pen_up,
                control=control,
                on_progress=progress,
                status_interval=self.status_interval,
            )
        except ChitrakarError as exc:  # a refused line or an alarm: stopped, the pen lifted
            self._set(state="error", error=str(exc), elapsed_s=time.monotonic() - started)
        except Exception as exc:
            traceback.print_exc()
            self._set(
                state="error",
                error=f"internal error: {type(exc).__name__}: {exc}",
                elapsed_s=time.monotonic() - started,
            )
        else:
            ended: dict[str, Any] = {"state": "stopped", "pen_up": True}  # the time left kept
            if not report.stopped:
                ended = {"state": "done", "left_s": 0.0, "completed": 1}
            if 0 < report.acknowledged <= len(vertex):
                ended["move"] = vertex[report.acknowledged - 1]
            self._set(
                line=report.acknowledged,
                lines=report.lines,
                elapsed_s=report.seconds,
                paused=False,
                **ended,
            )
        finally:
            if port is not None:
                try:
                    port.close()
                except OSError:
                    pass

    def _active(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def drawing_now(self) -> bool:
        """Whether a drawing is under way (or stopping)."""
        return self._active()

    def drawing(self, job_id: str) -> int | None:
        """The variant of job ``job_id`` being drawn (or stopped) now, None if none is."""
        with self._lock:
            if self._active() and self._status.get("job") == job_id:
                return int(self._status["variant"])
        return None

    def stop(self) -> dict[str, Any]:
        """Ask the drawing under way to stop: feed hold, soft reset at rest, the pen lifted."""
        with self._lock:
            if self._active() and self._control is not None:
                self._control.stop()
                self._status["state"] = "stopping"
        self._publish()
        return self.status()

    def pause(self) -> dict[str, Any]:
        """Hold the feed (``!``): the machine decelerates to a stop and waits."""
        return self._request(lambda control: control.pause())

    def play(self) -> dict[str, Any]:
        """Start the cycle again (``~``) after a hold."""
        return self._request(lambda control: control.resume())

    def _request(self, ask: Callable[[PlotControl], None]) -> dict[str, Any]:
        with self._lock:
            if not self._active() or self._control is None:
                raise Conflict("nothing is being drawn")
            ask(self._control)
        return self.status()

    def close(self, timeout: float = 15.0) -> None:
        """Stop any drawing and wait for the sender to finish (the pen lifted)."""
        self.stop()
        thread = self._thread
        if thread is not None:
            thread.join(timeout)
