"""The robot: its state, a chosen variant sent to it, stopped, paused and played, and the
drawing queue (queued, taken out, and the next one drawn once the operator says "Sheet ready")."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import StreamingResponse
from pydantic import BaseModel, ConfigDict

from ...errors import ParameterError
from ..forms import SendRequest
from ..jobs import Conflict
from ..robot import NO_ROBOT
from ..studio import StudioDep

router = APIRouter()


class DrawRequest(SendRequest):
    """``POST /api/robot/send``: :class:`~chitrakar.web.forms.SendRequest`, and ``new_sheet``:
    the operator has put in a new sheet (confirmed), so a drawing from the start is taken
    over an unfinished one of the variant, a job drawn already, or a used sheet; ``sheet``:
    the number of the sheet the confirmation was about (the status's ``sheet.n``, 0 for a
    fresh one), refused (409) if another drawing has begun on the device since."""

    new_sheet: bool = False
    sheet: int | None = None


class QueueRequest(BaseModel):
    """``POST /api/robot/queue``: the job and its chosen variant as shown, the digest of its
    plan, and ``new_sheet`` to queue a job drawn already or one whose drawing is unfinished
    (to be drawn again from the start)."""

    model_config = ConfigDict(strict=True)

    job: str
    variant: int
    plan: str
    new_sheet: bool = False


class ReadyRequest(BaseModel):
    """``POST /api/robot/ready``: the next job in the queue as the page shows it, and
    ``confirm`` (only JSON ``true``): a new sheet is in, draw it; ``sheet``, the sheet it
    replaces (as :class:`DrawRequest`'s)."""

    model_config = ConfigDict(strict=True)

    job: str
    variant: int
    confirm: bool = False
    sheet: int | None = None


@router.get("/api/robot")
def robot_status(studio: StudioDep) -> dict[str, Any]:
    """The drawing device's state and progress (the robot's, or the plotter's: ``kind``)."""
    return studio.status()


@router.get("/api/robot/events")
def robot_events(studio: StudioDep, request: Request) -> StreamingResponse:
    """The robot's status as server-sent events: the latest at once, then every change
    (:mod:`chitrakar.web.feed`); every open page shows the same."""
    return StreamingResponse(
        studio.robot.feed.stream(request.is_disconnected),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"},
    )


@router.post("/api/robot/send")
def robot_send(studio: StudioDep, body: DrawRequest) -> dict[str, Any]:
    """Draw the variant the confirmation named on the device it named (the robot, or the
    plotter: ``device``, ``paper``, ``orientation``), which must be the job's chosen one,
    planned for that device as it showed (``plan``: its plan's digest; ``confirm`` must be
    true); 409 otherwise, and over an unfinished drawing, a drawn job or a used sheet without
    ``new_sheet``."""
    if body.resume:  # 409 for a plotter's drawing whose plotter is another device now
        studio.check_plotter_resume(body.job, body.variant, body.setup())
    studio.sender_for(body.setup())  # 409 for a device the Studio does not draw on
    if not body.confirm:
        raise ParameterError("sending needs confirm: true (the page asks first)")
    return studio.send(
        body.job,
        body.variant,
        body.plan,
        setup=body.setup(),
        resume=body.resume,
        new_sheet=body.new_sheet,
        sheet_seen=body.sheet,
    )


@router.post("/api/robot/queue")
def robot_queue(studio: StudioDep, body: QueueRequest) -> dict[str, Any]:
    """Queue the job's chosen variant for drawing, last; returns the robot's status."""
    if not studio.robot.configured:
        raise Conflict(NO_ROBOT)
    return studio.enqueue(body.job, body.variant, body.plan, new_sheet=body.new_sheet)


@router.delete("/api/robot/queue/{job_id}")
def robot_unqueue(studio: StudioDep, job_id: str) -> dict[str, Any]:
    """Take the job out of the drawing queue (404 if it is not in it)."""
    return studio.leave_queue(job_id)


@router.post("/api/robot/ready")
def robot_ready(studio: StudioDep, body: ReadyRequest) -> dict[str, Any]:
    """A new sheet is in: draw the next job in the queue (which must be the one named)."""
    if not body.confirm:
        raise ParameterError("a new sheet needs confirm: true (the page asks first)")
    return studio.sheet_ready(body.job, body.variant, body.sheet)


@router.post("/api/robot/stop")
def robot_stop(studio: StudioDep) -> dict[str, Any]:
    """Stop the drawing under way (the robot: the dashboard ``stop``; the plotter: a feed
    hold and a soft reset), then the pen lifted."""
    return studio.drawer().stop()


@router.post("/api/robot/pause")
def robot_pause(studio: StudioDep) -> dict[str, Any]:
    """Pause the drawing under way (the dashboard ``pause``; the plotter's feed hold)."""
    return studio.drawer().pause()


@router.post("/api/robot/play")
def robot_play(studio: StudioDep) -> dict[str, Any]:
    """Continue a paused drawing (the dashboard ``play``; the plotter's cycle start)."""
    return studio.drawer().play()
