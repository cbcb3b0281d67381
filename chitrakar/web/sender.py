"""What the Studio's two device senders share: how a drawing ended, and whom they tell.

The robot's sender (:class:`chitrakar.web.robot.RobotSender`) and the plotter's
(:class:`chitrakar.web.plotter.PlotterSender`) each tell their :class:`DrawingWatcher` (the
Studio) when a drawing's first program or line goes to the device, and how it ended (an
:class:`Ending`, through :func:`tell_ended`); the watcher adds the booth's book to their status.
"""

from __future__ import annotations

import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from ..devices.session import SessionState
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

    def drawing_sent(self, job: str, variant: int, device: str = "robot") -> None:
        """The drawing's first program (the robot's; the plotter's first line) is about to be
        written to the controller of ``device``, its session's state on disk (called once)."""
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
