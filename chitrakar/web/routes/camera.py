"""The camera: one frame taken for "Take photo", named by when it was taken."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response

from ...params import MIN_SIDE
from ...photo.camera import grab_frame
from ..jobs import MEDIA_TYPES, NotFound, check_photo
from ..store import camera_photo_name
from ..studio import StudioDep

router = APIRouter()


@router.post("/api/camera/capture")
def capture_frame(studio: StudioDep) -> Response:
    """One frame from the configured camera, checked to be a usable photo; its file name
    (``Content-Disposition``) says when it was taken, by this machine's clock, and names the
    job made from it (:func:`~chitrakar.web.store.camera_name`)."""
    if studio.camera is None:
        raise NotFound("no camera is configured (start the server with --camera)")
    data = grab_frame(studio.camera, timeout=5.0, retries=1)
    suffix, _ = check_photo(data, studio.camera_label or "camera", max_size=MIN_SIDE)
    headers = {
        "Cache-Control": "no-store",
        "Content-Disposition": f'inline; filename="{camera_photo_name(suffix)}"',
    }
    return Response(data, media_type=MEDIA_TYPES[suffix], headers=headers)
