"""The page itself, and what this server offers it (``/api/info``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fastapi import APIRouter
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles
from starlette.responses import Response
from starlette.types import Scope

from ..._version import __version__
from ...machine.config import device_presets
from .. import jobs
from ..studio import StudioDep

STATIC = Path(__file__).parent.parent / "static"
#: Points offered on the page (any count in range goes through the API).
POINT_CHOICES = (2_000, 5_000, 10_000, 20_000)
#: Papers the page offers (vpype's page-size names; the API takes any, and WxH).
PAGE_NAMES = ("a4", "a3", "letter", "tabloid", "a5")
VARIANT_CHOICES = (1, 2, 4, 6, 8, 12)

router = APIRouter()


class PageFiles(StaticFiles):
    """The page's files (``/static``), its scripts always as JavaScript: the page's ES modules
    are refused by a browser when they come as anything else (``nosniff``), and the type
    StaticFiles guesses comes from the machine's own MIME table."""

    def file_response(
        self, full_path: Any, stat_result: Any, scope: Scope, status_code: int = 200
    ) -> Response:
        response = super().file_response(full_path, stat_result, scope, status_code)
        if str(full_path).endswith(".js"):
            response.headers["content-type"] = "text/javascript; charset=utf-8"
        return response


@router.get("/", include_in_schema=False)
def index() -> FileResponse:
    return FileResponse(STATIC / "index.html", media_type="text/html; charset=utf-8")


@router.get("/display", include_in_schema=False)
def display() -> FileResponse:
    """The sitter's and the audience's screen: the line as the robot draws it, fullscreen."""
    return FileResponse(STATIC / "display.html", media_type="text/html; charset=utf-8")


@router.get("/api/info")
def info(studio: StudioDep) -> dict[str, Any]:
    """What this server offers: camera, robot, choices and limits."""
    fields = jobs.form_fields()
    config = studio.config
    return {
        "name": "Chitrakar Studio",
        "version": __version__,
        "camera": studio.camera_label,
        "robot": {"configured": studio.robot.configured, "host": studio.robot.host or None},
        # the GRBL plotter the Studio draws on: only its own device's plan is sent to it
        "plotter": {
            "configured": studio.plotter.configured,
            "device": studio.plotter.device,
            "label": studio.plotter.device_label,
            "port": studio.plotter.port or None,
        },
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
        "max_jobs": studio.store.max_jobs,
    }
