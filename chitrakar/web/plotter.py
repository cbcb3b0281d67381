"""The Studio's GRBL pen plotter: a chosen variant's G-code plotted as a session, as ``plot`` does.

``[plotter] port`` of the drawing configuration (:class:`chitrakar.machine.config.PlotterPort`:
a device such as ``/dev/ttyUSB0`` or a pyserial URL such as ``socket://host:port``) names the
plotter; ``[plotter] device`` the preset it is, whose plan is the only one drawn on it (its
G-code dialect, limits and work area). :class:`PlotterSender` has the robot sender's small
interface (:class:`chitrakar.web.robot.RobotSender`: ``start``, ``stop``, ``pause``,
``play``, ``status``, ``drawing``, ``close``) and publishes to the same
:class:`~chitrakar.web.feed.StatusFeed`, so every page shows the plotter's progress as it
shows the robot's. The drawing runs :func:`chitrakar.devices.plot_session.plot_session` in a
thread with the same G-code as ``chitrakar plan -f gcode``
(:meth:`~chitrakar.web.planned.PlannedDrawing.file_text`) and the same controls as
``chitrakar plot``: pause is a feed hold (``!``), play a cycle start (``~``), stop a feed hold,
a soft reset once the machine is at rest and the profile's pen-up command.

The session is kept in the variant's ``plot.session.json``
(:data:`~chitrakar.web.queue.PLOT_STATE_NAME`, beside the robot's own, never mixed with it),
so a stop, an alarm, a lost port or a server killed leaves the line (and the point on it)
where the pen stopped: ``resumable`` in the status, and a resume goes on from there as
``plot --resume`` does. The booth's rules (a fresh drawing over an unfinished one, a job
drawn, a used sheet) are the Studio's (:meth:`chitrakar.web.studio.Studio.send`); its
:class:`~chitrakar.web.sender.DrawingWatcher` is told when the first line goes to the plotter
(its session's state on disk first, the sheet marked used before GRBL can move) and how the
drawing ended, and adds the plotter's book to the status.
"""

from __future__ import annotations

import json
import re
import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .._fileio import atomic_write
from ..devices.session_state import PLOT_FORMAT, SessionState, script_digest
from ..errors import ChitrakarError
from ..machine.config import DrawingConfig
from .feed import StatusFeed
from .jobs import Conflict
from .queue import PLOT_SETUP_NAME, Unfinished, read_state, unfinished_of
from .sender import DeviceSender, SentDrawing

if TYPE_CHECKING:
    from ..devices.grbl import GrblPort, PlotControl, Status
    from .planned import PlannedDrawing

#: Seconds between the status reports (``?``) asked while drawing (``plot``'s own).
STATUS_INTERVAL_S = 0.5
#: Seconds between two progress statuses pushed to the pages (each answer is a progress).
PUBLISH_INTERVAL_S = 0.2
NO_PLOTTER = (
    "no plotter is configured: set [plotter] port in the configuration file given to "
    "chitrakar serve --config"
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


SETUP_FORMAT = "chitrakar-plot-setup"


@dataclass(frozen=True)
class PlotSetup:
    """The set-up a plotter's drawing was planned for, kept beside its session state
    (:data:`~chitrakar.web.queue.PLOT_SETUP_NAME`, ``plot.setup.json`` in the variant's folder):
    the query it was planned with (``setup``, :meth:`~chitrakar.web.forms.DrawingSetup.query`),
    what that came to (the device preset, its paper and orientation, the drawing's size), the
    plan's digest and planned time, its vertices (``moves``), and the digest of its G-code
    (``script_sha256``, the session state's: a record of another drawing is not this one's).
    After a restart the Studio shows the drawing on that paper at that size and resumes it with
    that set-up only, on that device."""

    setup: dict[str, Any]
    device: str
    device_label: str
    paper: str
    orientation: str
    size_mm: list[float]
    plan: str
    planned_s: float
    moves: int
    script_sha256: str

    @classmethod
    def of(cls, planned: PlannedDrawing, text: str, setup: dict[str, Any]) -> PlotSetup:
        """The record of ``planned`` (its G-code ``text``), planned for the query ``setup``."""
        config = planned.config
        return cls(
            dict(setup),
            config.device.name,
            config.device.label,
            config.paper.name,
            config.paper.orientation,
            [float(v) for v in planned.size_mm],
            planned.digest,
            float(planned.job.total_time),
            len(planned.job.plan.times),
            script_digest(text),
        )

    def words(self) -> str:
        """``40 x 40 mm on a3 landscape, on the GRBL pen plotter, servo pen lift``."""
        w, h = self.size_mm
        where = f"{self.paper} {self.orientation}, on the {self.device_label}"
        return f"{w:g} x {h:g} mm on {where}"

    def write(self, path: Path) -> None:
        """Keep it in ``path`` (atomically).

        Raises
        ------
        OutputError
            It cannot be written (the disk).
        """
        doc = {"format": SETUP_FORMAT, "version": 1, **asdict(self)}
        text = json.dumps(doc, indent=1)
        atomic_write(path, lambda f: f.write(text.encode()))

    @classmethod
    def read(cls, path: Path, state: SessionState | None) -> PlotSetup | None:
        """The record in ``path`` of the drawing whose session ``state`` is (None: none, not
        readable, or another drawing's: its G-code digest is not the state's)."""
        if state is None:
            return None
        try:
            if path.is_symlink() or not path.is_file():
                return None
            doc = json.loads(path.read_text())
            if not isinstance(doc, dict) or doc.pop("format", None) != SETUP_FORMAT:
                return None
            doc.pop("version", None)
            found = cls(**doc)
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, TypeError):
            return None
        words = (found.device, found.device_label, found.paper, found.orientation, found.plan)
        size = found.size_mm if isinstance(found.size_mm, list) else []
        ok = (
            isinstance(found.setup, dict)
            and all(isinstance(v, str) for v in words)
            and len(size) == 2
            and all(type(v) in (int, float) for v in (*size, found.planned_s))
            and type(found.moves) is int
        )
        if not ok or found.script_sha256 != state.script_sha256:
            return None
        return found


