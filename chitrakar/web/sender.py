"""What the Studio's two device senders share: one drawing at a time, and whom they tell.

The robot's sender (:class:`chitrakar.web.robot.RobotSender`) and the plotter's
(:class:`chitrakar.web.plotter.PlotterSender`) are each a :class:`DeviceSender`: one drawing at
a time, run in a background thread; its status kept under a lock and pushed to the pages'
:class:`~chitrakar.web.feed.StatusFeed` while they follow that device; stop, pause and play
passed to the drawing's control, which the device's session acts on. Each tells its
:class:`DrawingWatcher` (the Studio) when a drawing's first program or line goes to the device,
and how it ended (an :class:`Ending`, through :func:`tell_ended`); the watcher adds the booth's
book to its status. What differs, the device's session and its status, is the subclass's.
"""

from __future__ import annotations

import threading
import traceback
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Generic, Protocol, TypeVar

from .jobs import Conflict

if TYPE_CHECKING:
    from ..devices.session_state import SessionState
    from ..machine.config import DrawingConfig
    from .feed import StatusFeed
    from .planned import PlannedDrawing


@dataclass(frozen=True)
class Ending:
    """How a drawing ended, for its :class:`DrawingWatcher`: ``state`` done, stopped or error;
    its session as the state file holds it now (None: none, or not readable); whether a
    program went to the controller (``sent``: its session's state was written before it went;
    ink may be on the sheet); whether it was a
    resume; the ``device`` (robot or plotter); and the planned seconds left where it stopped
    (``left_s``: the plotter's, from its G-code lines; None: the robot's, from its programs)."""

    job: str
    variant: int
    planned: PlannedDrawing
    state_file: Path
    state: str
    session: SessionState | None
    sent: bool
    resumed: bool
    device: str = "robot"
    left_s: float | None = None


class DrawingWatcher(Protocol):
    """What the sender tells the booth (:class:`~chitrakar.web.studio.Studio`), and what the
    booth adds to the status every page is shown."""

    def book_status(self, status: dict[str, Any], device: str = "robot") -> dict[str, Any]:
        """The queue, the unfinished drawings, the sheet... to add to the ``status`` of
        ``device`` (the robot's, or the plotter's)."""
        ...

    def drawing_sent(
        self, job: str, variant: int, device: str = "robot", *, new_sheet: bool = False
    ) -> None:
        """The drawing's first program (the robot's; the plotter's first line) is about to be
        written to the controller of ``device``, its session's state on disk (called once);
        ``new_sheet``: it is drawn from its start on a new sheet."""
        ...

    def drawing_ended(self, ending: Ending) -> None:
        """The drawing ended; called before the status says so."""
        ...


def tell_ended(watcher: DrawingWatcher, ending: Ending) -> None:
    """``watcher.drawing_ended(ending)``, for either sender: a watcher that fails (the book not
    written: a full disk) is printed, and the end is still said."""
    try:
        watcher.drawing_ended(ending)
    except Exception:
        traceback.print_exc()


class DrawingControl(Protocol):
    """What a sender asks of its drawing's control from another thread (the device's
    :class:`~chitrakar.devices.control.Requests`; play is each device's own word)."""

    def pause(self) -> None: ...

    def stop(self) -> None: ...


@dataclass
class SentDrawing:
    """The drawing under way, as either sender keeps it: the variant, its plan, the file its
    session's state is kept in, and the control its device's session takes requests from (a
    sender's own drawing names its device's control)."""

    job: str
    variant: int
    planned: PlannedDrawing
    state_file: Path
    control: DrawingControl
    # a program or line went to the device: ink may be on the sheet (keyword-only, so that a
    # sender's own fields, after these, need no defaults)
    sent: bool = field(default=False, kw_only=True)
    # from its start on a new sheet: what the state file held of it is drawn over once its
    # first program or line goes (not before: a device that takes nothing changes nothing)
    new_sheet: bool = field(default=False, kw_only=True)


DrawingT = TypeVar("DrawingT", bound=SentDrawing)


