"""The Studio's HTTP API and page: FastAPI routes over the job store, the plans and the robot.

Every route is a thin layer over :mod:`chitrakar.web.jobs` (jobs, processes, choice) and
:mod:`chitrakar.web.robot` (plans, files, sending). Routes that do real work are plain ``def``
functions, which FastAPI runs in its thread pool, so the event loop only ever waits; the
portraits themselves are made in job processes.

Safety, in :class:`_Guard` in front of everything: without a token the app answers only
requests addressed to a loopback name (127.0.0.1, localhost, ::1), which defeats DNS
rebinding; with a token every ``/api`` request must carry it (``Authorization: Bearer`` or
``?token=`` for EventSource and links); requests that change something must come from the
page's own origin when a browser sends them; bodies are limited (photos to 25 MiB, refused
with 413 before they are read when the length is announced, and as soon as they pass it when
not). Job ids are server-made and checked against :data:`~chitrakar.web.store.JOB_ID` on
every route; no route takes a path from the request.
"""

from __future__ import annotations

import asyncio
import dataclasses
import inspect
import ipaddress
import json
import re
import secrets
import typing
import urllib.parse
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Annotated, Any

from fastapi import FastAPI, File, Form, HTTPException, Request, UploadFile
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response, StreamingResponse
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel
from starlette.datastructures import Headers, MutableHeaders
from starlette.types import ASGIApp, Message, Receive, Scope, Send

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
from ..machine.config import device_presets, load_config
from ..machine.request import DrawingRequest, request_config
from ..params import MIN_SIDE
from ..photo.camera import grab_frame, parse_camera
from . import jobs
from .jobs import Busy, Conflict, JobParams, NotFound, check_photo, safe_name
from .robot import FORMATS, NO_ROBOT, PlanCache, RobotSender
from .store import FINAL_STATES, JobStore, own_file

STATIC = Path(__file__).parent / "static"
#: Points offered on the page (any count in range goes through the API).
POINT_CHOICES = (2_000, 5_000, 10_000, 20_000)
#: Papers the page offers (vpype's page-size names; the API takes any, and WxH).
PAGE_NAMES = ("a4", "a3", "letter", "tabloid", "a5")
VARIANT_CHOICES = (1, 2, 4, 6, 8, 12)
#: Bodies other than photo uploads (JSON commands) are small.
MAX_BODY_BYTES = 64 * 2**10
#: Room for the multipart envelope and the form fields around the photo.
UPLOAD_SLACK = 256 * 2**10
SSE_INTERVAL_S = 0.1
SSE_KEEPALIVE_S = 15.0
# What the page may load and run: only its own files; images also from blob: (the chosen file
# shown before it is uploaded) and data:
CSP = (
    "default-src 'self'; img-src 'self' blob: data:; style-src 'self'; script-src 'self'; "
    "connect-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; "
    "frame-ancestors 'none'"
)
#: A request body must keep coming: no gap longer than this (s), and all of it within
#: :data:`BODY_TIMEOUT_S`; else 408 (a half-sent upload would hold a worker thread for ever).
BODY_IDLE_TIMEOUT_S = 30.0
BODY_TIMEOUT_S = 600.0
_STATUS: tuple[tuple[type[Exception], int], ...] = (
    (NotFound, 404),
    (Conflict, 409),
    (Busy, 503),
    (OutputError, 507),
    (InputImageError, 400),
    (ParameterError, 422),
    (ReachabilityError, 409),
    (CameraError, 502),
    (RobotError, 502),
    (ConfigError, 500),
    (ChitrakarError, 400),
)


class ChooseRequest(BaseModel):
    variant: int


class SendRequest(BaseModel):
    job: str
    confirm: bool = False
    resume: bool = False  # go on from the last acknowledged vertex of a stopped drawing


