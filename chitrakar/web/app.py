"""The Studio's HTTP API and page: the FastAPI application over the job store, the plans and the
robot.

The routes are in :mod:`chitrakar.web.routes`, one router per area, each a thin layer over
:mod:`chitrakar.web.store` (jobs, choice), :mod:`chitrakar.web.robot` (plans, files, sending)
and the camera; what they share is a :class:`~chitrakar.web.studio.Studio`. In front of
everything is the :class:`~chitrakar.web.guard.Guard` (Host, token, origin and body checks).
Here: the application, its lifespan, and how an error becomes an HTTP status.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import APIRouter, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from .._version import __version__
from ..errors import (
    CameraError,
    ChitrakarError,
    ConfigError,
    InputImageError,
    OutputError,
    ParameterError,
    ReachabilityError,
    RobotError,
)
from ..machine.config import load_config
from ..photo.camera import parse_camera
from . import jobs
from .guard import Guard, check_token
from .jobs import Busy, Conflict, NotFound, TooLarge
from .plotter import PlotterSender
from .robot import PROBE_INTERVAL_S, PlanCache, RobotSender
from .routes import camera, page, robot, timelapse, variants
from .routes import jobs as job_routes
from .store import JobStore
from .studio import Studio

#: Every router, in the order their routes are listed.
ROUTERS: tuple[APIRouter, ...] = (
    page.router,
    job_routes.router,
    variants.router,
    timelapse.router,  # a variant's time-lapse (issue 30)
    robot.router,
    camera.router,
)
_STATUS: tuple[tuple[type[Exception], int], ...] = (
    (NotFound, 404),
    (Conflict, 409),
    (Busy, 503),
    (OutputError, 507),
    (TooLarge, 413),
    (InputImageError, 400),
    (ParameterError, 422),
    (ReachabilityError, 409),
    (CameraError, 502),
    (RobotError, 502),
    (ConfigError, 500),
    (ChitrakarError, 400),
)


def create_app(
    data_dir: Path,
    *,
    config_path: Path | None = None,
    token: str | None = None,
    camera: str | None = None,
    max_jobs: int | None = None,
    robot_poll_interval: float = 0.2,
    robot_probe_interval: float | None = PROBE_INTERVAL_S,
    local_only: bool | None = None,
) -> FastAPI:
    """The Chitrakar Studio application.

    Parameters
    ----------
    data_dir : Path
        Where jobs live (``DATA/jobs/<id>/``); created if missing. Jobs already there are
        listed again, with their choices.
    config_path : Path, optional
        Drawing configuration overriding the packaged one
        (:func:`chitrakar.machine.config.load_config`); ``[robot] host`` enables "Send to robot",
        ``[plotter] port`` sending to a GRBL plotter (:mod:`chitrakar.web.plotter`).
    token : str, optional
        Required on every ``/api`` request when given (never empty or blank). Without one the
        app answers only requests addressed to a loopback name.
    camera : str, optional
        A camera (:func:`chitrakar.photo.camera.parse_camera`); enables "Take photo".
    max_jobs : int, optional
        Jobs that may run at once (default: one per core).
    robot_poll_interval : float
        Seconds between the sender's status polls of the controller.
    robot_probe_interval : float, optional
        Seconds between probes of the idle robot's dashboard (None: never probed).
    local_only : bool, optional
        Answer only requests addressed to a loopback name, token or not (a server bound to
        loopback: DNS rebinding); default: when there is no token.

    Raises
    ------
    ParameterError
        An empty or blank ``token``.
    ConfigError
        The configuration file is missing or wrong (found now, not at the first drawing).
    CameraError
        The camera specification is malformed.
    """
    check_token(token)
    config = load_config(config_path)
    robot_sender = RobotSender(config, poll_interval=robot_poll_interval)
    studio = Studio(
        config=config,
        config_path=config_path,
        camera=camera,
        camera_label=None if camera is None else parse_camera(camera).label,
        store=JobStore(
            Path(data_dir),
            max_jobs=max_jobs,
            size_mm=config.drawing.size * 1000.0,
            draw_config=config,
        ),
        robot=robot_sender,
        plans=PlanCache(config),
        plotter=PlotterSender(config, robot_sender.feed),  # one status for every page
    )

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        if robot_probe_interval is not None:
            studio.robot.start_probing(robot_probe_interval)
        try:
            yield
        finally:
            await asyncio.to_thread(studio.close)

    app = FastAPI(
        title="Chitrakar Studio",
        version=__version__,
        lifespan=lifespan,
        docs_url=None,  # the interactive docs load scripts from a CDN; the API is in the README
        redoc_url=None,
        openapi_url="/api/openapi.json",
    )
    app.state.studio = studio
    app.state.store = studio.store
    app.state.robot = studio.robot
    app.add_middleware(Guard, token=token, local_only=local_only)
    app.add_exception_handler(ChitrakarError, _library_error)  # type: ignore[arg-type]
    app.add_exception_handler(RequestValidationError, _bad_request)  # type: ignore[arg-type]
    app.mount("/static", page.PageFiles(directory=page.STATIC), name="static")
    for router in ROUTERS:
        app.include_router(router)
    return app


async def _library_error(request: Request, exc: ChitrakarError) -> JSONResponse:
    status = next(code for kind, code in _STATUS if isinstance(exc, kind))
    return JSONResponse({"detail": jobs.message(exc)}, status_code=status)


async def _bad_request(request: Request, exc: RequestValidationError) -> JSONResponse:
    # one sentence a person can read, not pydantic's list of dicts: each field by the
    # page's label (as every other refusal names it), not its form name
    parts = []
    for error in exc.errors():
        if error.get("type") == "json_invalid":  # its loc is a position, not a field
            parts.append(f"Request: not valid JSON ({error.get('ctx', {}).get('error', '?')})")
            continue
        where = [str(p) for p in error.get("loc", ()) if p not in ("body", "query", "path")]
        name = jobs.label(where[-1]) if where else "Request"
        parts.append(f"{name}: {error.get('msg', 'invalid')}")
    return JSONResponse({"detail": "; ".join(parts)}, status_code=422)
