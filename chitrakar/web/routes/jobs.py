"""Jobs: a photo uploaded, its progress, its files, cancelled or deleted."""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, Form
from fastapi.responses import FileResponse, Response, StreamingResponse

from .. import jobs
from ..forms import JobForm, job_params
from ..guard import too_large
from ..jobs import NotFound, check_photo, safe_name
from ..store import FINAL_STATES
from ..studio import StudioDep
from . import IMMUTABLE

SSE_INTERVAL_S = 0.1
SSE_KEEPALIVE_S = 15.0

router = APIRouter()


@router.get("/api/jobs")
def list_jobs(studio: StudioDep) -> dict[str, Any]:
    """Every job, newest first."""
    return {"jobs": studio.store.list()}


@router.post("/api/jobs", status_code=201)
def create_job(
    studio: StudioDep, form: Annotated[JobForm, Form(media_type="multipart/form-data")]
) -> dict[str, Any]:
    """Upload a photo and start making its variants; returns the job (state queued)."""
    params = job_params(form)
    params.validate()  # before the photo is decoded: cheap mistakes first
    photo = form.photo  # type: ignore[attr-defined]
    data = photo.file.read(jobs.MAX_UPLOAD_BYTES + 1)
    if len(data) > jobs.MAX_UPLOAD_BYTES:
        raise too_large()
    name = safe_name(photo.filename)
    suffix, size = check_photo(data, name, max_size=params.max_size)
    return studio.store.create(data, suffix, name, size, params)


@router.get("/api/jobs/{job_id}")
def get_job(studio: StudioDep, job_id: str) -> dict[str, Any]:
    return studio.store.get(job_id)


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