def create_app(
    data_dir: Path,
    *,
    config_path: Path | None = None,
    token: str | None = None,
    camera: str | None = None,
    max_jobs: int | None = None,
    robot_poll_interval: float = 0.2,
) -> FastAPI:
    """The Chitrakar Studio application.

    Parameters
    ----------
    data_dir : Path
        Where jobs live (``DATA/jobs/<id>/``); created if missing. Jobs already there are
        listed again, with their choices.
    config_path : Path, optional
        Drawing configuration overriding the packaged one
        (:func:`chitrakar.machine.config.load_config`); ``[robot] host`` enables "Send to robot".
    token : str, optional
        Required on every ``/api`` request when given. Without one the app answers only
        requests addressed to a loopback name.
    camera : str, optional
        A camera (:func:`chitrakar.photo.camera.parse_camera`); enables "Take photo".
    max_jobs : int, optional
        Jobs that may run at once (default: one per core).
    robot_poll_interval : float
        Seconds between the sender's status polls of the controller.

    Raises
    ------
    ConfigError
        The configuration file is missing or wrong (found now, not at the first drawing).
    CameraError
        The camera specification is malformed.
    """
    config = load_config(config_path)
    camera_label = None if camera is None else parse_camera(camera).label
    store = JobStore(Path(data_dir), max_jobs=max_jobs, size_mm=config.drawing.size * 1000.0)
    plans = PlanCache(config)
    device_plans: dict[tuple[str, str, str], PlanCache] = {}
    device_names = list(device_presets())
    robot = RobotSender(config, poll_interval=robot_poll_interval)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        try:
            yield
        finally:
            # a drawing must not go on unattended by the server that started it
            await asyncio.to_thread(robot.close)
            await asyncio.to_thread(store.close)

    app = FastAPI(
        title="Chitrakar Studio",
        version=__version__,
        lifespan=lifespan,
        docs_url=None,  # the interactive docs load scripts from a CDN; the API is in the README
        redoc_url=None,
        openapi_url="/api/openapi.json",
    )
    app.state.store = store
    app.state.robot = robot
    app.add_middleware(_Guard, token=token)

    @app.exception_handler(ChitrakarError)
    async def library_error(request: Request, exc: ChitrakarError) -> JSONResponse:
        status = next(code for kind, code in _STATUS if isinstance(exc, kind))
        return JSONResponse({"detail": jobs.message(exc)}, status_code=status)

    @app.exception_handler(RequestValidationError)
    async def bad_request(request: Request, exc: RequestValidationError) -> JSONResponse:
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

    # -- the page -------------------------------------------------------------------------------

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC / "index.html", media_type="text/html; charset=utf-8")

    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    # -- jobs -----------------------------------------------------------------------------------

    @app.get("/api/info")
    def info() -> dict[str, Any]:
        """What this server offers: camera, robot, choices and limits."""
        fields = jobs.form_fields()
        return {
            "name": "Chitrakar Studio",
            "version": __version__,
            "camera": camera_label,
            "robot": {"configured": robot.configured, "host": robot.host or None},
            "devices": [
                {"name": n, "label": d.get("label", n), "kind": d["kind"], "formats": d["formats"]}
                for n, d in device_presets().items()
            ],
            "device": config.device.name,
            "papers": list(PAGE_NAMES),
            "drawing": {
                "size_mm": round(config.drawing.size * 1000, 1),
                "sheet_mm": [round(config.sheet.width * 1000), round(config.sheet.height * 1000)],
            },
            # the form: every field's label, default, and choices or limits (from the table)
            "fields": fields,
            "defaults": {name: field["default"] for name, field in fields.items()},
            "choices": {"points": list(POINT_CHOICES), "variants": list(VARIANT_CHOICES)},
            "limits": {
                **{name: [f["min"], f["max"]] for name, f in fields.items() if "min" in f},
                "upload_bytes": jobs.MAX_UPLOAD_BYTES,
            },
            "max_jobs": store.max_jobs,
        }

    @app.get("/api/jobs")
    def list_jobs() -> dict[str, Any]:
        """Every job, newest first."""
        return {"jobs": store.list()}

    def create_job(photo: UploadFile, **form: Any) -> dict[str, Any]:
        """Upload a photo and start making its variants; returns the job (state queued)."""
        params = JobParams(**form)
        params.validate()  # before the photo is decoded: cheap mistakes first
        data = photo.file.read(jobs.MAX_UPLOAD_BYTES + 1)
        if len(data) > jobs.MAX_UPLOAD_BYTES:
            raise _too_large()
        name = safe_name(photo.filename)
        suffix, size = check_photo(data, name, max_size=params.max_size)
        return store.create(data, suffix, name, size, params)

    # the photo, then one form field for each of JobParams' fields (FastAPI reads the signature)
    create_job.__signature__ = _form_signature()  # type: ignore[attr-defined]
    app.post("/api/jobs", status_code=201)(create_job)

    @app.get("/api/jobs/{job_id}")
    def get_job(job_id: str) -> dict[str, Any]:
        return store.get(job_id)

    @app.get("/api/jobs/{job_id}/events")
    async def job_events(job_id: str) -> StreamingResponse:
        """Server-sent events: the job (``event: job``) each time it changes, until it ends."""
        store.get(job_id)  # 404 now, not inside the stream

        async def stream() -> AsyncIterator[str]:
            yield "retry: 2000\n\n"
            last, quiet = -1, 0.0
            while True:
                job, version = store.snapshot(job_id)
                if version != last:
                    last, quiet = version, 0.0
                    yield f"event: job\ndata: {json.dumps(job)}\n\n"
                elif quiet >= SSE_KEEPALIVE_S:
                    quiet = 0.0
                    yield ": still here\n\n"  # keeps proxies from closing an idle stream
                if job["state"] in FINAL_STATES:
                    return
                await asyncio.sleep(SSE_INTERVAL_S)
                quiet += SSE_INTERVAL_S

        return StreamingResponse(
            stream(),
            media_type="text/event-stream",
            headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"},
        )

    @app.get("/api/jobs/{job_id}/photo")
    def job_photo(job_id: str) -> FileResponse:
        path, media_type = store.photo(job_id)
        return FileResponse(path, media_type=media_type, headers=_IMMUTABLE)

    @app.get("/api/jobs/{job_id}/framed.jpg")
    def framed_photo(job_id: str) -> FileResponse:
        """The photo cropped as the curves frame it (the head by default: ``frame_size``)."""
        return FileResponse(store.framed_photo(job_id), media_type="image/jpeg", headers=_IMMUTABLE)

    @app.get("/api/jobs/{job_id}/contact-sheet.png")
    def contact_sheet(job_id: str) -> FileResponse:
        path = store.folder(job_id) / "contact-sheet.png"
        if not path.is_file():
            raise NotFound("this job has no contact sheet yet")
        return FileResponse(own_file(path), media_type="image/png")

    @app.get("/api/jobs/{job_id}/variants/{index}/curve.svg")
    def variant_svg(job_id: str, index: int) -> FileResponse:
        """The variant's curve in image pixels (the gallery's thumbnails)."""
        path = store.variant_file(job_id, index, "curve.svg")
        return FileResponse(path, media_type="image/svg+xml", headers=_IMMUTABLE)

    @app.delete("/api/jobs/{job_id}")
    def delete_job(job_id: str) -> dict[str, Any]:
        """Delete a job that has ended, with its photo and every file made from it."""
        status = robot.status()
        if status.get("job") == job_id and status.get("state") in ("sending", "stopping"):
            raise Conflict("the robot is drawing this job; stop it first")
        store.delete(job_id)
        for cache in (plans, *device_plans.values()):
            cache.forget(job_id)
        return {"deleted": job_id}

    @app.post("/api/jobs/{job_id}/cancel")
    def cancel(job_id: str) -> dict[str, Any]:
        """Stop a queued or running job (409 once it has ended); it stays, as cancelled."""
        return store.cancel(job_id)

    @app.post("/api/jobs/{job_id}/choose")
    def choose(job_id: str, body: ChooseRequest) -> dict[str, Any]:
        """Choose the variant to draw (:func:`chitrakar.variants.pick_variant`)."""
        return store.choose(job_id, body.variant)

    # -- drawing --------------------------------------------------------------------------------

    def cache_for(device: str | None, paper: str | None, orientation: str | None) -> PlanCache:
        """The plans for another device or paper than the configured ones (a few are kept)."""
        if not (device or paper or orientation):
            return plans
        if device is not None and device not in device_names:
            raise ParameterError(
                f"no device {device[:30]!r}; choose from {', '.join(device_names)}"
            )
        if orientation not in (None, "portrait", "landscape"):
            raise ParameterError("orientation is portrait or landscape")
        key = (device or config.device.name, paper or "", orientation or "")
        if key not in device_plans:
            if len(device_plans) >= 8:
                device_plans.pop(next(iter(device_plans)))
            try:
                chosen = request_config(
                    DrawingRequest(device=key[0], paper=paper, orientation=orientation),
                    config_path,
                )
            except ConfigError as exc:
                # the server's own file was read at start: what fails here is the request's
                raise ParameterError(str(exc), param="paper") from None
            device_plans[key] = PlanCache(chosen)
        return device_plans[key]

    def planned(
        job_id: str,
        index: int,
        device: str | None = None,
        paper: str | None = None,
        orientation: str | None = None,
    ) -> Any:
        curve = store.variant_file(job_id, index, "curve.json")
        return cache_for(device, paper, orientation).get((job_id, index), curve)

    @app.get("/api/jobs/{job_id}/variants/{index}/plan")
    def plan(
        job_id: str,
        index: int,
        device: str | None = None,
        paper: str | None = None,
        orientation: str | None = None,
    ) -> dict[str, Any]:
        """The planned drawing on the configured robot (or ``device`` on ``paper``): time
        estimate, size, and the path with its timing."""
        drawing = planned(job_id, index, device, paper, orientation)
        return {**drawing.summary(), "preview": drawing.preview()}

    @app.get("/api/jobs/{job_id}/variants/{index}/download/{fmt}")
    def download(
        job_id: str,
        index: int,
        fmt: str,
        device: str | None = None,
        paper: str | None = None,
        orientation: str | None = None,
    ) -> Response:
        """The variant as SVG (mm), URScript, G-code, HPGL or its curve.json, for the
        configured robot or ``device`` on ``paper``."""
        if fmt not in FORMATS:
            raise NotFound(f"no format {fmt[:20]!r}; choose from {', '.join(FORMATS)}")
        suffix, media_type = FORMATS[fmt]
        # device, paper and orientation in the name: files for two set-ups must not share one
        chosen = "-".join(
            re.sub(r"[^A-Za-z0-9.-]+", "", v) for v in (device, paper, orientation) if v
        )
        name = f"chitrakar-{job_id[:8]}-{index:02d}{'-' + chosen if chosen else ''}{suffix}"
        headers = {"Content-Disposition": f'attachment; filename="{name}"'}
        if fmt == "json":
            path = store.variant_file(job_id, index, "curve.json")
            return FileResponse(path, media_type=media_type, headers=headers)
        text = planned(job_id, index, device, paper, orientation).file_text(fmt)
        return Response(text, media_type=media_type, headers=headers)

    @app.get("/api/robot")
    def robot_status() -> dict[str, Any]:
        return robot.status()

    @app.post("/api/robot/send")
    def robot_send(body: SendRequest) -> dict[str, Any]:
        """Draw the job's chosen variant on the robot (``confirm`` must be true)."""
        if not robot.configured:
            raise Conflict(NO_ROBOT)
        if not body.confirm:
            raise ParameterError("sending needs confirm: true (the page asks first)")
        chosen = store.chosen(body.job)
        if chosen is None:
            store.get(body.job)  # 404 for an unknown job
            raise Conflict("choose a variant first")
        state_file = store.variant_dir(body.job, chosen) / "draw.session.json"
        return robot.start(
            body.job, chosen, planned(body.job, chosen), state_file, resume=body.resume
        )

    @app.post("/api/robot/stop")
    def robot_stop() -> dict[str, Any]:
        """Stop the drawing under way (the dashboard ``stop``, then the pen lifted)."""
        return robot.stop()

    @app.post("/api/robot/pause")
    def robot_pause() -> dict[str, Any]:
        """Pause the drawing under way (the dashboard ``pause``)."""
        return robot.pause()

    @app.post("/api/robot/play")
    def robot_play() -> dict[str, Any]:
        """Continue a paused drawing (the dashboard ``play``)."""
        return robot.play()

    # -- camera ---------------------------------------------------------------------------------

    @app.post("/api/camera/capture")
    def capture_frame() -> Response:
        """One frame from the configured camera, checked to be a usable photo."""
        if camera is None:
            raise NotFound("no camera is configured (start the server with --camera)")
        data = grab_frame(camera, timeout=5.0, retries=1)
        suffix, _ = check_photo(data, camera_label or "camera", max_size=MIN_SIDE)
        return Response(
            data, media_type=jobs.MEDIA_TYPES[suffix], headers={"Cache-Control": "no-store"}
        )

    return app


