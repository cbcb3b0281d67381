"""A variant's time-lapse ("Download time-lapse"): the line drawn as the chosen device draws it.

Made on demand (:func:`chitrakar.output.animate.write_animation`, as ``chitrakar animate``
makes it) from the variant's plan for the device, paper and orientation asked for, and kept in
the variant's folder under the plan's digest, so a second download is the file itself. One is
made at a time: a second request waits for the first (and then finds it made), so the
Studio's memory holds at most one time-lapse's canvas beside the jobs.
"""

from __future__ import annotations

import re
import threading
from typing import Any

from fastapi import APIRouter
from fastapi.responses import FileResponse

from ...output.animate import (
    FORMATS,
    VIDEO_EXTRA,
    AnimationSettings,
    drawn_with,
    encoder_available,
    timeline_from_plan,
    write_animation,
)
from ..jobs import NotFound
from ..studio import StudioDep
from .variants import SetupQuery

router = APIRouter()

#: Bumped when the pictures change: a time-lapse kept by an older version is made again.
RENDERING = 2  # 2: the clock ends at the planned time (the pen lifts as pauses)
#: The media type of each format.
MEDIA_TYPES = {"gif": "image/gif", "mp4": "video/mp4"}
_MAKING = threading.Lock()


@router.get("/api/timelapse")
def timelapse_info() -> dict[str, Any]:
    """The formats this server makes (MP4 needs the ``video`` extra) and the video's length."""
    settings = AnimationSettings()
    return {
        "formats": [fmt for fmt in FORMATS.values() if encoder_available(fmt)],
        "duration_s": settings.duration_s,
        "fps": settings.fps,
    }


@router.get("/api/jobs/{job_id}/variants/{index}/timelapse.{fmt}")
def timelapse(
    studio: StudioDep, job_id: str, index: int, fmt: str, setup: SetupQuery
) -> FileResponse:
    """The variant's time-lapse as a GIF or an MP4, for the configured robot or ``device`` on
    ``paper``: at the pen's width, in the plan's order and pace, 20 s with the planned time."""
    if fmt not in MEDIA_TYPES:
        raise NotFound(f"no time-lapse format {fmt[:20]!r}; choose gif or mp4")
    if not encoder_available(fmt):
        raise NotFound(f"this server makes no MP4 (it needs imageio-ffmpeg: {VIDEO_EXTRA})")
    drawing = studio.planned(job_id, index, setup)
    folder = studio.store.variant_dir(job_id, index)
    target = folder / f"timelapse-{drawing.digest}-r{RENDERING}.{fmt}"
    with _MAKING:
        if not target.is_file():
            from ...output.export import read_curve

            curve = read_curve(studio.store.variant_file(job_id, index, "curve.json"))
            _, pen_mm = drawn_with(curve.doc)
            job = drawing.job
            timeline = timeline_from_plan(
                job.plan,
                job.placement,
                drawing.width_px,
                drawing.height_px,
                pen_mm=pen_mm,
                pauses=job.pauses,
            )
            size = max(drawing.size_mm)
            caption = f"{drawing.config.device.label}, {size:g} mm, {pen_mm:g} mm pen"
            # into the variant's own folder, which is never made again (a job deleted
            # meanwhile: the write fails and nothing is left)
            write_animation(target, timeline, AnimationSettings(caption=caption))
    path = studio.store.variant_file(job_id, index, target.name)
    device = re.sub(r"[^A-Za-z0-9.-]+", "", drawing.config.device.name)
    name = f"chitrakar-{job_id[:8]}-{index:02d}-timelapse-{device}.{fmt}"
    return FileResponse(
        path,
        media_type=MEDIA_TYPES[fmt],
        headers={"Content-Disposition": f'attachment; filename="{name}"'},
    )
