"""What the Studio's routes share: the configuration, the job store, the plans, the robot and
its book (the queue, the jobs drawn, the sheet, the unfinished drawings).

One :class:`Studio` per application, kept in ``app.state.studio``; a route asks for it with a
parameter typed :data:`StudioDep`.

The booth's rules for the robot and for the Studio's GRBL plotter (each refusal a
:class:`~chitrakar.web.jobs.Conflict`, 409; each device has its own sheet and its own session
state files, ``draw.session.json`` and ``plot.session.json`` in the variant's folder):

* a fresh drawing (from its first vertex) is refused over an unfinished drawing of the same
  variant on that device (naming the vertex, or the plotter's G-code line, it stopped at), of
  a job drawn already (on either device), or over a used sheet (the last drawing's, finished
  or not, is on that device), unless the request says ``new_sheet``: the operator has put in
  a new sheet;
* a resume needs something drawn (a vertex, or a line, acknowledged) and the session's own
  plan;
* one drawing at a time, on either device;
* while jobs wait in the (robot's) queue, only the next one is drawn on the robot; "Sheet
  ready" draws it, on the new sheet the operator has put in;
* a job queued or being drawn is neither deleted nor chosen again.
"""

from __future__ import annotations

import contextvars
import dataclasses
import json
import logging
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

from fastapi import Depends, Request

from ..devices.resume import Resumption, plan_resume
from ..devices.session_state import (
    PLOT_FORMAT,
    SessionError,
    SessionState,
    load_state,
    script_digest,
)
from ..errors import ChitrakarError, ConfigError, ParameterError
from ..machine.config import DrawingConfig, device_presets
from ..machine.request import DrawingRequest, request_config
from .forms import DrawingSetup
from .jobs import Conflict, NotFound
from .planned import PlannedDrawing
from .plotter import PlotSetup, PlotterSender, line_plan_of, setup_path
from .queue import (
    STATE_FORMATS,
    STATE_NAMES,
    Queued,
    RobotBook,
    Unfinished,
    read_state,
    unfinished_of,
)
from .robot import NO_ROBOT, PlanCache, RobotSender, seconds_left
from .runner import now
from .sender import Ending
from .store import JobStore

#: Plans for other devices or papers than the configured ones: this many set-ups are kept.
DEVICE_PLANS_KEPT = 8
_CONFIGURED = DrawingSetup()
log = logging.getLogger("chitrakar.web")
NO_PLOTTER_TAIL = "a GRBL plotter is drawn on when [plotter] port is configured"
#: True while a device's status is made to go inside the other's (it carries not the first).
_OTHER_DEVICE: contextvars.ContextVar[bool] = contextvars.ContextVar("other_device", default=False)
#: What a device's session counts (the robot's vertices, the plotter's G-code lines).
_UNITS = {"robot": "vertex", "plotter": "line"}


