"""The robot: its state, and a chosen variant sent to it, stopped, paused and played."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import StreamingResponse

from ...errors import ParameterError
from ..forms import SendRequest
from ..studio import StudioDep

router = APIRouter()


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
def robot_send(studio: StudioDep, body: SendRequest) -> dict[str, Any]:
    """Draw the variant the confirmation named on the device it named (the robot, or the
    plotter: ``device``, ``paper``, ``orientation``), which must be the job's chosen one,
    planned for that device as it showed (``plan``: its plan's digest; ``confirm`` must be
    true); 409 otherwise."""
    studio.sender_for(body.setup())  # 409 for a device the Studio does not draw on
    if not body.confirm:
        raise ParameterError("sending needs confirm: true (the page asks first)")
    return studio.send(body.job, body.variant, body.plan, setup=body.setup(), resume=body.resume)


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
