"""The camera: one frame taken for "Take photo"."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response

from ...params import MIN_SIDE
from ...photo.camera import grab_frame
from ..jobs import MEDIA_TYPES, NotFound, check_photo
from ..studio import StudioDep

router = APIRouter()


@router.post("/api/camera/capture")
def capture_frame(studio: StudioDep) -> Response:
    """One frame from the configured camera, checked to be a usable photo."""
    if studio.camera is None:
        raise NotFound("no camera is configured (start the server with --camera)")
    data = grab_frame(studio.camera, timeout=5.0, retries=1)
    suffix, _ = check_photo(data, studio.camera_label or "camera", max_size=MIN_SIDE)
    return Response(data, media_type=MEDIA_TYPES[suffix], headers={"Cache-Control": "no-store"})