def setup_path(state_file: Path) -> Path:
    """Where the set-up of the plotter's session in ``state_file`` is kept: beside it."""
    return state_file.with_name(PLOT_SETUP_NAME)


def line_plan_of(planned: PlannedDrawing, text: str) -> tuple[list[str], list[float], list[int]]:
    """The G-code lines of ``planned`` (its file ``text``), the planned seconds of each and
    the vertex reached once each is done (:func:`line_plan`)."""
    from ..devices.grbl import gcode_lines

    lines = gcode_lines(text)
    times = [float(t) for t in planned.job.plan.times]
    seconds, vertex = line_plan(lines, times, float(planned.job.total_time))
    return lines, seconds, vertex


@dataclass
class _Plot(SentDrawing):
    """The plotter's drawing under way: what it is, its G-code and its plan by line."""

    control: PlotControl  # the base's field: this device's control
    text: str
    lines: list[str]
    pen_up: list[str]
    seconds: list[float]  # the planned seconds of each line
    vertex: list[int]  # the drawing's vertex once each line is done
    resume: bool
    # a new sheet's start keeps its set-up once its first line goes (not before: one that
    # never begins leaves the unfinished drawing's own set-up beside its state)
    setup_record: PlotSetup | None = None

    def left_s(self, line: int) -> float:
        """The planned seconds from file line ``line`` (the lines before it drawn) to the end."""
        return max(0.0, sum(self.seconds[line:]))

    def move(self, line: int) -> int:
        return self.vertex[line - 1] if 0 < line <= len(self.vertex) else 0