def _form_signature() -> inspect.Signature:
    """``create_job``'s parameters: the photo, then every field of :class:`JobParams` as a
    form field with its type and default."""
    photo = inspect.Parameter(
        "photo",
        inspect.Parameter.POSITIONAL_OR_KEYWORD,
        annotation=Annotated[UploadFile, File(description="the photo (JPEG, PNG, WebP, ...)")],
    )
    hints = typing.get_type_hints(JobParams)
    fields = [
        inspect.Parameter(
            spec.name,
            inspect.Parameter.KEYWORD_ONLY,
            default=spec.default,
            annotation=Annotated[hints[spec.name], Form(title=jobs.label(spec.name))],
        )
        for spec in dataclasses.fields(JobParams)
    ]
    return inspect.Signature([photo, *fields], return_annotation=dict[str, Any])


# Variant files and photos never change once written.
_IMMUTABLE = {"Cache-Control": "private, max-age=86400, immutable"}


def _too_large(limit: int | None = None) -> HTTPException:
    """413 for a body over ``limit`` bytes: the photo upload's limit (None), or another's."""
    if limit is None or limit > MAX_BODY_BYTES:
        detail = f"the photo is larger than {jobs.MAX_UPLOAD_BYTES // 2**20} MB; use a smaller one"
    else:
        detail = f"the request is larger than the {limit // 1024} KB this address takes"
    return HTTPException(status_code=413, detail=detail)


