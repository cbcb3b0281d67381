"""The Studio's drawing side: planned drawings of variants (cached), and the robot.

A variant is planned with :func:`chitrakar.machine.request.plan_for` once and kept (a 10,000-point
curve takes about half a second); the plan (:class:`~chitrakar.web.planned.PlannedDrawing`) gives
the time estimate, the preview's timing, the URScript, and the sheet coordinates for the plotter
files. Only one drawing is sent at a time: :class:`RobotSender` runs
:func:`chitrakar.devices.session.draw_session` in a thread (a state file per variant, so a stopped
drawing can be resumed), keeps its progress for the page, pauses and plays it, and stops it when
asked (or when the server shuts down: a drawing must not go on unattended by the server that
started it), lifting the pen where it stands. Its :class:`~chitrakar.web.sender.DrawingWatcher`
(the Studio) is told when a drawing's first program goes to the robot (its session's state on disk
first, the sheet marked used before the arm can move) and how it ended, and adds the booth's book
(:mod:`chitrakar.web.queue`) to the status.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
import traceback
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..devices.resume import Resumption, program_ranges
from ..devices.session import MoveProgress, SessionControl
from ..errors import ChitrakarError, ReachabilityError, RobotError
from ..machine.config import DrawingConfig
from ..machine.request import plan_for
from ..machine.urscript import Program
from ..output.export import read_curve
from .feed import StatusFeed
from .jobs import Conflict, at_job_size
from .planned import PlannedDrawing, json_safe
from .queue import read_state
from .sender import DeviceSender, SentDrawing

#: Download formats: name -> (file suffix, media type).
FORMATS = {
    "svg": (".svg", "image/svg+xml"),
    "urscript": (".script", "text/plain; charset=us-ascii"),
    "gcode": (".gcode", "text/plain; charset=us-ascii"),
    "hpgl": (".hpgl", "text/plain; charset=us-ascii"),
    "json": ("-curve.json", "application/json"),
}
NO_ROBOT = (
    "no robot is configured: set [robot] host in the configuration file given to "
    "chitrakar serve --config"
)
#: Seconds between probes of an idle robot's dashboard (is it there, is it safe to draw).
PROBE_INTERVAL_S = 3.0


class PlanCache:
    """Planned drawings of the most recently used variants."""

    def __init__(self, config: DrawingConfig, *, size: int = 16, job_size: bool = True) -> None:
        self.config = config
        self.job_size = job_size  # plan at the job's own size (else the configuration's)
        self._size = size
        self._plans: OrderedDict[tuple[str, int], PlannedDrawing] = OrderedDict()
        self._lock = threading.Lock()
        # one plan at a time: each keeps a core busy, and two requests for the same variant
        # (preview and download) should share one
        self._planning = threading.Lock()

    def get(self, key: tuple[str, int], curve_json: Path) -> PlannedDrawing:
        """The plan of the curve in ``curve_json`` (planned now if not cached).

        Raises
        ------
        ReachabilityError
            The drawing does not fit the sheet (nothing can draw it, not even a plotter).
        """
        with self._planning:
            with self._lock:
                if key in self._plans:
                    self._plans.move_to_end(key)
                    return self._plans[key]
            planned = self._plan(curve_json)
            with self._lock:
                self._plans[key] = planned
                while len(self._plans) > self._size:
                    self._plans.popitem(last=False)
            return planned

    def forget(self, job_id: str) -> None:
        """Drop the plans of a job's variants (the job was deleted)."""
        with self._lock:
            for key in [k for k in self._plans if k[0] == job_id]:
                del self._plans[key]

    def _plan(self, curve_json: Path) -> PlannedDrawing:
        read = read_curve(curve_json, label=curve_json.name)
        curve = read.vertices, read.width, read.height
        # the job's "Size (mm)" unless a size or fit was asked for; its pen for the SVG
        config = at_job_size(self.config, read.doc) if self.job_size else self.config
        pen = read.drawing_mm[1]
        if pen is not None:
            config = dataclasses.replace(
                config, drawing=dataclasses.replace(config.drawing, pen=pen / 1000.0)
            )
        reach_error = None
        try:
            job = plan_for(*curve, config, "urscript")  # the arm's reach checked
        except ReachabilityError as exc:
            # a pose the arm cannot reach: the plotter files and the preview are still useful
            reach_error = str(exc)
            job = plan_for(*curve, config, "svg")
        return PlannedDrawing(job, read.width, read.height, config, reach_error)


def seconds_left(programs: Sequence[Program], vertex: int) -> float:
    """The planned seconds of a drawing from ``vertex`` (the last one drawn) to its end: the
    programs after it, and the share of the one it is in that is still to draw."""
    left = 0.0
    for span, program in zip(program_ranges(programs), programs, strict=True):
        if span.last > vertex:
            to_draw = span.last - max(vertex, span.first - 1)
            left += program.seconds * to_draw / (span.last - span.first + 1)
    return left


