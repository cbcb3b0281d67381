"""Jobs: a photo uploaded, its progress, its files, its name, cancelled or deleted (one, or
the day's)."""

from __future__ import annotations

import asyncio
import datetime
import json
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, Form, Query
from fastapi.responses import FileResponse, Response, StreamingResponse
from pydantic import BaseModel, ConfigDict

from ...errors import ParameterError
from .. import jobs
from ..forms import JobForm, job_params
from ..guard import too_large
from ..jobs import NotFound, check_photo, safe_name
from ..retention import delete_jobs
from ..store import FINAL_STATES, NAME_MAX, clean_name
from ..studio import StudioDep
from . import IMMUTABLE

SSE_INTERVAL_S = 0.1
SSE_KEEPALIVE_S = 15.0
#: Jobs a page of the list holds unless asked for another number, and at most.
PAGE_JOBS = 20
MAX_PAGE_JOBS = 100

router = APIRouter()


class RenameRequest(BaseModel):
    """``PATCH /api/jobs/ID``: the job's new name or ticket (null or blank: none)."""

    model_config = ConfigDict(strict=True, extra="forbid")

    name: str | None


class DeleteDayRequest(BaseModel):
    """``POST /api/jobs/delete-day``: ``confirm`` must be JSON ``true`` (the page asks first);
    ``day`` (YYYY-MM-DD, this machine's calendar) defaults to today."""

    model_config = ConfigDict(strict=True, extra="forbid")

    confirm: bool = False
    day: str | None = None


@router.get("/api/jobs")
def list_jobs(
    studio: StudioDep,
    offset: Annotated[int, Query(ge=0)] = 0,
    limit: Annotated[int, Query(ge=1, le=MAX_PAGE_JOBS)] = PAGE_JOBS,
) -> dict[str, Any]:
    """A page of the jobs, newest first: ``jobs``, and ``total``, ``offset`` and ``limit``."""
    return studio.store.page(offset, limit)


@router.post("/api/jobs/delete-day")
def delete_day(studio: StudioDep, body: DeleteDayRequest) -> dict[str, Any]:
    """Delete the jobs made on a day (today by default), photos and curves, except those being
    drawn, held for the robot or still being made; says which were deleted and which kept."""
    if not body.confirm:
        raise ParameterError("deleting a day's photos needs confirm: true (the page asks first)")
    if body.day is None:
        day = datetime.date.today()
    else:
        try:
            day = datetime.date.fromisoformat(body.day)
        except ValueError:
            raise ParameterError(f"day {body.day[:20]!r} is not a date (YYYY-MM-DD)") from None
    return {"day": day.isoformat(), **delete_jobs(studio, studio.store.created_on(day))}


@router.post("/api/jobs", status_code=201)
def create_job(
    studio: StudioDep,
    form: Annotated[JobForm, Form(media_type="multipart/form-data")],
    name: Annotated[
        str | None,
        Form(title="Name or ticket", max_length=4 * NAME_MAX),  # checked again once cleaned
    ] = None,
) -> dict[str, Any]:
    """Upload a photo and start making its variants, with the sitter's name or ticket if
    given (a camera's photo is named by when it was taken); returns the job (state queued)."""
    params = job_params(form)
    params.validate()  # before the photo is decoded: cheap mistakes first
    sitter = clean_name(name)
    photo = form.photo  # type: ignore[attr-defined]
    data = photo.file.read(jobs.MAX_UPLOAD_BYTES + 1)
    if len(data) > jobs.MAX_UPLOAD_BYTES:
        raise too_large()
    filename = safe_name(photo.filename)
    suffix, size = check_photo(data, filename, max_size=params.max_size)
    return studio.store.create(data, suffix, filename, size, params, sitter=sitter)


@router.get("/api/jobs/{job_id}")
def get_job(studio: StudioDep, job_id: str) -> dict[str, Any]:
    return studio.store.get(job_id)


@router.patch("/api/jobs/{job_id}")
def rename_job(studio: StudioDep, job_id: str, body: RenameRequest) -> dict[str, Any]:
    """Name the job (the sitter's name or ticket; null: none); returns the job."""
    return studio.store.rename(job_id, body.name)


@router.get("/api/jobs/{job_id}/events")
async def job_events(studio: StudioDep, job_id: str) -> StreamingResponse:
    """Server-sent events: the job (``event: job``) each time it changes, until it ends."""
    store = studio.store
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


@router.get("/api/jobs/{job_id}/photo")
def job_photo(studio: StudioDep, job_id: str) -> FileResponse:
    path, media_type = studio.store.photo(job_id)
    return FileResponse(path, media_type=media_type, headers=IMMUTABLE)


@router.get("/api/jobs/{job_id}/framed.jpg")
def framed_photo(studio: StudioDep, job_id: str) -> Response:
    """The photo cropped as the curves frame it (the head by default: ``frame_size``)."""
    data = studio.store.framed_photo(job_id)
    return Response(data, media_type="image/jpeg", headers=IMMUTABLE)


@router.get("/api/jobs/{job_id}/contact-sheet.png")
def contact_sheet(studio: StudioDep, job_id: str) -> FileResponse:
    try:
        path = studio.store.job_file(job_id, "contact-sheet.png")
    except NotFound:
        studio.store.get(job_id)  # no such job: say that
        raise NotFound("this job has no contact sheet yet") from None
    return FileResponse(path, media_type="image/png")


@router.delete("/api/jobs/{job_id}")
def delete_job(studio: StudioDep, job_id: str) -> dict[str, Any]:
    """Delete a job that has ended, with its photo and every file made from it (409 while it
    runs or the robot draws it)."""
    studio.delete(job_id)
    return {"deleted": job_id}


@router.post("/api/jobs/{job_id}/cancel")
def cancel(studio: StudioDep, job_id: str) -> dict[str, Any]:
    """Stop a queued or running job (409 once it has ended); it stays, as cancelled."""
    return studio.store.cancel(job_id)