def _loopback_name(host_header: str) -> bool:
    """True if a Host header names this machine's loopback (127.0.0.0/8, ::1, localhost)."""
    host = host_header.strip().lower()
    if host.startswith("["):
        host = host[1:].partition("]")[0]
    elif host.count(":") == 1:
        host = host.partition(":")[0]
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class _Guard:
    """Host, token, origin and body-size checks, and security headers (pure ASGI)."""

    def __init__(self, app: ASGIApp, *, token: str | None) -> None:
        self.app = app
        self.token = token

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        send = _with_security_headers(send, scope["path"])
        headers = Headers(scope=scope)
        problem = self._check(scope, headers)
        if problem is not None:
            status, detail = problem
            extra = {"WWW-Authenticate": "Bearer"} if status == 401 else None
            response = JSONResponse({"detail": detail}, status_code=status, headers=extra)
            await response(scope, receive, send)
            return
        if scope["path"].startswith("/api/"):
            receive = _limited(receive, self._body_limit(scope))
        await self.app(scope, receive, send)

    @staticmethod
    def _body_limit(scope: Scope) -> int:
        if scope["method"] == "POST" and scope["path"] == "/api/jobs":
            return jobs.MAX_UPLOAD_BYTES + UPLOAD_SLACK
        return MAX_BODY_BYTES

    def _check(self, scope: Scope, headers: Headers) -> tuple[int, str] | None:
        if self.token is None and not _loopback_name(headers.get("host", "")):
            return 403, (
                "this server answers only on 127.0.0.1 / localhost; to use it from other "
                "machines, start it with --host and use the address with the token it prints"
            )
        if not scope["path"].startswith("/api/"):
            return None
        if self.token is not None and not self._authorized(scope, headers):
            return 401, "missing or wrong access token: open the address chitrakar serve printed"
        if scope["method"] not in ("GET", "HEAD", "OPTIONS"):
            origin = headers.get("origin")
            # browsers send Origin with every POST; a page of another site must not drive this
            if origin is not None and (
                urllib.parse.urlsplit(origin).netloc.lower() != headers.get("host", "").lower()
            ):
                return 403, "cross-site request refused"
        length = headers.get("content-length")
        if length is not None:
            if not length.isdigit():
                return 400, "malformed Content-Length"
            limit = self._body_limit(scope)
            if int(length) > limit:
                return 413, str(_too_large(limit).detail)
        return None

    def _authorized(self, scope: Scope, headers: Headers) -> bool:
        assert self.token is not None
        given = ""
        scheme, _, value = headers.get("authorization", "").partition(" ")
        if scheme.lower() == "bearer":
            given = value.strip()
        else:
            query = urllib.parse.parse_qs(scope.get("query_string", b"").decode("latin-1"))
            given = (query.get("token") or [""])[0]
        return secrets.compare_digest(given.encode(), self.token.encode())