@dataclass
class _Drawing(SentDrawing):
    """The drawing under way: what it is, and how its sent programs number in the whole."""

    control: SessionControl  # the base's field: this device's control
    resumption: Resumption | None
    offset: int  # original programs before the first one sent (a resume starts further on)
    expected: list[float]  # the planned seconds of each program sent
    last: tuple[int, float, float] | None = None  # (program, left, elapsed) at the last poll


#: What ``error_kind`` says of a drawing that ended in an error: which side failed.
ERROR_KINDS = {
    "unreachable": "the robot never connected (nothing was sent)",
    "refused": "the robot was reached but did not take the drawing (nothing was drawn)",
    "robot": "the robot reported a problem during the drawing",
    "studio": "the Studio failed (not the robot)",
}


def robot_hold(safety: str, program: str) -> dict[str, str] | None:
    """Why a robot in ``safety`` status, its dashboard's ``programState`` word ``program``,
    takes no drawing while this Studio draws none (``what``: the badge's words, ``why``: the
    operator's), or None: it is ready. The pages offer nothing the robot would refuse.

    >>> robot_hold("PROTECTIVE_STOP", "PAUSED")["what"]
    'in a protective stop'
    >>> robot_hold("NORMAL", "PLAYING")["what"], robot_hold("NORMAL", "STOPPED")
    ('running a program', None)
    """
    from ..devices.ur import ACTIVE_STATES, SAFE_STATES, describe_safety

    if safety not in SAFE_STATES:
        words = describe_safety(safety)
        return {
            "what": f"in a {words}" if "stop" in words else words,
            "why": f"The robot is in a {words}: clear it on the teach pendant. Nothing is "
            "sent to it until then."
            if "stop" in words
            else f"The robot reports {words}: nothing is sent to it until it is normal.",
        }
    if program in ACTIVE_STATES:
        how = "running a" if program == "PLAYING" else "holding a paused"
        return {
            "what": "running a program" if program == "PLAYING" else "holding a paused program",
            "why": f"The robot is {how} program that this Studio is not drawing (another "
            "sender's, or one left by a Studio stopped mid-drawing): stop it on the teach "
            "pendant, or wait for it to end. Nothing is sent to it until then.",
        }
    return None


