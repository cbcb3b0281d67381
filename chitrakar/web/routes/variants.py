"""A finished job's variants: their thumbnails, the choice, and their drawings (plan, files)."""

from __future__ import annotations

import re
from typing import Annotated, Any

from fastapi import APIRouter, Query
from fastapi.responses import FileResponse, Response

from ..forms import ChooseRequest, DrawingSetup
from ..jobs import NotFound
from ..robot import FORMATS
from ..studio import StudioDep
from . import IMMUTABLE

router = APIRouter()
#: A route's query: the device, paper and orientation to plan for.
SetupQuery = Annotated[DrawingSetup, Query()]


@router.get("/api/jobs/{job_id}/variants/{index}/curve.svg")
def variant_svg(studio: StudioDep, job_id: str, index: int) -> FileResponse:
    """The variant's curve in image pixels (the gallery's thumbnails)."""
    path = studio.store.variant_file(job_id, index, "curve.svg")
    return FileResponse(path, media_type="image/svg+xml", headers=IMMUTABLE)


@router.post("/api/jobs/{job_id}/choose")
def choose(studio: StudioDep, job_id: str, body: ChooseRequest) -> dict[str, Any]:
    """Choose the variant to draw (:func:`chitrakar.output.variants_file.pick_variant`)."""
    return studio.choose(job_id, body.variant)


@router.get("/api/jobs/{job_id}/variants/{index}/plan")
def plan(studio: StudioDep, job_id: str, index: int, setup: SetupQuery) -> dict[str, Any]:
    """The planned drawing on the configured robot (or ``device`` on ``paper``): time
    estimate, size, and the path with its timing."""
    drawing = studio.planned(job_id, index, setup)
    return {**drawing.summary(), "preview": drawing.preview()}


@router.get("/api/jobs/{job_id}/variants/{index}/download/{fmt}")
def download(studio: StudioDep, job_id: str, index: int, fmt: str, setup: SetupQuery) -> Response:
    """The variant as SVG (mm), URScript, G-code, HPGL or its curve.json, for the
    configured robot or ``device`` on ``paper``."""
    if fmt not in FORMATS:
        raise NotFound(f"no format {fmt[:20]!r}; choose from {', '.join(FORMATS)}")
    suffix, media_type = FORMATS[fmt]
    # device, paper and orientation in the name: files for two set-ups must not share one
    chosen = "-".join(re.sub(r"[^A-Za-z0-9.-]+", "", v) for v in setup.given())
    name = f"chitrakar-{job_id[:8]}-{index:02d}{'-' + chosen if chosen else ''}{suffix}"
    headers = {"Content-Disposition": f'attachment; filename="{name}"'}
    if fmt == "json":
        path = studio.store.variant_file(job_id, index, "curve.json")
        return FileResponse(path, media_type=media_type, headers=headers)
    text = studio.planned(job_id, index, setup).file_text(fmt)
    return Response(text, media_type=media_type, headers=headers)