def _limited(receive: Receive, limit: int) -> Receive:
    """``receive`` that refuses a body growing past ``limit`` bytes (413, chunked uploads)
    or arriving too slowly (408: :data:`BODY_IDLE_TIMEOUT_S`, :data:`BODY_TIMEOUT_S`)."""
    total = 0
    complete = False
    loop = asyncio.get_running_loop()
    deadline = loop.time() + BODY_TIMEOUT_S

    async def receive_limited() -> Message:
        nonlocal total, complete
        if complete:
            return await receive()  # after the body: waiting for a disconnect is no request
        wait = min(BODY_IDLE_TIMEOUT_S, max(0.0, deadline - loop.time()))
        try:
            message = await asyncio.wait_for(receive(), wait)
        except TimeoutError:
            raise HTTPException(
                status_code=408, detail="the request body stopped arriving; send it again"
            ) from None
        if message["type"] == "http.request":
            total += len(message.get("body", b""))
            if total > limit:
                raise _too_large(limit)
            complete = not message.get("more_body", False)
        else:
            complete = True
        return message

    return receive_limited


def _with_security_headers(send: Send, path: str) -> Callable[[Message], Awaitable[None]]:
    async def send_with_headers(message: Message) -> None:
        if message["type"] == "http.response.start":
            headers = MutableHeaders(scope=message)
            headers.setdefault("X-Content-Type-Options", "nosniff")
            headers.setdefault("Referrer-Policy", "no-referrer")  # tokens ride in some URLs
            headers.setdefault("X-Frame-Options", "DENY")
            headers.setdefault("Content-Security-Policy", CSP)
            if not path.startswith("/api/"):
                headers.setdefault("Cache-Control", "no-cache")  # the page follows upgrades
        await send(message)

    return send_with_headers
