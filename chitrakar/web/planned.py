"""A variant planned for the Studio's devices: what either sender draws, and the page shows.

:class:`PlannedDrawing` is a curve planned with :func:`chitrakar.machine.request.plan_for` for
the configured sheet and device (:class:`chitrakar.web.robot.PlanCache` plans and keeps them):
its time estimate, its preview's path and clock, and its download files. It is a module of its
own because both senders take it, the robot's (:class:`chitrakar.web.robot.RobotSender`: its
programs) and the plotter's (:class:`chitrakar.web.plotter.PlotterSender`: its G-code).
"""

from __future__ import annotations

import functools
import hashlib
import math
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ChitrakarError, ConfigError
from ..machine.config import DrawingConfig
from ..machine.job import DrawingJob
from ..machine.plan import paused_clock
from ..machine.request import check_format
from .jobs import Conflict

# vpype keeps its configuration in a process-wide manager and plotter.py silences its prints
# by swapping sys.stdout: two plotter files must not be made at the same time
_PLOTTER_LOCK = threading.Lock()


def json_safe(value: Any) -> Any:
    """JSON-safe: numpy scalars to Python numbers, NaN and infinities to None."""
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    return value


@dataclass(frozen=True)
class PlannedDrawing:
    """One variant planned for the configured sheet and robot."""

    job: DrawingJob
    width_px: int
    height_px: int
    config: DrawingConfig
    reach_error: str | None  # why the robot cannot draw it (plotter files still work)

    @property
    def size_mm(self) -> tuple[float, float]:
        scale = self.job.placement.scale * 1000.0
        return round(self.width_px * scale, 1), round(self.height_px * scale, 1)

    @functools.cached_property
    def digest(self) -> str:
        """What was planned, in 16 hex digits: of the robot's programs (what it is sent), or
        of the planned path and times when there are none. ``Send to robot`` must name it."""
        if self.job.programs:
            return hashlib.sha256(self.job.script.encode()).hexdigest()[:16]
        plan = self.job.plan
        path = np.ascontiguousarray(plan.path, dtype=np.float64).tobytes()
        times = np.ascontiguousarray(plan.times, dtype=np.float64).tobytes()
        return hashlib.sha256(path + times).hexdigest()[:16]

    def summary(self) -> dict[str, Any]:
        """The time estimate and sizes (:meth:`DrawingJob.summary` plus the page's needs)."""
        out = {k: json_safe(v) for k, v in self.job.summary().items()}
        sheet = self.config.sheet
        out.update(
            device=self.config.device.name,
            device_label=self.config.device.label,
            paper=self.config.paper.label,
            formats=[*self.config.device.formats, "json"],
            size_mm=list(self.size_mm),
            pen_mm=round(self.config.drawing.pen * 1000, 4),
            sheet_mm=[round(sheet.width * 1000, 1), round(sheet.height * 1000, 1)],
            reach_error=self.reach_error,
            robot_ok=self.reach_error is None,
            digest=self.digest,
        )
        return out

    def preview(self) -> dict[str, Any]:
        """The planned path on the sheet (``path_mm``: mm, y up, a point per vertex) and the
        planned clock of its drawing, the time-lapse's
        (:func:`~chitrakar.machine.plan.paused_clock`): ``t``, the time (s) of each step, the
        vertices in order with a vertex the pen is held at (a touch-down, a lift, the travel)
        once more per pause; ``held``, those vertices, in order. ``t`` ends at the planned
        time (``planned_s``)."""
        plan = self.job.plan
        at, clock = paused_clock(plan.times, self.job.pauses)
        return {
            "path_mm": np.round(plan.path * 1000.0, 2).tolist(),
            "t": np.round(clock, 3).tolist(),
            "held": at[1:][np.diff(at) == 0].tolist(),
        }

    def file_text(self, fmt: str) -> str:
        """The drawing as a ``svg`` (mm), ``urscript``, ``gcode`` or ``hpgl`` file, made and
        checked as ``chitrakar plan`` makes it (:func:`chitrakar.machine.plotter.drawing_file`)."""
        from ..machine import plotter

        if fmt == "urscript":
            if self.config.device.is_plotter:
                raise Conflict(f"the {self.config.device.label} takes no URScript")
            if self.reach_error is not None:
                raise Conflict(f"the robot cannot draw this: {self.reach_error}")
        try:
            check_format(fmt, self.config)
        except ChitrakarError as exc:
            raise Conflict(str(exc)) from None
        try:
            with _PLOTTER_LOCK:
                return plotter.drawing_file(self.job, self.config, fmt)
        except ConfigError as exc:
            # this device cannot make this file on this paper (vpype's HPGL papers): the
            # request's choice, not the server's configuration
            raise Conflict(str(exc)) from None