@dataclass
class Studio:
    """The state of one Studio application (see :func:`chitrakar.web.create_app`)."""

    config: DrawingConfig
    config_path: Path | None
    camera: str | None
    camera_label: str | None
    store: JobStore
    robot: RobotSender
    plans: PlanCache
    plotter: PlotterSender
    device_names: list[str] = field(default_factory=lambda: list(device_presets()))
    device_plans: dict[tuple[object, ...], PlanCache] = field(default_factory=dict)
    # one at a time: a drawing started, a choice made, a job deleted or queued (each checks
    # the others)
    _drawing_lock: threading.Lock = field(default_factory=threading.Lock, init=False, repr=False)
    #: the queue, the jobs drawn, the sheets on the robot and the plotter (DATA/queue.json)
    #: and the drawings left unfinished on each (their state files, read at start)
    book: RobotBook = field(init=False, repr=False)
    _planner: threading.Thread | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        # one status on the pages: the robot's, unless the plotter draws (or is all there is)
        self.robot.on_feed = lambda: not self.plotter.holds_feed
        if self.plotter.configured and not self.robot.configured:
            self.plotter.take_feed()
        self.book = RobotBook(self.store.root.parent / "queue.json")
        self.robot.watcher = self
        self.plotter.watcher = self
        # the pages follow one of them (robot.on_feed and plotter.holds_feed: always one): the
        # other's changes (the robot's queue and probe, the plotter's book) are pushed in the
        # status of the one they follow, which carries the other's
        self.robot.publish_followed = self.plotter.publish
        self.plotter.publish_followed = self.robot.publish
        self._read_sessions()
        self._restore_plotter()
        if self.book.all_unfinished(None):  # their time left, planned in a thread
            self._planner = threading.Thread(
                target=self._plan_unfinished, name="chitrakar-unfinished", daemon=True
            )
            self._planner.start()
        self.robot.publish()

    def _restore_plotter(self) -> None:
        """After a restart, the plotter's latest unfinished drawing is shown stopped where it
        stopped (to be resumed); the pages follow the plotter if it drew last."""
        if not self.plotter.configured:
            return
        plotted = self.book.all_unfinished("plotter")
        if not plotted:
            return
        latest = max(plotted, key=lambda u: u.updated)
        state_file = self._state_file(latest.job, latest.variant, "plotter")
        record = PlotSetup.read(setup_path(state_file), read_state(state_file, PLOT_FORMAT))
        self.plotter.restore(latest, record)
        robot = [u.updated for u in self.book.all_unfinished("robot")]
        if not self.robot.configured or not robot or latest.updated > max(robot):
            self.plotter.take_feed()

    # -- the robot's book, at start and as drawings go --------------------------------------

    def _read_sessions(self) -> None:
        """Read every variant's session state: the jobs drawn, the drawings left unfinished
        (their time left is planned in a thread, :meth:`_plan_unfinished`); drop the queued
        jobs gone or chosen otherwise."""
        for device, name in STATE_NAMES.items():
            jobs = sorted({p.parent.parent.name for p in self.store.root.glob(f"*/*/{name}")})
            for job_id in jobs:
                try:
                    variants = [v["index"] for v in self.store.get(job_id)["variants"]]
                except NotFound:
                    continue  # not a job the store lists (skipped as damaged)
                for variant in variants:
                    try:
                        path = self.store.variant_dir(job_id, variant) / name
                    except ChitrakarError:
                        continue
                    self._read_session(job_id, variant, path, device)
        wanted: dict[str, int | None] = {}
        for entry in self.book.queue():
            try:
                wanted[entry.job] = self.store.chosen(entry.job)
            except NotFound:
                pass
        for entry in self.book.keep(wanted):
            log.warning(
                "job %s left the drawing queue: it is gone, or variant %d is no longer chosen",
                entry.job,
                entry.variant,
            )
        for device in STATE_NAMES:
            sheet = self.book.sheet(device)
            if sheet is not None and sheet["state"] == "drawing":  # the server stopped in it
                self.book.set_sheet(sheet["job"], sheet["variant"], "unfinished", device)

    def _read_session(self, job_id: str, variant: int, path: Path, device: str) -> None:
        if not path.exists():
            return
        state = read_state(path, STATE_FORMATS[device])
        if state is None:  # damaged: the sheet may be drawn on; only a new sheet goes on
            damaged = Unfinished(job_id, variant, "damaged", 0, 0, problem="its state is damaged")
            self.book.set_unfinished(job_id, variant, damaged, device)
        elif state.status == "done" and self.book.drawn(job_id) is None:
            self.book.mark_drawn(job_id, variant, now())
        else:
            found = unfinished_of(job_id, variant, state, device)
            if found is not None and device == "plotter":
                found = self._with_setup(found, PlotSetup.read(setup_path(path), state))
            self.book.set_unfinished(job_id, variant, found, device)

    def _with_setup(self, found: Unfinished, record: PlotSetup | None) -> Unfinished:
        """The plotter's unfinished drawing with the set-up it was planned for (none kept:
        as it is), and why it cannot be resumed when the Studio's plotter is another device
        now."""
        if record is None:
            return found
        problem = found.problem
        if problem is None and self.plotter.configured and record.device != self.plotter.device:
            problem = self._other_plotter(record)
        return dataclasses.replace(found, setup=record.setup, plan=record.plan, problem=problem)

    def _other_plotter(self, record: PlotSetup) -> str:
        return (
            f"it was plotted at {record.words()} ({record.device}), and the Studio's plotter is "
            f"the {self.plotter.device_label} ({self.plotter.device or 'none'}) now"
        )

    def _plan_unfinished(self) -> None:
        """The time left of each unfinished drawing read at start, and whether it can still be
        resumed as planned now (one at a time: each plan keeps a core busy)."""
        for found in self.book.all_unfinished():
            if found.left_s is not None or found.problem is not None:
                continue
            try:
                drawing = self.planned(found.job, found.variant)
                state = read_state(self._state_file(found.job, found.variant))
            except ChitrakarError as exc:  # deleted meanwhile, or it cannot be planned now
                self.book.planned_left(found.job, found.variant, None, str(exc))
                continue
            problem = None
            if not drawing.job.programs:
                problem = f"the robot cannot draw it now: {drawing.reach_error}"
            elif state is None or state.script_sha256 != script_digest(drawing.job.script):
                problem = "it was planned otherwise (the configuration changed since)"
            left = seconds_left(drawing.job.programs, found.vertex) if problem is None else None
            self.book.planned_left(found.job, found.variant, left, problem)
            self.robot.publish()
        for found in self.book.all_unfinished("plotter"):
            if found.left_s is None and found.problem is None and found.setup is not None:
                self._plan_plotted(found)

    def _plan_plotted(self, found: Unfinished) -> None:
        """The plotter's unfinished drawing planned again with its own set-up: the time left,
        and the vertex it stopped at (the restored status's ``move``); or why it cannot be
        resumed (it plans otherwise now)."""
        state_file = self._state_file(found.job, found.variant, "plotter")
        state = read_state(state_file, PLOT_FORMAT)
        record = PlotSetup.read(setup_path(state_file), state)
        if state is None or record is None:
            return
        problem, left, move = None, None, None
        try:
            drawing = self.planned(found.job, found.variant, DrawingSetup(**record.setup))
            text = drawing.file_text("gcode")
        except (ChitrakarError, ValueError) as exc:  # deleted meanwhile, or it cannot be planned
            problem = f"it cannot be planned as it was drawn now: {exc}"
        else:
            if drawing.digest != record.plan or script_digest(text) != state.script_sha256:
                problem = "it was planned otherwise (the configuration changed since)"
            else:
                lines, seconds, vertex = line_plan_of(drawing, text)
                line = min(found.vertex, len(lines))
                left = max(0.0, sum(seconds[line:]))
                move = vertex[line - 1] if line > 0 else 0
        self.book.planned_left(found.job, found.variant, left, problem, "plotter")
        if move is not None and left is not None:
            self.plotter.restored_plan(found.job, found.variant, move, left)
        self.plotter.publish()

    def book_status(self, status: dict[str, Any], device: str = "robot") -> dict[str, Any]:
        """The book as every page is shown it, added to the ``status`` of ``device`` (the
        robot's, or the plotter's: its unfinished drawings and its sheet); ``names``: the name
        of each job it mentions (the device's latest drawing's too)."""
        under_way = None
        if status.get("state") in ("sending", "stopping"):
            under_way = (str(status["job"]), int(status["variant"]))
        book = self.book.public(under_way, device)
        mentioned = {q["job"] for q in book["queue"]} | {u["job"] for u in book["unfinished"]}
        mentioned |= {status.get("job"), (book["sheet"] or {}).get("job")}
        book["names"] = {job: self._name(job) for job in mentioned if isinstance(job, str)}
        # the pages follow one device at a time: the other's own status (the robot's queue,
        # sheet and hold; the plotter's unfinished drawings, sheet and jobs drawn) goes with
        # it, so that both stay shown and served (once: not the other's other)
        other = self.plotter if device == "robot" else self.robot
        if other.configured and not _OTHER_DEVICE.get():
            token = _OTHER_DEVICE.set(True)
            try:
                book[other.kind] = other.status()
            finally:
                _OTHER_DEVICE.reset(token)
        return book

    def _name(self, job_id: str) -> str:
        """What the job is called on the page: its name, else its photo's."""
        try:
            job = self.store.get(job_id)
        except NotFound:
            return job_id[:8]
        return str(job.get("name") or job.get("photo_name") or job_id[:8])

    def drawing_sent(
        self, job: str, variant: int, device: str = "robot", *, new_sheet: bool = False
    ) -> None:
        """Its first program goes to the robot next (its first line to the plotter), its
        session's state on disk: the device's sheet holds this drawing now, on the robot its
        turn has come (it leaves the queue), and with ``new_sheet`` its session is this one (a
        drawing of it left unfinished, now drawn over on a new sheet, is no longer)."""
        if device == "robot":
            self.book.remove(job)
        if new_sheet:
            self.book.set_unfinished(job, variant, None, device)
        self.book.set_sheet(job, variant, "drawing", device)

    def drawing_ended(self, ending: Ending) -> None:
        """Mark the job drawn, or its drawing unfinished (where, and the time left)."""
        job, variant, session = ending.job, ending.variant, ending.session
        device = ending.device
        if session is not None and session.status == "done":
            self.book.set_unfinished(job, variant, None, device)
            self.book.mark_drawn(job, variant, now())
            self.book.set_sheet(job, variant, "drawn", device)
            return
        if not ending.sent and not ending.resumed:
            # nothing went to the device: a state this attempt wrote (its sheet could not be
            # marked used) records nothing drawn
            if session is not None and session.acknowledged == 0 and session.completed == 0:
                ending.state_file.unlink(missing_ok=True)
                if device == "plotter":
                    setup_path(ending.state_file).unlink(missing_ok=True)
                self.book.set_unfinished(job, variant, None, device)
            # else the state file is as it was, and so is the book: a drawing of it left
            # unfinished stays so when its start on a new sheet never began
            return
        found = unfinished_of(job, variant, session, device)
        if found is not None:
            left = ending.left_s
            if left is None:
                left = seconds_left(ending.planned.job.programs, found.vertex)
            found = dataclasses.replace(found, left_s=left)
            if device == "plotter":
                found = self._with_setup(
                    found, PlotSetup.read(setup_path(ending.state_file), session)
                )
        self.book.set_unfinished(job, variant, found, device)
        if ending.sent:
            self.book.set_sheet(job, variant, "unfinished", device)

    # -- drawing, queueing -------------------------------------------------------------------

    def sender_for(self, setup: DrawingSetup = _CONFIGURED) -> RobotSender | PlotterSender:
        """What draws a plan for ``setup``'s device (none named: the configured one): the robot
        for the robot, the plotter for the plotter's own device; nothing else is drawn here.

        Raises
        ------
        Conflict
            That device is not one the Studio draws on (not configured, another plotter, a
            plotter that takes files only).
        """
        name = setup.device or self.config.device.name
        preset = device_presets().get(name)
        if preset is None:
            raise ParameterError(
                f"no device {name[:30]!r}; choose from {', '.join(self.device_names)}"
            )
        if preset["kind"] == "robot":
            if not self.robot.configured:
                raise Conflict(NO_ROBOT)
            return self.robot
        label = preset.get("label", name)
        if not self.plotter.configured:
            raise Conflict(f"the Studio draws on no {label}: download its file ({NO_PLOTTER_TAIL})")
        if name != self.plotter.device:
            raise Conflict(
                f"the Studio draws on no {label}: its plotter is the {self.plotter.device_label} "
                f"at {self.plotter.port} (choose that device to send to it)"
            )
        return self.plotter

    def status(self) -> dict[str, Any]:
        """The status the pages show: the device drawing, or the one that drew last."""
        return self.plotter.status() if self.plotter.holds_feed else self.robot.status()

    def drawer(self) -> RobotSender | PlotterSender:
        """Where a stop, pause or play goes: the device drawing now (else the one shown)."""
        if self.plotter.drawing_now():
            return self.plotter
        if self.robot.drawing_now():
            return self.robot
        return self.plotter if self.plotter.holds_feed else self.robot

    def send(
        self,
        job_id: str,
        variant: int,
        digest: str,
        *,
        setup: DrawingSetup = _CONFIGURED,
        resume: bool = False,
        new_sheet: bool = False,
        sheet_seen: int | None = None,
    ) -> dict[str, Any]:
        """Draw variant ``variant`` of the job on the device of ``setup`` (the robot, or the
        plotter), if it is still the chosen one and its plan for that device is still the one
        whose ``digest`` the page showed; returns the device's status.
        With ``resume``, go on from where its unfinished drawing stopped; else draw it from the
        start, which over a used sheet, a drawing of it left unfinished or a job drawn already
        needs ``new_sheet`` (the operator's word that a new sheet is in), given for the sheet
        numbered ``sheet_seen`` (the book's ``n``, 0: a fresh one; None: not checked): the
        sheet that confirmation was about, not one drawn on since.

        Raises
        ------
        NotFound
            No such job (deleted meanwhile) or variant.
        Conflict
            The Studio does not draw on that device (:meth:`sender_for`), another variant is
            chosen now (another tab chose it), the plan changed, no variant is chosen, the
            device is busy (:meth:`RobotSender.start`, :meth:`PlotterSender.start`), the
            booth's rules refuse it (see the module), or the resume cannot be made.
        """
        sender = self.sender_for(setup)
        drawing = self.planned(job_id, variant, setup)  # outside the lock: it may take a second
        if isinstance(sender, PlotterSender):
            text = drawing.file_text("gcode")  # outside the lock too
            with self._drawing_lock:
                self._check_shown(job_id, variant, drawing, digest)
                if new_sheet and not resume:
                    self._check_sheet_seen(sheet_seen, "plotter")
                return self._plot(job_id, variant, drawing, text, resume, new_sheet, setup)
        with self._drawing_lock:
            self._check_shown(job_id, variant, drawing, digest)
            if new_sheet and not resume:
                self._check_sheet_seen(sheet_seen)
            if self.plotter.drawing_now():
                raise Conflict("the plotter is drawing: one drawing at a time")
            self.robot.check_drawable(drawing)
            self.robot.check_free()
            state_file = self._state_file(job_id, variant)
            if resume:
                resumption = self._resumption(job_id, variant, drawing, state_file)
                return self._start(
                    job_id, variant, drawing, state_file, resumption=resumption, setup=setup
                )
            self._check_turn(job_id)
            if not new_sheet:
                self._check_fresh(job_id, variant)
                self._check_sheet()
            return self._start(
                job_id, variant, drawing, state_file, new_sheet=new_sheet, setup=setup
            )

    def _plot(
        self,
        job_id: str,
        variant: int,
        drawing: PlannedDrawing,
        text: str,
        resume: bool,
        new_sheet: bool,
        setup: DrawingSetup,
    ) -> dict[str, Any]:
        """Start the plotter's drawing of ``drawing`` (G-code ``text``, planned for
        ``setup``) under the booth's rules, as the robot's (call with the drawing lock held)."""
        if self.robot.drawing_now():
            raise Conflict("the robot is drawing: one drawing at a time")
        self.plotter.check(drawing)
        state_file = self._state_file(job_id, variant, "plotter")
        if resume:
            state = read_state(state_file, PLOT_FORMAT)
            self._check_resumable(job_id, variant, state)
            record = PlotSetup.read(setup_path(state_file), state)
            if record is not None:
                self._check_plotted_setup(job_id, variant, record, drawing)
            try:
                load_state(state_file, text, format=PLOT_FORMAT)
            except SessionError as exc:
                raise Conflict(f"cannot resume: {exc}") from None
        elif not new_sheet:
            self._check_fresh(job_id, variant, "plotter")
            self._check_sheet("plotter")
        # as the robot's: the book changes once the plotter takes the first line
        return self.plotter.start(
            job_id,
            variant,
            drawing,
            state_file,
            text=text,
            resume=resume,
            new_sheet=new_sheet,
            setup=setup.query(),
        )

    def check_plotter_resume(self, job_id: str, variant: int, setup: DrawingSetup) -> None:
        """A resume of a drawing left unfinished on the plotter goes on on the device it was
        drawn on (before the device ``setup`` names is checked: the Studio's plotter may be
        another since).

        Raises
        ------
        Conflict
            The variant's plotter drawing was planned for another plotter than the Studio's
            (its set-up kept, :class:`~chitrakar.web.plotter.PlotSetup`).
        """
        name = setup.device or self.config.device.name
        preset = device_presets().get(name)
        if preset is None or preset["kind"] == "robot":
            return  # not the plotter's (an unknown device is refused by name after this)
        try:
            state_file = self._state_file(job_id, variant, "plotter")
        except ChitrakarError:
            return  # no such job or variant: said so after this
        record = PlotSetup.read(setup_path(state_file), read_state(state_file, PLOT_FORMAT))
        if record is not None and record.device != self.plotter.device:
            raise Conflict(self._cannot_resume(job_id, variant, self._other_plotter(record)))

    @staticmethod
    def _cannot_resume(job_id: str, variant: int, why: str) -> str:
        return (
            f"cannot resume variant {variant} of job {job_id[:8]} on the plotter: {why}; it is "
            "resumed on the same device, paper and size only: draw it again from the start "
            "on a new sheet (new_sheet: true)"
        )

    def _check_plotted_setup(
        self, job_id: str, variant: int, record: PlotSetup, drawing: PlannedDrawing
    ) -> None:
        """A resume on the plotter is of the plan its drawing was made with: the same device,
        paper, orientation and size (its digest), the set-up its record names."""
        if record.device != self.plotter.device:
            raise Conflict(self._cannot_resume(job_id, variant, self._other_plotter(record)))
        if drawing.digest != record.plan:
            asked = PlotSetup.of(drawing, "", {})
            raise Conflict(
                f"cannot resume variant {variant} of job {job_id[:8]} with this set-up "
                f"({asked.words()}): it was plotted at {record.words()} and is resumed only "
                "so: resume it with that set-up (its unfinished drawing names it: setup "
                f"{json.dumps(record.setup)})"
            )

    def enqueue(
        self, job_id: str, variant: int, digest: str, *, new_sheet: bool = False
    ) -> dict[str, Any]:
        """Queue the job's chosen variant for drawing (last); returns the robot's status. It is
        drawn when its turn comes and the operator says "Sheet ready" (:meth:`sheet_ready`).

        Raises
        ------
        Conflict
            As :meth:`send`; or the job is queued already or being drawn; or it was drawn
            already, or a drawing of it is unfinished, without ``new_sheet``.
        """
        drawing = self.planned(job_id, variant)
        with self._drawing_lock:
            self._check_shown(job_id, variant, drawing, digest)
            self.robot.check_drawable(drawing)
            place = self.book.position(job_id)
            if place is not None:
                raise Conflict(f"job {job_id[:8]} is in the drawing queue already (number {place})")
            if self.robot.drawing(job_id) is not None:
                raise Conflict(f"the robot is drawing job {job_id[:8]} now")
            if not new_sheet:
                self._check_fresh(job_id, variant)
            self.book.add(Queued(job_id, variant, drawing.digest, self._name(job_id), now()))
        self.robot.publish()
        return self.robot.status()

    def leave_queue(self, job_id: str) -> dict[str, Any]:
        """Take the job out of the drawing queue; returns the robot's status.

        Raises
        ------
        NotFound
            No such job, or it is not in the queue.
        """
        with self._drawing_lock:
            self.store.chosen(job_id)  # NotFound for no such job
            if self.book.remove(job_id) is None:
                raise NotFound(f"job {job_id[:8]} is not in the drawing queue")
        self.robot.publish()
        return self.robot.status()

    def sheet_ready(
        self, job_id: str, variant: int, sheet_seen: int | None = None
    ) -> dict[str, Any]:
        """The operator has put in a new sheet: draw the next job in the queue, which must be
        ``job_id``'s ``variant`` (what the page showed as next), in place of the sheet numbered
        ``sheet_seen`` (as :meth:`send`'s); returns the robot's status.

        Raises
        ------
        Conflict
            Nothing waits, the next one is another, the robot is busy, or its plan changed
            since it was queued (queue it again).
        """
        head = self._head(job_id, variant)
        drawing = self.planned(job_id, variant)
        with self._drawing_lock:
            head = self._head(job_id, variant)
            self._check_sheet_seen(sheet_seen)
            self.robot.check_drawable(drawing)
            self.robot.check_free()
            if self.store.chosen(job_id) != variant or drawing.digest != head.plan:
                raise Conflict(
                    f"the plan of job {job_id[:8]} changed since it was queued: take it out of "
                    "the queue and queue it again"
                )
            state_file = self._state_file(job_id, variant)
            return self._start(job_id, variant, drawing, state_file, new_sheet=True)

    def _head(self, job_id: str, variant: int) -> Queued:
        head = self.book.head()
        if head is None:
            raise Conflict("nothing waits in the drawing queue")
        if (head.job, head.variant) != (job_id, variant):
            raise Conflict(
                f"the next in the queue is {head.name} (job {head.job[:8]}, variant "
                f"{head.variant}), not job {job_id[:8]} variant {variant}: look again"
            )
        return head

    def _start(
        self,
        job_id: str,
        variant: int,
        drawing: PlannedDrawing,
        state_file: Path,
        *,
        resumption: Resumption | None = None,
        new_sheet: bool = False,
        setup: DrawingSetup = _CONFIGURED,
    ) -> dict[str, Any]:
        """Start the drawing, planned for ``setup`` (checked: call with the drawing lock
        held). The book is changed only once its first program goes to the robot
        (:meth:`drawing_sent`): a robot that takes nothing (unreachable, in a protective stop,
        running a program) leaves the queue, the sheet and an unfinished drawing as they were."""
        if self.plotter.drawing_now():
            raise Conflict("the plotter is drawing: one drawing at a time")
        self.robot.start(
            job_id,
            variant,
            drawing,
            state_file,
            resumption=resumption,
            new_sheet=new_sheet,
            setup=setup.query(),
        )
        if self.plotter.holds_feed:  # the pages follow the robot from here
            self.plotter.holds_feed = False
        self.robot.publish()
        return self.robot.status()

    def _check_shown(self, job_id: str, variant: int, drawing: PlannedDrawing, digest: str) -> None:
        chosen = self.store.chosen(job_id)  # NotFound once deleted
        if chosen is None:
            raise Conflict("choose a variant first")
        if chosen != variant:
            raise Conflict(
                f"variant {variant} is no longer the chosen one (variant {chosen} is, "
                "chosen meanwhile, perhaps in another tab): look at it again before sending"
            )
        if drawing.digest != digest:
            raise Conflict(
                f"the plan of variant {variant} is not the one shown (it changed): look "
                "at it again before sending"
            )

    def _check_sheet_seen(self, sheet_seen: int | None, device: str = "robot") -> None:
        """A new sheet's word is for the sheet it was given about: another drawing begun on
        the device since (another tab's, even of the same job) is on the sheet now, and would
        be drawn over."""
        if sheet_seen is None or sheet_seen == self.book.sheet_number(device):
            return
        sheet = self.book.sheet(device)
        whose = (
            f"{self._name(str(sheet['job']))}'s drawing is on it now"
            if sheet is not None and sheet.get("job")
            else "another one is in"
        )
        raise Conflict(
            f"the sheet on the {device} changed since this was confirmed ({whose}): look at "
            "it again before drawing"
        )

    def _check_turn(self, job_id: str) -> None:
        """While jobs wait in the queue, only the next one is drawn from its start."""
        queue = self.book.queue()
        if queue and queue[0].job != job_id:
            place = self.book.position(job_id)
            ahead = len(queue) if place is None else place - 1
            raise Conflict(
                f"{ahead} portrait{'s' if ahead != 1 else ''} wait{'' if ahead != 1 else 's'} "
                "in the drawing queue before this one: "
                + ("queue it" if place is None else "wait for its turn")
                + ", or take them out of the queue first"
            )

    def _check_fresh(self, job_id: str, variant: int, device: str = "robot") -> None:
        """A drawing from the start of a variant left unfinished on ``device``, or of a job
        drawn, needs the operator's word that a new sheet is in."""
        found = self.book.unfinished(job_id, variant, device)
        if found is not None:
            where = (
                f"variant {variant} of job {job_id[:8]} was stopped at {_UNITS[device]} "
                f"{found.vertex:,} of {found.vertices:,}"
                + (" on the plotter" if device == "plotter" else "")
                if found.vertices
                else f"variant {variant} of job {job_id[:8]} has a damaged session state"
            )
            go_on = "resume it, or " if found.resumable else ""
            raise Conflict(
                f"{where}: {go_on}draw it again from the start on a new sheet (new_sheet: true)"
            )
        drawn = self.book.drawn(job_id)
        if drawn is not None:
            raise Conflict(
                f"job {job_id[:8]} was drawn already (variant {drawn['variant']}, "
                f"{drawn['at']}): to draw it again on a new sheet, say so (new_sheet: true)"
            )

    def _check_sheet(self, device: str = "robot") -> None:
        """A drawing from the start over the sheet the last drawing on ``device`` used needs a
        new sheet."""
        sheet = self.book.sheet(device)
        if sheet is None:
            return
        whose = f"job {str(sheet['job'])[:8]}'s" if sheet.get("job") else "a deleted job's"
        found = self.book.unfinished(str(sheet.get("job")), int(sheet.get("variant", 0)), device)
        how = (
            f"stopped at {_UNITS[device]} {found.vertex:,} of {found.vertices:,}"
            if found is not None and sheet["state"] != "drawn"
            else "finished"
            if sheet["state"] == "drawn"
            else "unfinished"
        )
        raise Conflict(
            f"the sheet on the {device} has {whose} drawing on it ({how}): put in a new sheet "
            "and say so (new_sheet: true)"
        )

    def _resumption(
        self, job_id: str, variant: int, drawing: PlannedDrawing, state_file: Path
    ) -> Resumption:
        """What resuming the variant's unfinished drawing sends (checked), or why not."""
        self._check_resumable(job_id, variant, read_state(state_file))
        try:
            return plan_resume(drawing.job.programs, drawing.job.script, self.config, state_file)
        except SessionError as exc:
            raise Conflict(f"cannot resume: {exc}") from None

    @staticmethod
    def _check_resumable(job_id: str, variant: int, state: SessionState | None) -> None:
        """A resume needs an unfinished session (stopped at 0 too: the machine may
        have begun its first program or lines before any report, and the resume goes on from
        where it stands, as ``chitrakar send --resume`` and ``plot --resume`` do; it used to be
        refused, and the sheet drawn on put aside)."""
        if unfinished_of(job_id, variant, state) is None:
            what = "finished" if state is not None else "none"
            raise Conflict(
                f"variant {variant} of job {job_id[:8]} has no drawing to resume ({what})"
            )

    def _state_file(self, job_id: str, variant: int, device: str = "robot") -> Path:
        return self.store.variant_dir(job_id, variant) / STATE_NAMES[device]

    # -- choosing, deleting ------------------------------------------------------------------

    def choose(self, job_id: str, index: int) -> dict[str, Any]:
        """Choose variant ``index`` of the job (:meth:`JobStore.choose`); returns the job.

        Raises
        ------
        Conflict
            The job is in the drawing queue, or being drawn.
        """
        with self._drawing_lock:
            self._check_in_use(job_id, "choose another variant")
            return self.store.choose(job_id, index)

    def delete(self, job_id: str) -> None:
        """Delete the job (:meth:`JobStore.delete`) unless the robot is drawing it or it is
        queued for drawing.

        Raises
        ------
        Conflict
            The robot is drawing (or stopping) one of its variants, it is in the drawing
            queue, or it is still running.
        """
        with self._drawing_lock:
            self._check_in_use(job_id, "delete it")
            self.store.delete(job_id)
            self.book.forget(job_id)
        self.forget(job_id)
        self.robot.publish()
        self.plotter.publish()

    def _check_in_use(self, job_id: str, what: str) -> None:
        for device, sender in (("robot", self.robot), ("plotter", self.plotter)):
            variant = sender.drawing(job_id)
            if variant is not None:
                raise Conflict(
                    f"the {device} is drawing variant {variant} of job {job_id[:8]}; stop it first"
                )
        place = self.book.position(job_id)
        if place is not None:
            raise Conflict(
                f"job {job_id[:8]} is in the drawing queue (number {place}): take it out of "
                f"the queue to {what}"
            )

    def close(self) -> None:
        """Stop any drawing (it must not go on unattended by the server that started it),
        then end the jobs."""
        self.robot.close()
        self.plotter.close()
        if self._planner is not None:
            self._planner.join(10)
        self.store.close()

    def plans_for(self, setup: DrawingSetup) -> PlanCache:
        """The plans for another device or paper than the configured ones (a few are kept)."""
        device, paper, orientation = setup.device, setup.paper, setup.orientation
        sized = (setup.size, setup.margin, setup.fit)  # issue 30: the size on paper
        configured = device == self.config.device.name and not (paper or orientation or any(sized))
        if not setup.given() or configured:
            return self.plans  # the configured device on its configured paper (or sheet)
        if device is not None and device not in self.device_names:
            raise ParameterError(
                f"no device {device[:30]!r}; choose from {', '.join(self.device_names)}"
            )
        if orientation not in (None, "portrait", "landscape"):
            raise ParameterError("orientation is portrait or landscape")
        key = (device or self.config.device.name, paper or "", orientation or "", *sized)
        if key not in self.device_plans:
            if len(self.device_plans) >= DEVICE_PLANS_KEPT:
                self.device_plans.pop(next(iter(self.device_plans)))
            try:
                chosen = request_config(
                    DrawingRequest(
                        device=key[0],
                        paper=paper,
                        orientation=orientation,
                        device_paper=True,
                        size=setup.size,
                        margin=setup.margin,
                        fit=setup.fit,
                    ),
                    self.config_path,
                )
            except ConfigError as exc:
                # the server's own file was read at start: what fails here is the request's
                raise ParameterError(str(exc), param=exc.param or "paper") from None
            self.device_plans[key] = PlanCache(chosen, job_size=not (setup.size or setup.fit))
        return self.device_plans[key]

    def planned(self, job_id: str, index: int, setup: DrawingSetup = _CONFIGURED) -> PlannedDrawing:
        """Variant ``index`` of the job planned for the configured set-up, or ``setup``."""
        curve = self.store.variant_file(job_id, index, "curve.json")
        return self.plans_for(setup).get((job_id, index), curve)

    def forget(self, job_id: str) -> None:
        """Drop the job's plans (it was deleted)."""
        for cache in (self.plans, *self.device_plans.values()):
            cache.forget(job_id)


async def _studio(request: Request) -> Any:
    return request.app.state.studio


#: A route's parameter for the application's :class:`Studio`.
StudioDep = Annotated[Studio, Depends(_studio)]
