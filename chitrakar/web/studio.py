"""What the Studio's routes share: the configuration, the job store, the plans and the robot.

One :class:`Studio` per application, kept in ``app.state.studio``; a route asks for it with a
parameter typed :data:`StudioDep`.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

from fastapi import Depends, Request

from ..errors import ConfigError, ParameterError
from ..machine.config import DrawingConfig, device_presets
from ..machine.request import DrawingRequest, request_config
from .forms import DrawingSetup
from .jobs import Conflict
from .plotter import PlotterSender
from .robot import NO_ROBOT, PlanCache, PlannedDrawing, RobotSender
from .store import JobStore

#: Plans for other devices or papers than the configured ones: this many set-ups are kept.
DEVICE_PLANS_KEPT = 8
_CONFIGURED = DrawingSetup()
NO_PLOTTER_TAIL = "a GRBL plotter is drawn on when [plotter] port is configured"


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
    device_plans: dict[tuple[str, str, str], PlanCache] = field(default_factory=dict)
    # one at a time: a drawing started, a choice made, a job deleted (each checks the others)
    _drawing_lock: threading.Lock = field(default_factory=threading.Lock, init=False, repr=False)

    def __post_init__(self) -> None:
        # one status on the pages: the robot's, unless the plotter draws (or is all there is)
        self.robot.on_feed = lambda: not self.plotter.holds_feed
        if self.plotter.configured and not self.robot.configured:
            self.plotter.take_feed()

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
    ) -> dict[str, Any]:
        """Draw variant ``variant`` of the job on the device of ``setup`` (the robot, or the
        plotter), if it is still the chosen one and its plan for that device is still the one
        whose ``digest`` the page showed; returns the device's status.

        Raises
        ------
        NotFound
            No such job (deleted meanwhile) or variant.
        Conflict
            The Studio does not draw on that device (:meth:`sender_for`), another variant is
            chosen now (another tab chose it), the plan changed, no variant is chosen, or the
            device is busy (:meth:`RobotSender.start`, :meth:`PlotterSender.start`).
        """
        sender = self.sender_for(setup)
        drawing = self.planned(job_id, variant, setup)  # outside the lock: it may take a second
        with self._drawing_lock:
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
            if isinstance(sender, PlotterSender):
                if self.robot.drawing_now():
                    raise Conflict("the robot is drawing: one drawing at a time")
                return sender.start(job_id, variant, drawing, resume=resume)
            if self.plotter.drawing_now():
                raise Conflict("the plotter is drawing: one drawing at a time")
            if drawing.config.device.is_plotter:
                raise Conflict(f"this drawing is planned for the {drawing.config.device.label}")
            state_file = self.store.variant_dir(job_id, variant) / "draw.session.json"
            status = self.robot.start(job_id, variant, drawing, state_file, resume=resume)
            if self.plotter.holds_feed:  # the pages follow the robot from here
                self.plotter.holds_feed = False
                self.robot.feed.publish(self.robot.status())
            return status

    def choose(self, job_id: str, index: int) -> dict[str, Any]:
        """Choose variant ``index`` of the job (:meth:`JobStore.choose`); returns the job."""
        with self._drawing_lock:
            return self.store.choose(job_id, index)

    def delete(self, job_id: str) -> None:
        """Delete the job (:meth:`JobStore.delete`) unless the robot is drawing it.

        Raises
        ------
        Conflict
            The robot is drawing (or stopping) one of its variants, or it is still running.
        """
        with self._drawing_lock:
            for what, sender in (("robot", self.robot), ("plotter", self.plotter)):
                variant = sender.drawing(job_id)
                if variant is not None:
                    raise Conflict(
                        f"the {what} is drawing variant {variant} of job {job_id[:8]}; "
                        "stop it first"
                    )
            self.store.delete(job_id)
        self.forget(job_id)

    def close(self) -> None:
        """Stop any drawing (it must not go on unattended by the server that started it),
        then end the jobs."""
        self.robot.close()
        self.plotter.close()
        self.store.close()

    def plans_for(self, setup: DrawingSetup) -> PlanCache:
        """The plans for another device or paper than the configured ones (a few are kept)."""
        device, paper, orientation = setup.device, setup.paper, setup.orientation
        configured = device == self.config.device.name and not (paper or orientation)
        if not setup.given() or configured:
            return self.plans  # the configured device on its configured paper (or sheet)
        if device is not None and device not in self.device_names:
            raise ParameterError(
                f"no device {device[:30]!r}; choose from {', '.join(self.device_names)}"
            )
        if orientation not in (None, "portrait", "landscape"):
            raise ParameterError("orientation is portrait or landscape")
        key = (device or self.config.device.name, paper or "", orientation or "")
        if key not in self.device_plans:
            if len(self.device_plans) >= DEVICE_PLANS_KEPT:
                self.device_plans.pop(next(iter(self.device_plans)))
            try:
                chosen = request_config(
                    DrawingRequest(
                        device=key[0], paper=paper, orientation=orientation, device_paper=True
                    ),
                    self.config_path,
                )
            except ConfigError as exc:
                # the server's own file was read at start: what fails here is the request's
                raise ParameterError(str(exc), param="paper") from None
            self.device_plans[key] = PlanCache(chosen)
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