class DeviceSender(ABC, Generic[DrawingT]):
    """Draws one drawing at a time on a device, in a background thread: what the robot's and
    the plotter's senders share.

    Parameters
    ----------
    config : DrawingConfig
        The drawing configuration (the subclass reads its device's section).
    feed : StatusFeed
        Where the status is pushed to every page, while they follow this device
        (:meth:`_pages_follow`).

    Notes
    -----
    A subclass is one device, named :attr:`kind`: its :meth:`status`, whether the pages follow
    it now (:meth:`_pages_follow`), and a drawing's run (:meth:`_run`, in the thread
    :meth:`_launch` starts), which tells the watcher of the drawing's first program or line
    (:meth:`_begun`) and ends in :meth:`_ended`. :meth:`stop`, :meth:`pause` and the
    subclass's ``play`` are passed to the drawing's control.
    """

    #: the device: the status's ``kind``, the watcher's ``device``, and the refusals' word
    kind: ClassVar[str]
    #: the name of the thread a drawing runs in
    thread_name: ClassVar[str]

    def __init__(self, config: DrawingConfig, feed: StatusFeed) -> None:
        self.config = config
        #: every change of :meth:`status`, pushed to every open page
        self.feed = feed
        #: told of each drawing's first program or line and its end; adds the booth's book
        #: to the status
        self.watcher: DrawingWatcher | None = None
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._drawing: DrawingT | None = None
        self._running = False  # a drawing is under way (until its end is in the status)
        self._status: dict[str, Any] = {"state": "idle"}
        #: pushes the status of the device the pages follow instead, when they follow another
        #: (whose status carries this one's: :meth:`chitrakar.web.studio.Studio.book_status`)
        self.publish_followed: Callable[[], None] | None = None

    @abstractmethod
    def status(self) -> dict[str, Any]:
        """What the device is doing (``state`` idle, sending, stopping, done, stopped or
        error), with the watcher's book."""

    @abstractmethod
    def _pages_follow(self) -> bool:
        """Whether the pushed status is this device's now (the feed carries one device's)."""

    @abstractmethod
    def _run(self, drawing: DrawingT) -> None:
        """Draw ``drawing`` (in the sender's thread), then :meth:`_ended`."""

    def _as_status(self, fields: dict[str, Any]) -> dict[str, Any]:
        """``fields`` as the status keeps them (as they are, unless a device says otherwise)."""
        return fields

    def publish(self) -> None:
        """Push the status as it is now to every page (the watcher's book changed, too): this
        device's if the pages follow it now, else the one they follow (which carries it)."""
        if self._pages_follow():
            self.feed.publish(self.status())
        elif self.publish_followed is not None:
            self.publish_followed()

    def _set(self, **fields: Any) -> None:
        with self._lock:
            self._status.update(self._as_status(fields))
        self.publish()

    def check_free(self) -> None:
        """Refuse while a drawing is under way (:class:`Conflict`)."""
        if self.drawing_now():
            raise Conflict(f"the {self.kind} is already drawing: wait for it, or stop it first")

    def _launch(self, drawing: DrawingT, status: dict[str, Any]) -> None:
        """Make ``drawing`` the one under way, with ``status``, and run it in a thread (call
        with the lock held)."""
        self._drawing, self._running = drawing, True
        self._status = status
        self._thread = threading.Thread(
            target=self._run, args=(drawing,), name=self.thread_name, daemon=True
        )
        self._thread.start()

    def _begun(self, drawing: DrawingT) -> None:
        """The drawing's session's state is on disk and its first program or line goes next:
        from now on the sheet may be drawn on (the device runs what it is sent, whatever
        becomes of us)."""
        if self.watcher is not None:
            self.watcher.drawing_sent(
                drawing.job, drawing.variant, device=self.kind, new_sheet=drawing.new_sheet
            )
        drawing.sent = True

    def _ended(
        self,
        drawing: DrawingT,
        end: dict[str, Any],
        session: SessionState | None,
        *,
        sent: bool,
        resumed: bool,
        left_s: float | None = None,
    ) -> None:
        """Tell the watcher how ``drawing`` ended (its ``session`` as the state file holds it
        now; ``sent``, ``resumed``, ``left_s``: :class:`Ending`'s), then put ``end`` in the
        status: the drawing is over."""
        if self.watcher is not None:
            ending = Ending(
                drawing.job,
                drawing.variant,
                drawing.planned,
                drawing.state_file,
                end["state"],
                session,
                sent,
                resumed,
                device=self.kind,
                left_s=left_s,
            )
            tell_ended(self.watcher, ending)
        with self._lock:
            self._status.update(self._as_status(end))
            self._running = False
        self.publish()

    def drawing_now(self) -> bool:
        """Whether a drawing is under way (or stopping)."""
        return self._running

    def under_way(self) -> tuple[str, int] | None:
        """The job and variant being drawn (or stopping) now, None if none is."""
        with self._lock:
            drawing = self._drawing
            return (drawing.job, drawing.variant) if self._running and drawing else None

    def drawing(self, job_id: str) -> int | None:
        """The variant of job ``job_id`` being drawn (or stopped) now, None if none is."""
        found = self.under_way()
        return found[1] if found is not None and found[0] == job_id else None

    def stop(self) -> dict[str, Any]:
        """Ask the drawing under way to stop (as its device stops: the sender's notes say
        how); returns the status."""
        with self._lock:
            if self._running and self._drawing is not None:
                self._drawing.control.stop()
                self._status["state"] = "stopping"
        self.publish()
        return self.status()

    def pause(self) -> dict[str, Any]:
        """Pause the drawing under way (as its device pauses: the sender's notes say how)."""
        return self._request(lambda drawing: drawing.control.pause())

    def _request(self, ask: Callable[[DrawingT], None]) -> dict[str, Any]:
        """Pass a request to the drawing under way (refused when nothing is drawn)."""
        with self._lock:
            if not self._running or self._drawing is None:
                raise Conflict("nothing is being drawn")
            ask(self._drawing)
        return self.status()

    def close(self, timeout: float = 15.0) -> None:
        """Stop any drawing and wait for the sender to finish (the pen lifted)."""
        self.stop()
        thread = self._thread
        if thread is not None:
            thread.join(timeout)
