"""Chitrakar Studio: the web app (upload or take a photo, choose a curve, preview, draw it).

``create_app`` builds the FastAPI application over a data directory; ``serve`` binds a socket,
says where the page is, and runs it with uvicorn. The page itself is plain HTML, JavaScript and
CSS in ``static/`` (no build step). FastAPI, uvicorn and python-multipart are ordinary
dependencies of chitrakar (there is no extra to install); this package imports them only in
the modules of the HTTP side (``app``, ``guard``, ``forms``, ``studio``, ``routes``, ``server``),
on first use of the names below, never in those a job process imports (``jobs``); the rest of
chitrakar never imports this package (only the command line's ``serve`` does).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .app import create_app
    from .guard import is_local_host
    from .server import (
        BoundServer,
        StudioOptions,
        access_token,
        default_data_dir,
        open_server,
        serve,
    )

__all__ = [
    "BoundServer",
    "StudioOptions",
    "access_token",
    "create_app",
    "default_data_dir",
    "is_local_host",
    "open_server",
    "serve",
]

# Imported on first use: every job process imports chitrakar.web.jobs, which needs none of
# FastAPI (a quarter of a second saved per job).
_HOMES = {
    "create_app": ".app",
    "is_local_host": ".guard",
    **{name: ".server" for name in __all__ if name not in ("create_app", "is_local_host")},
}


def __getattr__(name: str) -> Any:
    if name not in _HOMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_HOMES[name], __name__), name)