class RobotSender(DeviceSender[_Drawing]):
    """Sends one drawing at a time to the configured robot, in a background thread.

    Parameters
    ----------
    config : DrawingConfig
        ``[robot]`` host and ports; no host means no robot (every send is refused).
    poll_interval : float
        Seconds between the sender's status polls of the controller.

    Notes
    -----
    While nothing is drawn, :meth:`start_probing` asks the controller's dashboard every few
    seconds what it is doing (``robotmode``, ``safetystatus``, ``programState``), so the page
    says "unreachable" when nothing answers, and why the robot takes nothing (``hold``: a
    protective stop, a program running) rather than "ready": ``reachable`` (None until the
    first probe), ``robot_mode``, ``safety``, ``program_state``, ``hold`` and ``probe_error``
    in :meth:`status`.

    The status numbers the programs of the whole drawing (``program`` of ``programs``, and
    ``completed``), a resume's too: :class:`~chitrakar.devices.session.MoveProgress` numbers the
    programs sent, which a resume starts further on. ``paused`` is true while the Studio has
    paused the drawing, and while the robot holds it paused by other means (its pendant, another
    dashboard client: the time left the sender reports then stands still), ``paused_by``
    ``"studio"`` or ``"robot"``.

    :meth:`stop` is the dashboard's ``stop``, then the pen lifted where it stands;
    :meth:`pause` and :meth:`play` are the dashboard's ``pause`` and ``play``, at the next poll.
    """

    kind = "robot"
    thread_name = "chitrakar-send"

    def __init__(self, config: DrawingConfig, *, poll_interval: float = 0.2) -> None:
        super().__init__(config, StatusFeed())
        self.host = config.robot.host
        self.port = config.robot.port
        self.dashboard_port = config.robot.dashboard_port
        self.poll_interval = poll_interval
        # what the probe found: nothing yet (every key there, as each probe gives them)
        self._probe: dict[str, Any] = {
            "reachable": None,
            "robot_mode": None,
            "safety": None,
            "program_state": None,
            "hold": None,
            "probe_error": None,
        }
        self._closing = threading.Event()
        self._prober: threading.Thread | None = None
        #: whether the pushed status is the robot's (the Studio's plotter takes the feed while
        #: it draws: :class:`chitrakar.web.plotter.PlotterSender`)
        self.on_feed: Callable[[], bool] = lambda: True
        self.feed.publish(self.status())

    @property
    def configured(self) -> bool:
        return bool(self.host)

    def status(self) -> dict[str, Any]:
        """What the robot is doing: ``state`` idle, sending, stopping, done, stopped or error,
        with the probe's findings and the watcher's book."""
        with self._lock:
            status = {**self._probe, **self._status}
        out = {
            "configured": self.configured,
            "kind": self.kind,
            "device": self.config.robot.model,
            "host": self.host or None,
            **status,
        }
        if self.watcher is not None:
            out.update(self.watcher.book_status(out, device=self.kind))
        return out

    def start_probing(self, interval: float = PROBE_INTERVAL_S) -> None:
        """Probe the robot now and then every ``interval`` seconds while nothing is drawn (in a
        thread, until :meth:`close`); nothing when no robot is configured."""
        if not self.configured or self._prober is not None:
            return

        def loop() -> None:
            while not self._closing.is_set():
                if not self.drawing_now():
                    self.probe()
                self._closing.wait(interval)

        self._prober = threading.Thread(target=loop, name="chitrakar-probe", daemon=True)
        self._prober.start()

    def probe(self) -> dict[str, Any]:
        """Ask the dashboard for the robot's mode, safety status and program state once; the
        result is in :meth:`status` (and pushed to the pages), with ``hold``: why the robot
        takes no drawing now (a protective stop, a program running that this Studio does not
        draw: another sender's, or one left running by a Studio killed mid-drawing), or None."""
        from ..devices.ur import Dashboard

        found: dict[str, Any]
        try:
            with Dashboard(self.host, self.dashboard_port, timeout=2.0) as dashboard:
                mode = dashboard.query("robotmode")
                safety = dashboard.query("safetystatus")
                program = dashboard.query("programState")
        except (OSError, ChitrakarError) as exc:  # the error names the address and the cause
            found = {
                "reachable": False,
                "robot_mode": None,
                "safety": None,
                "program_state": None,
                "hold": None,
                "probe_error": str(exc),
            }
        else:
            safety = safety.partition(":")[2].strip() or safety
            program = program.split(" ", 1)[0].upper()
            found = {
                "reachable": True,
                "robot_mode": mode.partition(":")[2].strip() or mode,
                "safety": safety,
                "program_state": program,
                "hold": robot_hold(safety, program),
                "probe_error": None,
            }
        with self._lock:
            self._probe = found
        self.publish()
        return found

    def _pages_follow(self) -> bool:
        # not while the pages follow the plotter
        return self.on_feed()

    def _as_status(self, fields: dict[str, Any]) -> dict[str, Any]:
        # the plan's numbers are numpy's, and may not be finite: the status goes out as JSON
        return {k: json_safe(v) for k, v in fields.items()}

    def check_drawable(self, planned: PlannedDrawing) -> None:
        """Refuse a drawing this robot cannot draw (:class:`Conflict`): no robot is
        configured, it is planned for a plotter, or the arm cannot reach it."""
        if not self.configured:
            raise Conflict(NO_ROBOT)
        if planned.config.device.is_plotter:
            raise Conflict(f"this drawing is planned for the {planned.config.device.label}")
        if planned.reach_error is not None:
            raise Conflict(f"the robot cannot draw this: {planned.reach_error}")

    def start(
        self,
        job_id: str,
        variant: int,
        planned: PlannedDrawing,
        state_file: Path,
        *,
        resumption: Resumption | None = None,
        new_sheet: bool = False,
        setup: dict[str, Any] | None = None,
    ) -> dict[str, Any]:
        """Start drawing ``planned`` as a session kept in ``state_file`` (with ``resumption``,
        :func:`~chitrakar.devices.resume.plan_resume`'s: go on from its vertex; with
        ``new_sheet``, from its start over an unfinished session there, which is replaced once
        the first program goes); returns the status. ``setup``: the query ``planned`` was
        planned for
        (:meth:`~chitrakar.web.forms.DrawingSetup.query`; none: the configured set-up), named
        in the status with its digest (``plan``), so that a page shows the plan drawn.

        Raises
        ------
        Conflict
            No robot is configured, the robot cannot reach the drawing, or it is drawing.
        """
        self.check_drawable(planned)
        programs = planned.job.programs
        expected = [p.seconds for p in programs] if resumption is None else resumption.seconds
        vertices = program_ranges(programs)[-1].last
        with self._lock:
            self.check_free()
            drawing = _Drawing(
                job_id,
                variant,
                planned,
                state_file,
                SessionControl(),
                resumption=resumption,
                offset=0 if resumption is None else resumption.first,
                expected=list(expected),
                new_sheet=new_sheet,
            )
            status = {
                "state": "sending",
                "paused": False,
                "paused_by": None,
                "resumed": resumption is not None,
                "resume_note": None,
                "move": 0 if resumption is None else resumption.vertex,
                "moves": vertices,
                "job": job_id,
                "variant": variant,
                "program": 0,
                "programs": len(programs),
                "completed": drawing.offset,
                "elapsed_s": 0.0,
                "left_s": json_safe(math.fsum(expected)),
                # the whole drawing's, resumed or not (as the plotter's status and the plan
                # say it); what is still to draw is left_s
                "planned_s": json_safe(math.fsum(p.seconds for p in programs)),
                "size_mm": list(planned.size_mm),
                # the plan drawn: GET .../plan with this query (the display draws its path)
                "setup": dict(setup or {}),
                "plan": planned.digest,
                "error": None,
                "error_kind": None,
            }
            self._launch(drawing, status)
        self.publish()
        return self.status()

    def _run(self, drawing: _Drawing) -> None:
        from ..devices.send import SendOptions
        from ..devices.session import draw_session

        programs = drawing.planned.job.programs
        started = time.monotonic()
        end: dict[str, Any] = {"paused": False, "paused_by": None}

        def resuming(plan: Resumption) -> None:
            # where the arm was found (or why not): what is sent, and how it numbers
            drawing.resumption, drawing.offset = plan, plan.first
            drawing.expected = list(plan.seconds)
            self._set(
                move=plan.vertex,
                completed=plan.first,
                left_s=math.fsum(plan.seconds),
                resume_note=plan.note,
            )

        try:
            report, state = draw_session(
                programs,
                drawing.planned.job.script,
                self.host,
                self.config,
                state_file=drawing.state_file,
                options=SendOptions(
                    port=self.port,
                    dashboard_port=self.dashboard_port,
                    poll_interval=self.poll_interval,
                ),
                resume=drawing.resumption or False,
                new_sheet=drawing.new_sheet,
                control=drawing.control,
                on_progress=lambda p: self._progress(drawing, p),
                on_begin=lambda: self._begun(drawing),
                on_resume=resuming,
            )
        except RobotError as exc:
            if drawing.sent:
                kind = "robot"
            else:  # which side failed: is the robot there at all?
                kind = "refused" if self.probe()["reachable"] else "unreachable"
            end.update(state="error", error=str(exc), error_kind=kind)
        except ChitrakarError as exc:  # the session's state file, the resumed programs' check
            end.update(state="error", error=str(exc), error_kind="studio")
        except Exception as exc:
            traceback.print_exc()
            end.update(
                state="error",
                error=f"internal error: {type(exc).__name__}: {exc}",
                error_kind="studio",
            )
        else:
            end.update(
                state="stopped" if report.stopped else "done",
                completed=drawing.offset + report.completed,
                elapsed_s=report.seconds,
                move=state.acknowledged,
                moves=state.vertices,
            )
        end.setdefault("elapsed_s", time.monotonic() - started)
        session = read_state(drawing.state_file)
        if end["state"] != "done" and session is not None:
            end.update(
                move=session.acknowledged,
                left_s=seconds_left(programs, session.acknowledged),
            )
        elif end["state"] == "done":
            end.update(left_s=0.0, completed=len(programs))
        self._ended(
            drawing, end, session, sent=drawing.sent, resumed=drawing.resumption is not None
        )

    def _progress(self, drawing: _Drawing, p: MoveProgress) -> None:
        # held: the time left stands still between two polls of the same program (send_programs
        # holds it while the controller says PAUSED), short of the later programs' planned
        # time (where it also stands once a program takes longer than planned)
        # (the session numbers the programs in the whole drawing; expected: the ones sent)
        sent = p.program - drawing.offset
        last, drawing.last = drawing.last, (p.program, p.left, p.elapsed)
        held = (
            last is not None
            and last[0] == p.program
            and p.elapsed > last[2]
            and abs(p.left - last[1]) < 1e-6
            and p.left > math.fsum(drawing.expected[sent + 1 :]) + 1e-6
        )
        paused = drawing.control.paused or held
        self._set(
            program=p.program + 1,
            programs=p.programs,
            completed=p.program,  # those before the one under way
            elapsed_s=p.elapsed,
            left_s=p.left,
            move=p.move,
            moves=p.moves,
            paused=paused,
            paused_by=("studio" if drawing.control.paused else "robot") if paused else None,
        )

    def play(self) -> dict[str, Any]:
        """Continue a paused drawing (the dashboard ``play``) at the next poll."""
        return self._request(lambda drawing: drawing.control.play())

    def close(self, timeout: float = 15.0) -> None:
        """Stop probing and any drawing, and wait for the sender to finish; end the pages'
        streams."""
        self._closing.set()
        super().close(timeout)
        self.feed.close()