class PlotterSender(DeviceSender[_Plot]):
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

    :meth:`stop` is a feed hold, a soft reset once the machine is at rest, and the pen lifted;
    :meth:`pause` holds the feed (``!``: the machine decelerates to a stop and waits), and
    :meth:`play` starts the cycle again (``~``).
    """

    kind = "plotter"
    thread_name = "chitrakar-plot"

    def __init__(
        self,
        config: DrawingConfig,
        feed: StatusFeed,
        *,
        status_interval: float = STATUS_INTERVAL_S,
    ) -> None:
        from ..machine.config import device_presets

        super().__init__(config, feed)
        self.port = config.plotter.port
        self.baud = config.plotter.baud
        self.timeout = config.plotter.timeout
        self.device = config.plotter.device
        self.device_label = str(device_presets()[self.device].get("label", self.device))
        self.status_interval = status_interval
        #: whether the pushed status is this plotter's (see the class's notes)
        self.holds_feed = False
        self._published = 0.0  # when a progress was last pushed (they are spaced)

    @property
    def configured(self) -> bool:
        return bool(self.port)

    def status(self) -> dict[str, Any]:
        """What the plotter is doing: ``state`` idle, sending, stopping, done, stopped or
        error; ``line`` of ``lines`` drawn (and ``move`` of ``moves``: the vertex reached in
        the plan drawn, the one ``setup`` asks for, whose digest is ``plan``), ``elapsed_s``,
        ``left_s``; ``resumable``: the drawing it shows stopped with something drawn, and a
        resume goes on from there; with the watcher's book (the plotter's unfinished drawings,
        its sheet, the jobs drawn)."""
        with self._lock:
            status = dict(self._status)
        out = {
            "configured": self.configured,
            "kind": self.kind,
            "device": self.device,
            "device_label": self.device_label,
            "port": self.port or None,
            "resumable": False,
            **status,
        }
        if self.watcher is not None:
            out.update(self.watcher.book_status(out, device=self.kind))
            # the book's word (a new sheet since, a job deleted): the same truth on every page
            found = [
                u
                for u in out.get("unfinished", [])
                if (u["job"], u["variant"]) == (out.get("job"), out.get("variant"))
            ]
            out["resumable"] = (
                out["state"] in ("stopped", "error") and bool(found) and found[0]["resumable"]
            )
        return out

    def take_feed(self) -> None:
        """Make the pushed status this plotter's (it is about to draw)."""
        self.holds_feed = True
        self.publish()

    def _pages_follow(self) -> bool:
        return self.holds_feed

    def _set(self, **fields: Any) -> None:
        self._published = time.monotonic()
        super()._set(**fields)

    def check(self, planned: PlannedDrawing) -> None:
        """Refuse what this plotter must not draw (before the Studio's other checks).

        Raises
        ------
        Conflict
            No plotter is configured, ``planned`` is another device's plan, or the plotter is
            drawing.
        """
        if not self.configured:
            raise Conflict(NO_PLOTTER)
        device = planned.config.device
        if device.name != self.device:
            raise Conflict(
                f"this drawing is planned for the {device.label}; the Studio's plotter is the "
                f"{self.device_label} at {self.port}"
            )
        self.check_free()

    def restore(self, found: Unfinished, record: PlotSetup | None = None) -> None:
        """Show a drawing left unfinished before the server started (read from its state
        file) as stopped where it stopped, to be resumed; with its set-up ``record``, the plan
        it draws (``setup``, ``plan``, its size and planned time: the pages show it on that
        paper), its ``move`` once planned again (:meth:`restored_plan`)."""
        with self._lock:
            if self._running:
                return
            self._status = {
                "state": "stopped" if found.status != "failed" else "error",
                "paused": False,
                "resumed": False,
                "restored": True,
                "job": found.job,
                "variant": found.variant,
                "line": found.vertex,
                "lines": found.vertices,
                "move": None,  # known once planned again (restored_plan, or the resume)
                "moves": None,
                "elapsed_s": 0.0,
                "left_s": found.left_s,
                "completed": 0,
                "pen_up": None,
                "error": (found.message or found.status) if found.status == "failed" else None,
            }
            if record is not None:
                self._status.update(
                    setup=dict(record.setup),
                    plan=record.plan,
                    size_mm=list(record.size_mm),
                    planned_s=record.planned_s,
                    moves=record.moves,
                )
        self.publish()

    def restored_plan(self, job: str, variant: int, move: int, left_s: float) -> None:
        """The restored drawing of ``job``'s ``variant``, planned again: the vertex it stopped
        at in its plan and the planned time left (nothing changes if another drawing is shown
        by now)."""
        with self._lock:
            status = self._status
            shown = (status.get("job"), status.get("variant")) == (job, variant)
            if self._running or not status.get("restored") or not shown:
                return
            status.update(move=move, left_s=left_s)
        self.publish()

    def start(
        self,
        job_id: str,
        variant: int,
        planned: PlannedDrawing,
        state_file: Path,
        *,
        text: str | None = None,
        resume: bool = False,
        new_sheet: bool = False,
        setup: dict[str, Any] | None = None,
    ) -> dict[str, Any]:
        """Start drawing ``planned`` (its G-code ``text``, as ``chitrakar plan -f gcode`` writes
        it) as a session kept in ``state_file`` (with ``resume``, from where it stopped);
        returns the status. ``setup``: the query ``planned`` was planned for
        (:meth:`~chitrakar.web.forms.DrawingSetup.query`), named in the status with its
        digest (``plan``), so that a page shows the plan drawn.

        Raises
        ------
        Conflict
            As :meth:`check` says.
        """
        from ..devices.grbl import PlotControl
        from ..machine import plotter

        self.check(planned)
        text = planned.file_text("gcode") if text is None else text
        lines, seconds, vertex = line_plan_of(planned, text)
        pen_up = plotter.pen_up_lines(planned.config.device.gcode_profile)
        planned_s = float(planned.job.total_time)
        times = planned.job.plan.times
        with self._lock:
            self.check_free()
            # the set-up, kept with the session before it begins: after a restart the drawing
            # is shown, and resumed, on the paper and at the size it was drawn with (a new
            # sheet's once it begins, over the unfinished drawing's: _begun)
            record = PlotSetup.of(planned, text, setup or {})
            if not new_sheet:
                record.write(setup_path(state_file))
            drawing = _Plot(
                job_id,
                variant,
                planned,
                state_file,
                PlotControl(),
                text=text,
                lines=lines,
                pen_up=list(pen_up),
                seconds=seconds,
                vertex=vertex,
                resume=resume,
                new_sheet=new_sheet,
                setup_record=record if new_sheet else None,
            )
            line = 0
            if resume:
                previous = read_state(state_file, PLOT_FORMAT)
                line = 0 if previous is None else min(previous.acknowledged, len(lines))
            status = {
                "state": "sending",
                "paused": False,
                "resumed": resume,
                "job": job_id,
                "variant": variant,
                "line": line,
                "lines": len(lines),
                # as the robot's status counts them (the audience's display draws up to it)
                "move": drawing.move(line),
                "moves": len(times),
                "program": 0,
                "programs": 1,
                "grbl_state": None,
                "elapsed_s": 0.0,
                "left_s": drawing.left_s(line),
                "planned_s": planned_s,
                "size_mm": list(planned.size_mm),
                # the plan drawn: GET .../plan with this query (the display draws its path)
                "setup": dict(setup or {}),
                "plan": planned.digest,
                "completed": 0,
                "pen_up": None,
                "error": None,
            }
            self._launch(drawing, status)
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

    def _run(self, drawing: _Plot) -> None:
        from ..devices.plot_session import plot_session

        started = time.monotonic()
        control = drawing.control

        def progress(done: int, count: int, report: Status | None) -> None:
            # ``done``: the file's lines run to their end (from where the machine is)
            paused = control.paused
            now = time.monotonic()
            with self._lock:
                changed = paused != self._status.get("paused")
            if not changed and done < count and now - self._published < PUBLISH_INTERVAL_S:
                return  # an answer a line: the pages get a few a second
            self._set(
                line=done,
                lines=count,
                move=drawing.move(done),
                program=1,
                paused=paused,
                grbl_state=None if report is None else report.state,
                elapsed_s=now - started,
                left_s=drawing.left_s(done),
            )

        port: GrblPort | None = None
        end: dict[str, Any] = {"paused": False}
        try:
            port = self._open()
            report, _ = plot_session(
                port,
                drawing.lines,
                drawing.text,
                state_file=drawing.state_file,
                pen_up=drawing.pen_up,
                resume=drawing.resume,
                new_sheet=drawing.new_sheet,
                control=control,
                on_progress=progress,
                on_begin=lambda: self._begun(drawing),
                status_interval=self.status_interval,
            )
        except ChitrakarError as exc:  # a refused line, an alarm, a lost port: the state kept
            end.update(state="error", error=str(exc))
        except Exception as exc:
            traceback.print_exc()
            end.update(state="error", error=f"internal error: {type(exc).__name__}: {exc}")
        else:
            if report.stopped:
                end.update(state="stopped", pen_up=True, elapsed_s=report.seconds)
            else:
                end.update(state="done", completed=1, elapsed_s=report.seconds)
        finally:
            if port is not None:
                try:
                    port.close()
                except OSError:
                    pass
        end.setdefault("elapsed_s", time.monotonic() - started)
        session = read_state(drawing.state_file, PLOT_FORMAT)
        count = len(drawing.lines)
        if end["state"] == "done":
            end.update(line=count, lines=count, move=drawing.move(count), left_s=0.0)
        elif session is not None:
            line = min(session.acknowledged, count)
            end.update(line=line, lines=count, move=drawing.move(line), left_s=drawing.left_s(line))
        found = unfinished_of(drawing.job, drawing.variant, session, "plotter")
        self._published = time.monotonic()
        self._ended(
            drawing,
            end,
            session,
            sent=drawing.sent or (found is not None and found.vertex > 0),
            resumed=drawing.resume,
            left_s=None if found is None else drawing.left_s(found.vertex),
        )

    def _begun(self, drawing: _Plot) -> None:
        if drawing.setup_record is not None:
            drawing.setup_record.write(setup_path(drawing.state_file))
        super()._begun(drawing)

    def play(self) -> dict[str, Any]:
        """Start the cycle again (``~``) after a hold."""
        return self._request(lambda drawing: drawing.control.resume())
